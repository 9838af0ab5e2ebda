"""Helpers every test directory shares (``from support.procs import ...``); tests/conftest.py puts
tests/ on sys.path, so this works however many test directories one pytest call collects."""
