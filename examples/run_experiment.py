"""Queue the paper's three controllers on El Centro, wait, print Table-2 style indices.

    .venv/bin/python examples/run_experiment.py --url http://127.0.0.1:8000 --user admin --password ...
"""

from __future__ import annotations

import argparse

from qftlab.client import Client


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--user", default="admin")
    ap.add_argument("--password", required=True)
    ap.add_argument("--record", default="elcentro")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--csv", default=None, help="also download the last run's signals here")
    args = ap.parse_args()
    with Client(args.url, username=args.user, password=args.password) as c:
        ids = c.submit({"record": args.record, "duration": args.duration, "name": "example",
                        "batch": {"controllers": ["passive-off", "clipped-qft", "model-qft"]}})
        for rid in ids:
            run = c.wait(rid)
            print(f"run {rid} {run['controller']}: {run['state']}")
        print(c.indices_csv(ids), end="")
        if args.csv:
            print("signals written to", c.download_csv(ids[-1], args.csv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
