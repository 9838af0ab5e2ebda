"""Study workers below the paced engine: ``lower_priority`` puts a process on SCHED_IDLE (or nice
19), and a local cluster made with ``priority="idle"`` runs every case in such workers (real
worker processes; the pytest process itself is never reniced)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from rt_engine.studies import tasks
from rt_engine.studies.cluster import connect
from rt_engine.studies.runner import BatchScheduler

SPEC = {"base": {"record": "elcentro", "duration": 0.5},
        "grid": [{"param": "controller", "values": ["passive-on", "clipped-qft"]}]}


def _in_child(code: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_lower_priority_in_a_process():
    got = _in_child("import json; from rt_engine.studies.tasks import lower_priority, current_priority;"
                    "a = lower_priority('idle'); b = lower_priority('normal');"
                    "print(json.dumps({'a': a, 'b': b, **current_priority()}))")
    assert got["a"] in ("idle", "nice") and got["b"] == got["a"]       # never raised back
    assert got["idle"] if got["a"] == "idle" else got["nice"] == 19
    got = _in_child("import json; from rt_engine.studies.tasks import lower_priority, current_priority;"
                    "a = lower_priority('nice'); print(json.dumps({'a': a, **current_priority()}))")
    assert got["a"] == "nice" and got["nice"] == 19 and not got["idle"]
    with pytest.raises(ValueError, match="priority"):
        tasks.lower_priority("realtime")


def test_local_cluster_workers_run_cases_at_idle_priority():
    cluster = connect(workers=1, priority="idle")
    try:
        got = []
        out = BatchScheduler(cluster).run(SPEC, [0, 1], lambda rs: got.extend(rs) and None)
        assert out.done == 2 and sorted(r["index"] for r in got) == [0, 1]
        assert all(r["status"] == "ok" for r in got)
        prio = list(cluster.client.run(tasks.current_priority).values())
        assert prio and all(p["idle"] or p["nice"] == 19 for p in prio)
        assert all(p["pid"] != os.getpid() for p in prio)
    finally:
        cluster.close()
    assert os.nice(0) < 19 or os.sched_getscheduler(0) != getattr(os, "SCHED_IDLE", -1)
