"""``qftlab serve``: migrate, seed, then run the backend (uvicorn) with one engine and one rig
emulator as child processes (stopped on exit). ``--no-engine`` runs the backend alone."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

__all__ = ["add_parser", "run", "ensure_engine_token"]


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("serve", help="start the backend, one engine and one rig emulator",
                              description=__doc__.splitlines()[0])
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="HTTP port (default 8000; 0 = any free port)")
    p.add_argument("--home", default=None, help="data directory (default $QFTLAB_HOME or ./var)")
    p.add_argument("--no-engine", action="store_true", help="do not start the engine and rig emulator")
    p.add_argument("--rig-port", type=int, default=0, help="rig emulator UDP port (default: a free one)")
    p.add_argument("--engine-name", default="local-engine", help="name of the child engine")
    p.add_argument("--write-engine-token", action="store_true",
                   help="with --no-engine: still write $QFTLAB_HOME/engine-token for engines started apart "
                        "(docker-compose)")
    p.set_defaults(func=run)


def _free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ensure_engine_token(sessionmaker, path: Path) -> str:
    """Reuse the engine token in ``path`` if still valid, else issue one and write it (mode 600)."""
    from backend.crud.audit import audit
    from backend.crud.users import issue_token, resolve_token

    with sessionmaker() as session:
        if path.exists():
            tok = path.read_text().strip()
            p = resolve_token(session, tok) if tok else None
            if p is not None and p.kind == "engine":
                return tok
        row, plain = issue_token(session, kind="engine", name="qftlab serve")
        audit(session, "qftlab-serve", "engine-token.create", f"token:{row.id}", {"file": str(path)})
        session.commit()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(plain + "\n")
    return plain


def _stop_children(children: list[subprocess.Popen]) -> None:
    for c in children:
        if c.poll() is None:
            c.terminate()
    deadline = time.monotonic() + 8
    for c in children:
        try:
            c.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.kill()
            c.wait()


def run(args) -> int:
    import uvicorn
    from pydantic import ValidationError

    from backend.core.config import Settings
    from backend.main import create_app
    from qftlab.cli import CliError
    from qftlab.proc import die_with_parent

    if not (0 <= args.port <= 65535):
        raise CliError(f"--port: must be 0..65535, got {args.port}")
    if not (0 <= args.rig_port <= 65535):
        raise CliError(f"--rig-port: must be 0..65535, got {args.rig_port}")
    try:
        settings = Settings(**({"QFTLAB_HOME": Path(args.home)} if args.home else {}))
    except ValidationError as exc:
        err = exc.errors()[0]
        raise CliError(f"{'.'.join(map(str, err['loc'])) or 'settings'}: {err['msg']}") from None
    home = settings.QFTLAB_HOME.resolve()
    home.mkdir(parents=True, exist_ok=True)
    try:
        app = create_app(settings, announce=lambda m: print(m, flush=True))
    except Exception as exc:  # noqa: BLE001 - e.g. the database is unreachable
        raise CliError(f"cannot prepare the database {settings.database_url.split('@')[-1]}: "
                       f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None
    port = args.port or _free_port()
    token_file = home / "engine-token"
    if not args.no_engine or args.write_engine_token:
        ensure_engine_token(app.state.sessionmaker, token_file)
    server = uvicorn.Server(uvicorn.Config(app, host=args.host, port=port, log_level="warning",
                                           ws="websockets-sansio" if _has_sansio() else "auto"))
    children: list[subprocess.Popen] = []
    url_host = "127.0.0.1" if args.host in ("0.0.0.0", "::") else args.host
    url = f"http://{url_host}:{port}"

    def start_children():
        while not server.started and not server.should_exit:
            time.sleep(0.05)
        if server.should_exit:
            return
        print(f"qftlab serving on {url}/ (API {url}/api/v1, docs {url}/docs)", flush=True)
        if args.no_engine:
            return
        rig_port = args.rig_port or _free_port(socket.SOCK_DGRAM)
        py = [sys.executable, "-m", "qftlab"]
        # the children die with serve even if it is SIGKILLed (no orphan engine or emulator)
        children.append(subprocess.Popen(py + ["rig-emulator", "--port", str(rig_port)],
                                         preexec_fn=die_with_parent))
        children.append(subprocess.Popen(py + [
            "engine", "--backend", url, "--token-file", str(token_file), "--name", args.engine_name,
            # measurement timeout 20 steps = 10 ms, the emulator's own watchdog: with the default 5 ms
            # a 2-core machine running all of this stalls the emulator long enough to trip runs
            "--rig", f"virtual,emulator=network:127.0.0.1:{rig_port}+timeout_steps=20",
            "--work-dir", str(home / "engine")],
            preexec_fn=die_with_parent))
        # PR_SET_PDEATHSIG follows the thread that forked: this one lives as long as the server
        while not server.should_exit:
            time.sleep(0.2)

    t = threading.Thread(target=start_children, daemon=True)
    t.start()
    try:
        server.run()
    finally:
        t.join(timeout=5)
        _stop_children(children)
    return 0


def _has_sansio() -> bool:
    try:
        import uvicorn.protocols.websockets.websockets_sansio_impl  # noqa: F401
        return True
    except ImportError:
        return False
