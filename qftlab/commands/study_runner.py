"""``qftlab study-runner``: the study runner process -- claim queued studies from the backend and
run their cases on Dask (a local cluster, or ``--scheduler`` / ``$QFTLAB_DASK_SCHEDULER``).

It talks to the backend over HTTP with an engine token (``--token-file``, the one ``qftlab
serve`` writes), never to the database; stopped by SIGTERM/SIGINT, a study it was running
stays claimed by its name and is resumed, from what is stored, when it starts again.
"""

from __future__ import annotations

import signal
import socket
import sys
import threading

from qftlab.commands._common import CliError, read_token_file

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("study-runner", help="claim studies from a backend and run them on Dask",
                              description=__doc__.splitlines()[0].split(": ", 1)[1])
    p.add_argument("--backend", required=True, metavar="URL", help="the backend, e.g. http://127.0.0.1:8000")
    p.add_argument("--token-file", required=True, metavar="F", help="file holding an engine token")
    p.add_argument("--name", default=None, help="runner name (default: study-runner@<host>)")
    p.add_argument("--workers", type=int, default=None, help="local Dask workers (default: CPUs)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default $QFTLAB_DASK_SCHEDULER, else a local cluster)")
    p.add_argument("--batch", type=int, default=None, help="cases per Dask task (default: chosen)")
    p.add_argument("--poll-s", type=float, default=1.0, help="claim interval when idle (default 1)")
    p.add_argument("--priority", choices=("idle", "nice", "normal"), default="nice",
                   help="the Dask workers' CPU priority: nice (nice 19, the default), idle (SCHED_IDLE: "
                        "only CPU time no other task wants; starves on a busy shared box), normal")
    p.set_defaults(func=run)


def run(args) -> int:
    from rt_engine.engine.backend_client import BackendClient
    from rt_engine.studies.cluster import connect
    from rt_engine.studies.service import StudyService

    token = read_token_file(args.token_file)
    if not args.poll_s > 0:
        raise CliError(f"--poll-s: must be > 0, got {args.poll_s}")
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise CliError(f"--workers: must be 1..256, got {args.workers}")
    try:
        client = BackendClient(args.backend, token, timeout_s=30.0)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda s, f: stop.set())
    signal.signal(signal.SIGINT, lambda s, f: stop.set())
    try:
        cluster = connect(args.scheduler, args.workers, priority=args.priority)
    except OSError as exc:
        raise CliError(f"--scheduler: cannot reach {args.scheduler or 'the Dask scheduler'}: {exc}") from None
    name = args.name or f"study-runner@{socket.gethostname()}"
    print(f"qftlab study-runner {name}: Dask at {cluster.address} ({cluster.n_workers()} workers, "
          f"priority {args.priority})", flush=True)
    svc = StudyService(client, name, cluster, poll_s=args.poll_s, stop=stop, batch_size=args.batch,
                       log=lambda m: print(m, file=sys.stderr, flush=True))
    try:
        svc.serve()
    finally:
        cluster.close()
        client.close()
    return 0
