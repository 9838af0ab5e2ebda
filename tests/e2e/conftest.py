"""Fixtures the end-to-end tests share."""

from __future__ import annotations

import pytest
from e2e_procs import postgres_schema


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def database_url(request):
    """None (the service's own SQLite file), then a fresh schema on the real Postgres server."""
    if request.param == "sqlite":
        yield None
        return
    with postgres_schema() as url:
        yield url
