"""What an export holds, gathered from the database with short sessions (no connection is held
while the file is written or downloaded): named columns with units, and the metadata.

- a run: every stored sample row, one column per channel (``rt_engine.core.channels``), and the
  run's record, scale, controller, law parameters, Ts, spec, snapshot, telemetry, indices, the
  paper's Table 2 values and the provenance;
- a comparison: one row per run (J1..J6, tracking indices, the paper's values beside them) and
  each run's metadata;
- a study: one row per case (the varied parameters, the indices) and the study's spec.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime

import numpy as np
from sqlalchemy import select

from backend.crud.runs import get_indices, get_run
from backend.crud.studies import case_public, get_study, study_public
from backend.models import Run, RunSignalChunk, StudyCase
from rt_engine.core.channels import CHANNELS, N_CHANNELS
from rt_engine.core.paper import J_KEYS, J_UNITS, TRACKING_KEYS, earthquake_of, paper_values

__all__ = ["Table", "run_table", "compare_table", "study_table", "run_meta", "run_stem", "slug",
           "read_signals", "INDEX_UNITS", "PAPER_CITATION", "provenance"]

PAPER_CITATION = ("Zapateiro, Karimi, Luo, Spencer: real-time hybrid testing of semiactive control "
                  "strategies (QFT) for vibration reduction in a structure with an MR damper; Table 2")
INDEX_UNITS = {**J_UNITS, "tracking_delay_ms": "ms", "tracking_rms_pct": "%", "tracking_peak_pct": "%",
               "stroke_m": "m", "force_n": "N", "velocity_mps": "m/s", "voltage_max": "V", "drift_m": "m",
               "uncontrolled_peak_acc": "m/s^2", "uncontrolled_rms_acc": "m/s^2"}
SIGNAL_BATCH = 100        # stored chunks read per short session
CASE_BATCH = 2000         # study cases read per short session


@dataclass
class Table:
    """Columns (name -> float array, or list of str) of equal length, their units, the metadata."""

    group: str                      # "signals" | "indices" | "cases": the columns' group name
    stem: str                       # the file name without extension, e.g. run-17-elcentro-model-qft
    columns: dict[str, object]
    units: dict[str, str]
    meta: dict
    descriptions: dict[str, str] = field(default_factory=dict)

    @property
    def n_rows(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0


def slug(s: object, limit: int = 40) -> str:
    return re.sub(r"[^a-z0-9]+", "-", str(s or "").lower()).strip("-")[:limit].strip("-") or "x"


def run_stem(run: Run) -> str:
    """``run-17-elcentro-model-qft``: the run's id, record and controller."""
    return f"run-{run.id}-{slug(run.record)}-{slug(run.controller)}"


def _iso(t: datetime | None) -> str | None:
    return None if t is None else t.replace(tzinfo=UTC).isoformat()


def provenance(snapshot: dict | None) -> dict | None:
    """The reproducibility facts the engine stored in the snapshot (flat): versions, git commit,
    spec/record/snapshot sha256. None before the run started."""
    if not snapshot or not isinstance(snapshot.get("software"), dict):
        return None
    prov = snapshot.get("provenance")
    return {**snapshot["software"], **(prov if isinstance(prov, dict) else {})}


def run_meta(run: Run, indices: dict | None) -> dict:
    """Everything that says which run a file holds and how it was made."""
    spec = run.spec or {}
    return {
        "run_id": run.id, "experiment_id": run.experiment_id, "experiment_name": run.experiment_name,
        "state": run.state, "partial": run.state != "completed", "reason": run.reason,
        "fail_cause": run.fail_cause, "trip_step": run.trip_step,
        "record": run.record, "earthquake": earthquake_of(run.record), "scale": spec.get("scale"),
        "controller": run.controller, "law": spec.get("law"), "controller_tf": spec.get("controller_tf"),
        "design_id": spec.get("design_id"), "Ts": spec.get("dt"), "Ts_unit": "s",
        "duration": spec.get("duration"), "rig": run.rig, "mode": run.mode, "hardware": run.hardware,
        "n_steps": run.n_steps, "n_stored": run.n_stored, "stored_until": run.stored_until,
        "created_at": _iso(run.created_at), "started_at": _iso(run.started_at),
        "finished_at": _iso(run.finished_at), "notes": run.notes, "tags": list(run.tags or []),
        "units": {c.name: c.unit for c in CHANNELS},
        "channels": [{"name": c.name, "unit": c.unit, "description": c.description} for c in CHANNELS],
        "indices": indices, "index_units": {k: INDEX_UNITS[k] for k in (*J_KEYS, *TRACKING_KEYS)},
        "paper_table2": paper_values(run.record, run.controller),
        "spec": spec, "snapshot": run.snapshot, "telemetry": run.telemetry,
        "provenance": provenance(run.snapshot),
    }


def _stamp(meta: dict) -> dict:
    from rt_engine import __version__

    return {**meta, "exported_at": datetime.now(UTC).isoformat(), "exported_by": f"qftlab {__version__}"}


def read_signals(sessionmaker, run_id: int) -> tuple[np.ndarray, np.ndarray]:
    """(row indices, rows ``k x N_CHANNELS``) of every stored row in order, ``SIGNAL_BATCH``
    chunks per short session; rows in a gap are absent."""
    parts, idx = [], []
    after = -1
    while True:
        with sessionmaker() as s:
            got = s.execute(select(RunSignalChunk.start, RunSignalChunk.n, RunSignalChunk.data)
                            .where(RunSignalChunk.run_id == run_id, RunSignalChunk.start > after)
                            .order_by(RunSignalChunk.start).limit(SIGNAL_BATCH)).all()
        for start, n, data in got:
            parts.append(np.frombuffer(data, dtype="<f8").reshape(-1, N_CHANNELS))
            idx.append(np.arange(start, start + n, dtype=np.int64))
        if len(got) < SIGNAL_BATCH:
            break
        after = got[-1].start
    if not parts:
        return np.zeros(0, np.int64), np.zeros((0, N_CHANNELS))
    rows, a = np.concatenate(idx), np.concatenate(parts)
    if len(rows) > 1 and not np.all(np.diff(rows) > 0):     # overlapping chunks: each row once
        rows, first = np.unique(rows, return_index=True)
        a = a[first]
    return rows, a


def run_table(sessionmaker, run_id: int) -> Table:
    with sessionmaker() as s:
        run = get_run(s, run_id)
        meta = run_meta(run, get_indices(s, run_id))
        stem = run_stem(run)
    rows, a = read_signals(sessionmaker, run_id)
    cols: dict[str, object] = {c.name: a[:, i].copy() for i, c in enumerate(CHANNELS)}
    cols["row"] = rows.astype(np.float64)
    units = {**{c.name: c.unit for c in CHANNELS}, "row": "1"}
    desc = {**{c.name: c.description for c in CHANNELS}, "row": "sample index (step) of the row"}
    meta["n_rows"] = len(rows)
    return Table("signals", stem, cols, units, _stamp(meta), desc)


def _num(v) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return math.nan
    return float(v)


def compare_table(sessionmaker, ids: list[int]) -> Table:
    """One row per run, in the order asked; unknown ids: NotFound (404)."""
    runs = []
    with sessionmaker() as s:
        for i in ids:
            run = get_run(s, i)
            runs.append(run_meta(run, get_indices(s, i)))
    cols: dict[str, object] = {
        "run_id": np.array([m["run_id"] for m in runs], dtype=np.float64),
        "record": [m["record"] for m in runs], "earthquake": [m["earthquake"] or "" for m in runs],
        "scale": np.array([_num(m["scale"]) for m in runs]),
        "controller": [m["controller"] for m in runs], "state": [m["state"] for m in runs],
        "Ts": np.array([_num(m["Ts"]) for m in runs])}
    units = {"run_id": "1", "record": "", "earthquake": "", "scale": "1", "controller": "", "state": "",
             "Ts": "s"}
    for k in (*J_KEYS, *TRACKING_KEYS):
        cols[k] = np.array([_num((m["indices"] or {}).get(k)) for m in runs])
        units[k] = INDEX_UNITS[k]
    for k in J_KEYS:
        cols[f"paper_{k}"] = np.array([_num((m["paper_table2"] or {}).get(k)) for m in runs])
        units[f"paper_{k}"] = INDEX_UNITS[k]
    shown = "-".join(str(i) for i in ids[:6]) + (f"-and-{len(ids) - 6}-more" if len(ids) > 6 else "")
    meta = {"kind": "comparison", "run_ids": ids, "paper": PAPER_CITATION, "runs": runs,
            "index_units": {k: INDEX_UNITS[k] for k in (*J_KEYS, *TRACKING_KEYS)}}
    return Table("indices", f"compare-runs-{shown}", cols, units, _stamp(meta))


def _column(values: list) -> object:
    if all(v is None or (isinstance(v, int | float) and not isinstance(v, bool)) for v in values):
        return np.array([_num(v) for v in values], dtype=np.float64)
    return ["" if v is None else (v if isinstance(v, str) else str(v)) for v in values]


def study_table(sessionmaker, study_id: int) -> Table:
    """One row per stored case, by index: group, sample, status, reason, varied parameters, indices."""
    from rt_engine.core.study import parse_study
    from rt_engine.core.study.run import RESULT_INDEX_KEYS
    from rt_engine.core.study.table import varied_columns

    with sessionmaker() as s:
        study = get_study(s, study_id)
        pub = study_public(study)
    spec = parse_study(pub["spec"])
    varied = varied_columns(spec)
    cases: list[dict] = []
    after = -1
    while True:
        with sessionmaker() as s:
            got = s.scalars(select(StudyCase).where(StudyCase.study_id == study_id,
                                                    StudyCase.case_index > after)
                            .order_by(StudyCase.case_index).limit(CASE_BATCH)).all()
            cases += [case_public(c) for c in got]
        if len(got) < CASE_BATCH:
            break
        after = got[-1].case_index
    cols: dict[str, object] = {
        "index": np.array([c["index"] for c in cases], dtype=np.float64),
        "group": np.array([c["group"] for c in cases], dtype=np.float64),
        "sample": np.array([c["sample"] for c in cases], dtype=np.float64),
        "status": [c["status"] for c in cases], "reason": [c["reason"] or "" for c in cases]}
    units = {"index": "1", "group": "1", "sample": "1", "status": "", "reason": ""}
    for p in varied:
        cols[p] = _column([c["varied"].get(p) for c in cases])
        units[p] = ""
    for k in RESULT_INDEX_KEYS:
        cols[k] = _column([c["indices"].get(k) for c in cases])
        units[k] = INDEX_UNITS.get(k, "")
    study = {k: (_iso(v) if isinstance(v, datetime) else v) for k, v in pub.items()}
    meta = {"kind": "study", "study": study,
            "varied": varied, "index_units": {k: INDEX_UNITS.get(k, "") for k in RESULT_INDEX_KEYS},
            "n_rows": len(cases)}
    return Table("cases", f"study-{study_id}-{slug(pub['name'] or 'cases')}", cols, units, _stamp(meta))
