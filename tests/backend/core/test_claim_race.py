"""Engines racing for the queue never claim the same run (Postgres: FOR UPDATE SKIP LOCKED;
SQLite: compare-and-set), and every queued run is claimed exactly once."""

from __future__ import annotations

import threading

from sqlalchemy import select

from backend.crud import engines as crud
from backend.crud.users import issue_token
from backend.models import Engine, Experiment, Run


def _setup(app, n_runs: int, n_engines: int) -> list[int]:
    with app.state.sessionmaker() as s:
        exp = Experiment(name="race", request={})
        s.add(exp)
        s.flush()
        for _ in range(n_runs):
            s.add(Run(experiment_id=exp.id, record="elcentro", controller="passive-on", rig="virtual",
                      mode="fast", spec={"record": "elcentro"}))
        ids = []
        for k in range(n_engines):
            tok, _ = issue_token(s, kind="engine", name=f"e{k}")
            s.commit()
            ids.append(crud.register(s, f"racer-{k}", [{"name": "virtual", "kind": "virtual",
                                                        "hardware": False,
                                                         "limits": {}}], tok.id, "test").id)
        return ids


def test_racing_engines_claim_each_run_once(app):
    engine_ids = _setup(app, n_runs=60, n_engines=4)
    claimed: dict[int, list[int]] = {e: [] for e in engine_ids}
    barrier = threading.Barrier(len(engine_ids))
    errors = []

    def worker(eid):
        try:
            barrier.wait()
            with app.state.sessionmaker() as s:
                eng = s.get(Engine, eid)
                while True:
                    got = crud.claim(s, eng, f"engine:{eid}")
                    if got is None:
                        return
                    claimed[eid].append(got[0].id)
                    eng = s.get(Engine, eid)
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(e,)) for e in engine_ids]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors, errors
    all_claims = [r for v in claimed.values() for r in v]
    assert len(all_claims) == len(set(all_claims)) == 60
    assert sum(1 for v in claimed.values() if v) >= 2        # they really raced
    with app.state.sessionmaker() as s:
        rows = s.execute(select(Run.id, Run.engine_id, Run.state)).all()
    owner = {rid: e for e, v in claimed.items() for rid in v}
    assert all(state == "running" and owner[rid] == eng for rid, eng, state in rows)
