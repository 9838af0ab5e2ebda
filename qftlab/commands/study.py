"""`qftlab study`: run a study (parameter sweep / Monte-Carlo robustness) locally on Dask.

Without the backend: the cases of STUDY.json run on a local Dask cluster (``--workers N``
processes, default one per CPU) or an existing one (``--scheduler tcp://...`` or
``$QFTLAB_DASK_SCHEDULER``). ``--csv`` writes one row per case, ``--json`` prints the totals and
the summary. Bad input exits 2 naming the field.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

from qftlab.commands._common import CliError

__all__ = ["add_parser", "run", "write_csv"]


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("study", help="run a study (sweep / Monte-Carlo) locally on Dask",
                              description=__doc__.splitlines()[0].split(": ", 1)[1])
    p.add_argument("spec", metavar="STUDY.json", help="the study spec (docs/studies.md)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPUs)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default $QFTLAB_DASK_SCHEDULER, else a local cluster)")
    p.add_argument("--batch", type=int, default=None, help="cases per Dask task (default: chosen)")
    p.add_argument("--csv", default=None, metavar="PATH", help="write one row per case")
    p.add_argument("--json", action="store_true", help="print one JSON object (no progress bar)")
    p.add_argument("--priority", choices=("normal", "nice", "idle"), default="normal",
                   help="the workers' CPU priority (idle: SCHED_IDLE, nice: nice 19; default normal)")
    p.set_defaults(func=run)


def _load(path: str) -> dict:
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise CliError(f"STUDY.json: cannot read {path}: {exc.strerror or exc}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CliError(f"STUDY.json: {path} is not valid JSON (line {exc.lineno}: {exc.msg})") from None


def write_csv(path, spec, results) -> None:
    """One row per case, by index (``rt_engine.core.study.table``)."""
    from rt_engine.core.study.table import table_header, table_row, varied_columns

    varied = varied_columns(spec)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(table_header(spec))
        for r in sorted(results, key=lambda r: r["index"]):
            w.writerow(table_row(spec, r, varied))


def run(args) -> int:
    from qftlab.progress import Progress
    from rt_engine.core.study import StudyError, check_study, summarise
    from rt_engine.studies.cluster import connect
    from rt_engine.studies.runner import BatchScheduler

    if args.workers is not None and not 1 <= args.workers <= 256:
        raise CliError(f"--workers: must be 1..256, got {args.workers}")
    if args.batch is not None and not 1 <= args.batch <= 10000:
        raise CliError(f"--batch: must be 1..10000, got {args.batch}")
    if args.scheduler is not None and not args.scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise CliError(f"--scheduler: must be tcp://HOST:PORT, got {args.scheduler!r}")
    try:
        spec = check_study(_load(args.spec))
    except StudyError as exc:
        raise CliError(str(exc)) from None
    if args.csv:
        try:
            Path(args.csv).open("w").close()
        except OSError as exc:
            raise CliError(f"--csv: cannot write {args.csv}: {exc.strerror or exc}") from None
    t0 = time.monotonic()
    try:
        cluster = connect(args.scheduler, args.workers, priority=args.priority)
    except OSError as exc:
        raise CliError(f"--scheduler: cannot reach {args.scheduler or 'the Dask scheduler'}: {exc}") from None
    results: list[dict] = []
    n = spec.n_cases
    try:
        with Progress(f"study ({n} cases)", enabled=not args.json, unit="case") as bar:
            def sink(batch):
                results.extend(batch)
                bar(len(results), n)

            out = BatchScheduler(cluster, args.batch).run(spec.to_dict(), list(range(n)), sink)
    finally:
        cluster.close()
    wall = time.monotonic() - t0
    if args.csv:
        write_csv(args.csv, spec, results)
    summary = summarise(spec, results)
    answer = {"cases": n, "done": out.done, "failed": out.failed, "tripped": out.tripped,
              "wall_s": round(wall, 3),
              "cases_per_s": round(out.done / out.wall_s, 3) if out.wall_s else None,
              "summary": summary}
    if args.csv:
        answer["csv"] = args.csv
    if args.json:
        print(json.dumps(answer, default=_json_default, allow_nan=False))
    else:
        _print_summary(answer)
    return 0


def _json_default(v):
    return float(v)


def _print_summary(a: dict) -> None:
    print(f"{a['done']}/{a['cases']} cases ({a['failed']} failed, {a['tripped']} tripped) in "
          f"{a['wall_s']:.1f} s, {a['cases_per_s'] or 0:.1f} cases/s")
    for g in a["summary"]["groups"]:
        vals = ", ".join(f"{k}={v}" for k, v in g["values"].items()) or "all cases"
        j1 = (g["stats"].get("J1") or {})
        fr = g["fractions"]
        j1s = f"J1 p50 {j1['p50']:.3f} p95 {j1['p95']:.3f}" if j1 else "J1 -"
        share = fr.get("J1<1")
        print(f"  {vals}: n={g['n']}, {j1s}, P(J1<1)={share if share is None else round(share, 3)}, "
              f"tripped {g['counts']['tripped']}, failed {g['counts']['failed']}")
