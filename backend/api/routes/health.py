"""Liveness and database check (no auth)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse
from sqlalchemy import text

from backend.api.deps import SessionDep

router = APIRouter(tags=["health"])


@router.get("/health")
def health(session: SessionDep):
    from qftlab import __version__

    try:
        session.execute(text("SELECT 1"))
        db = "ok"
    except Exception as exc:  # noqa: BLE001 - reported, not raised
        return JSONResponse({"status": "degraded", "database": f"error: {type(exc).__name__}",
                             "version": __version__}, status_code=503)
    return {"status": "ok", "database": db, "version": __version__}
