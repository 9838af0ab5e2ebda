"""``qftlab serve``: migrate, seed, then run the backend (uvicorn) with one engine, one rig
emulator and one study runner as child processes, restarted with backoff if they die and stopped
on exit (`qftlab.supervisor`; ``/health`` reports their state). ``--no-engine`` runs the backend
alone."""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
from pathlib import Path

from qftlab.commands._common import CliError

__all__ = ["add_parser", "run", "ensure_engine_token", "demo_emulator_args", "demo_rig_arg",
           "DEMO_TIMEOUT_MS"]


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("serve", help="start the backend, one engine and one rig emulator",
                              description=__doc__.splitlines()[0])
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="HTTP port (default 8000; 0 = any free port)")
    p.add_argument("--home", default=None, help="data directory (default $QFTLAB_HOME or ./var)")
    p.add_argument("--no-engine", action="store_true", help="do not start the engine and rig emulator")
    p.add_argument("--rig-port", type=int, default=0, help="rig emulator UDP port (default: a free one)")
    p.add_argument("--engine-name", default="local-engine", help="name of the child engine")
    p.add_argument("--study-workers", type=int, default=None,
                   help="Dask workers of the child study runner (default: CPUs - 1, at least 1: a core "
                        "is left to the paced engine); 0 = no study runner")
    p.add_argument("--write-engine-token", action="store_true",
                   help="with --no-engine: still write $QFTLAB_HOME/engine-token for engines started apart "
                        "(docker-compose)")
    p.set_defaults(func=run)


# The demo rig (serve's emulator child; docker-compose.yml's rig-emulator + engine services, kept
# equal by tests/e2e/test_compose.py). Its measurement timeout is what a non-real-time host can
# hold, not a lab rig's: on this 2-core VM under a lab day's load even a SCHED_FIFO emulator
# stalls for 4-10 ms now and then (a kernel without preemption, the host's steal time), which
# tripped 9 of 10 demo runs at the former 10 ms (issue 11). The emulator's own command watchdog
# is the same time. Hardware rigs keep the strict default (10 steps, `Limits.timeout_steps`).
DEMO_TIMEOUT_MS = 200
COMPONENTS_FILE = "components.json"   # in QFTLAB_HOME: the supervised children's state
DEMO_TS_MS = 0.5   # the default loop step (SimulationParams.dt)


def demo_emulator_args(port: int) -> list[str]:
    """The ``qftlab`` arguments of the demo's rig emulator (SCHED_FIFO by default where permitted)."""
    return ["rig-emulator", "--port", str(port), "--watchdog-ms", str(DEMO_TIMEOUT_MS)]


def demo_rig_arg(port: int, host: str = "127.0.0.1") -> str:
    """The engine's ``--rig`` item for the demo emulator at ``host:port``."""
    return f"emulator=network:{host}:{port}+timeout_steps={round(DEMO_TIMEOUT_MS / DEMO_TS_MS)}"


def _free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ensure_engine_token(sessionmaker, path: Path, engine_name: str | None = None) -> str:
    """Reuse the engine token in ``path`` if still valid (and, with ``engine_name``, bound to that
    engine or to none yet), else issue one bound to ``engine_name`` and write it (mode 600)."""
    from backend.crud.audit import audit
    from backend.crud.users import issue_token, resolve_token

    with sessionmaker() as session:
        if path.exists():
            tok = path.read_text().strip()
            p = resolve_token(session, tok) if tok else None
            if p is not None and p.kind == "engine" and p.token.engine_name in (None, engine_name or
                                                                                p.token.engine_name):
                return tok
        row, plain = issue_token(session, kind="engine", name="qftlab serve", engine_name=engine_name)
        audit(session, "qftlab-serve", "engine-token.create", f"token:{row.id}", {"file": str(path)})
        session.commit()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(plain + "\n")
    return plain


def run(args) -> int:
    import uvicorn
    from pydantic import ValidationError

    from backend.core.config import Settings
    from backend.main import create_app
    from qftlab.supervisor import Child, Supervisor

    if not (0 <= args.port <= 65535):
        raise CliError(f"--port: must be 0..65535, got {args.port}")
    if not (0 <= args.rig_port <= 65535):
        raise CliError(f"--rig-port: must be 0..65535, got {args.rig_port}")
    if args.study_workers is not None and not 0 <= args.study_workers <= 256:
        raise CliError(f"--study-workers: must be 0..256, got {args.study_workers}")
    try:
        settings = Settings(**({"QFTLAB_HOME": Path(args.home)} if args.home else {}))
        if not args.no_engine:   # /health reports the supervised children from this file
            settings = settings.model_copy(update={
                "COMPONENTS_FILE": settings.QFTLAB_HOME.resolve() / COMPONENTS_FILE})
    except ValidationError as exc:
        err = exc.errors()[0]
        raise CliError(f"{'.'.join(map(str, err['loc'])) or 'settings'}: {err['msg']}") from None
    home = settings.ensure_home().resolve()
    try:
        app = create_app(settings, announce=lambda m: print(m, flush=True))
    except Exception as exc:  # noqa: BLE001 - e.g. the database is unreachable
        raise CliError(f"cannot prepare the database {settings.database_url.split('@')[-1]}: "
                       f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None
    # The backend's threads (route handlers, sample ingest) and its event loop share one
    # interpreter lock: a thread that waits for it waits up to the switch interval (default 5 ms)
    # at every hop, and an e-stop makes several (request, handler thread, the push to the
    # engine's WebSocket). 1 ms bounds each hop at little cost to throughput.
    sys.setswitchinterval(min(sys.getswitchinterval(), 1e-3))
    port = args.port or _free_port()
    token_file = home / "engine-token"
    if not args.no_engine or args.write_engine_token:
        ensure_engine_token(app.state.sessionmaker, token_file, None if args.no_engine else args.engine_name)
    study_token = home / "study-runner-token"   # its own credential: one token per process role
    if not args.no_engine and args.study_workers != 0:
        ensure_engine_token(app.state.sessionmaker, study_token)
    # no per-message deflate: every viewer of a run gets the same text, and compressing it once per
    # viewer (100 viewers: 100 zlib streams) was most of the backend's CPU under a lab day's load
    server = uvicorn.Server(uvicorn.Config(app, host=args.host, port=port, log_level="warning",
                                           ws="websockets-sansio" if _has_sansio() else "auto",
                                           ws_per_message_deflate=False))
    url_host = "127.0.0.1" if args.host in ("0.0.0.0", "::") else args.host
    url = f"http://{url_host}:{port}"
    supervisor = None
    if not args.no_engine:
        rig_port = args.rig_port or _free_port(socket.SOCK_DGRAM)
        py = [sys.executable, "-m", "qftlab"]
        children = [
            Child("rig-emulator", py + demo_emulator_args(rig_port), "rig-emulator listening on"),
            Child("engine", py + ["engine", "--backend", url, "--token-file", str(token_file),
                                  "--name", args.engine_name, "--rig", "virtual," + demo_rig_arg(rig_port),
                                  "--work-dir", str(home / "engine")], "engine registered as"),
        ]
        if args.study_workers != 0:
            workers = args.study_workers or max(1, len(os.sched_getaffinity(0)) - 1)
            children.append(Child("study-runner", py + [
                "study-runner", "--backend", url, "--token-file", str(study_token),
                "--name", f"{args.engine_name}-studies", "--workers", str(workers)], "qftlab study-runner"))
        supervisor = Supervisor(children, settings.COMPONENTS_FILE,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def start_children():
        while not server.started and not server.should_exit:
            time.sleep(0.05)
        if server.should_exit:
            return
        print(f"qftlab serving on {url}/ (API {url}/api/v1, docs {url}/docs)", flush=True)
        if supervisor is not None:
            supervisor.start()   # its own thread spawns (and respawns) the children

    t = threading.Thread(target=start_children, daemon=True)
    t.start()
    try:
        server.run()
    finally:
        t.join(timeout=5)
        if supervisor is not None:
            supervisor.stop()
    return 0


def _has_sansio() -> bool:
    try:
        import uvicorn.protocols.websockets.websockets_sansio_impl  # noqa: F401
        return True
    except ImportError:
        return False
