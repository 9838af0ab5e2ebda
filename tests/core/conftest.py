"""Shared fixtures for the core tests: synthetic sample rows and small record files."""

from __future__ import annotations

import pytest
from core_rows import make_rows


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
