"""Fixtures of the export, report and notice tests: a real simulated run, stored as finished."""

from __future__ import annotations

import pytest
from support.results import finished_run, simulated


@pytest.fixture
def sim():
    """A real 1.5 s simulated run (El Centro, model-based QFT), computed once per session."""
    return simulated()


@pytest.fixture
def finished(client, admin, engine_headers, engine_id, sim) -> int:
    """The id of a completed run holding ``sim``'s samples and indices."""
    return finished_run(client, admin, engine_headers, engine_id, sim.signals, sim.indices)
