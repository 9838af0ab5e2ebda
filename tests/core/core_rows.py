"""Synthetic sample rows for the core tests (a uniquely named module: test files import it
directly, which a module named ``conftest`` can't guarantee once several test folders have one)."""

from __future__ import annotations

import numpy as np

from rt_engine.core.channels import CHANNEL_INDEX, N_CHANNELS


def make_rows(n: int = 2001, dt: float = 5e-4, **channels) -> np.ndarray:
    """An (n, N_CHANNELS) array of zeros with ``t`` filled and the given channels set.

    Each keyword is a channel name with an array of length n, or a function of t.
    """
    rows = np.zeros((n, N_CHANNELS))
    t = np.arange(n) * dt
    rows[:, CHANNEL_INDEX["t"]] = t
    for name, value in channels.items():
        rows[:, CHANNEL_INDEX[name]] = value(t) if callable(value) else value
    return rows
