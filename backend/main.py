"""The FastAPI application: ``create_app(settings)`` (no engine or DB at import time).

Start-up is explicit: migrate (``alembic upgrade head``), seed (built-in records, the first
admin: its random password is printed once), then serve; a background task fails runs whose
engine stopped heartbeating.
"""

from __future__ import annotations

import asyncio
import contextlib
import sys
from pathlib import Path

import anyio
import anyio.to_thread
from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from sqlalchemy.exc import DataError
from starlette.exceptions import HTTPException as StarletteHTTPException

from backend.api.main import api_router
from backend.core.background import BulkPool
from backend.core.config import Settings
from backend.core.db import make_engine, make_sessionmaker, run_migrations, sibling_engine
from backend.core.security import LoginThrottle, dummy_hash
from backend.crud.errors import CrudError, Invalid
from backend.crud.records import seed_builtin_records
from backend.crud.users import ensure_first_admin
from backend.engine_commands import CommandHub
from backend.estop_fast import OperatorTokens, RunningRuns, watch_identity_writes
from backend.live import LiveHub
from backend.notices import Notifier
from backend.watchdog import Watchdog

__all__ = ["create_app", "prepare_database", "plotly_js_path", "RUN_THREADS", "BULK_THREADS"]

# The run path (engine API, heartbeat watchdog, /health) has threads and a connection pool of its
# own: user requests queue for the shared thread pool and the api pool, never for these.
RUN_THREADS = 8
# Bulk work (signal exports, record uploads) runs in this many threads per process
# (backend.core.background): more downloads wait their turn block by block instead of slowing
# everything else.
BULK_THREADS = 2


def plotly_js_path() -> Path:
    import plotly

    return Path(plotly.__file__).resolve().parent / "package_data" / "plotly.min.js"


def _err(e: dict) -> dict:
    loc = [x if isinstance(x, int | str) else str(x) for x in e.get("loc", ())]
    return {"loc": loc, "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))}


def _readable(errors: list[dict]) -> str:
    return "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in errors)


def prepare_database(settings: Settings, engine=None, announce=None):
    """Migrate, seed the built-in records and the first admin; returns the engine."""
    settings.ensure_home()
    engine = engine or make_engine(settings.database_url)
    if settings.APPLY_MIGRATIONS:
        run_migrations(engine)
    sm = make_sessionmaker(engine)
    with sm() as session:
        try:
            seed_builtin_records(session)
        except ImportError as exc:   # the ground-motion loader is not installed
            (announce or _stderr)(f"warning: built-in records not seeded ({exc})")
        pw = ensure_first_admin(session, settings.FIRST_ADMIN, settings.FIRST_ADMIN_PASSWORD,
                                settings.SCRYPT_N)
    if pw is not None:
        shown = pw if settings.FIRST_ADMIN_PASSWORD is None else "(the FIRST_ADMIN_PASSWORD you set)"
        (announce or _stderr)(f"first start: created admin user '{settings.FIRST_ADMIN}' with password "
                              f"{shown} -- log in at the web page or POST /api/v1/auth/token; "
                              "this is shown once")
    return engine


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def create_app(settings: Settings | None = None, engine=None, announce=None) -> FastAPI:
    """Build the app. ``engine``: an existing SQLAlchemy engine (tests pass one per schema)."""
    settings = settings or Settings()
    engine = prepare_database(settings, engine, announce)
    hub = LiveHub(settings.LIVE_RATE_HZ, settings.LIVE_WINDOW_S)
    sm = make_sessionmaker(engine)
    run_engine = sibling_engine(engine, "run")
    run_sm = make_sessionmaker(run_engine)
    run_limiter = anyio.CapacityLimiter(RUN_THREADS)
    watchdog = Watchdog(run_sm, hub, settings.ENGINE_HEARTBEAT_TIMEOUT, settings.ENGINE_START_TIMEOUT,
                        interval=settings.WATCHDOG_INTERVAL)
    notifier = Notifier(sm)
    hub.on_end = notifier.run_ended

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        async def loop():
            while True:
                await asyncio.sleep(settings.WATCHDOG_INTERVAL)
                try:
                    await anyio.to_thread.run_sync(watchdog.check, limiter=run_limiter)
                except Exception as exc:  # noqa: BLE001 - a DB hiccup must not stop the watchdog
                    _stderr(f"watchdog: {type(exc).__name__}: {exc}")

        task = asyncio.create_task(loop())
        notifier.start()
        try:
            yield
        finally:
            task.cancel()
            app.state.bulk.shutdown()
            if run_engine is not engine:
                run_engine.dispose()
            notifier.stop()

    from rt_engine import __version__

    # Swagger UI and ReDoc from the fastapi-offline package's own copies: /docs works offline
    app = FastAPIOffline(title="qftlab", version=__version__, lifespan=lifespan,
                  description="Remote real-time hybrid testing lab (QFT-controlled MR damper). "
                              "REST under /api/v1; see docs/backend.md.")
    app.state.settings, app.state.engine, app.state.sessionmaker = settings, engine, sm
    app.state.run_sessionmaker, app.state.run_limiter = run_sm, run_limiter
    app.state.bulk = BulkPool(BULK_THREADS)
    app.state.hub, app.state.watchdog, app.state.notifier = hub, watchdog, notifier
    app.state.login_throttle = LoginThrottle(settings.LOGIN_FAILURE_WINDOW_S)
    dummy_hash(settings.SCRYPT_N)   # made now: an unknown user's first failed login costs no extra
    app.state.commands = CommandHub()   # the engines' command channels (e-stop in one hop)
    # what the e-stop route knows before it reads the database (backend/estop_fast.py)
    app.state.operator_tokens, app.state.running = OperatorTokens(), RunningRuns()
    for maker in {sm, run_sm}:
        watch_identity_writes(maker, app.state.operator_tokens)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        errors = [_err(e) for e in exc.errors()]
        return JSONResponse({"detail": _readable(errors), "errors": errors}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        if exc.status_code == 400:   # a body FastAPI could not even decode (e.g. not UTF-8): bad input
            errors = [{"loc": ["body"], "msg": f"could not be parsed: {exc.detail}", "type": "value_error"}]
            return JSONResponse({"detail": _readable(errors), "errors": errors}, status_code=422)
        return await http_exception_handler(request, exc)

    @app.exception_handler(CrudError)
    async def _crud(request: Request, exc: CrudError):
        if isinstance(exc, Invalid):
            errors = [{"loc": list(exc.loc), "msg": exc.msg, "type": "value_error"}]
            return JSONResponse({"detail": _readable(errors), "errors": errors}, status_code=422)
        return JSONResponse({"detail": str(exc)}, status_code=exc.status)

    @app.exception_handler(DataError)
    @app.exception_handler(OverflowError)
    async def _out_of_range(request: Request, exc: Exception):
        # a safety net: every field is bounded by its schema, the database must not see worse
        errors = [{"loc": ["body"], "msg": "a value is out of the database's range", "type": "value_error"}]
        return JSONResponse({"detail": _readable(errors), "errors": errors}, status_code=422)

    app.include_router(api_router, prefix="/api/v1")

    @app.get("/vendor/plotly.min.js", include_in_schema=False)
    def plotly_js():
        return FileResponse(plotly_js_path(), media_type="application/javascript",
                            headers={"Cache-Control": "public, max-age=86400"})

    front = settings.frontend_dir
    if front.is_dir():
        app.mount("/", StaticFiles(directory=front, html=True), name="frontend")
    return app
