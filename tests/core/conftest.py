"""Shared fixtures for the core tests: synthetic sample rows and small record files."""

from __future__ import annotations

import numpy as np
import pytest

from rt_engine.channels import CHANNEL_INDEX, N_CHANNELS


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


@pytest.fixture
def rows():
    """The :func:`make_rows` factory."""
    return make_rows


@pytest.fixture
def write(tmp_path):
    """Write text to a file under tmp_path and return its path."""

    def _write(name: str, text: str):
        p = tmp_path / name
        p.write_text(text)
        return p

    return _write
