"""Puts tests/ on sys.path, so every test directory imports the shared helpers as
``from support.procs import ...`` (pytest loads this file before any conftest below it, in a run
of one file or of the whole suite, whatever the import mode)."""

from __future__ import annotations

import sys
from pathlib import Path

_TESTS = str(Path(__file__).resolve().parent)
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)
