"""Golden figures of the whole-run kernel, made by the code as it was before the kernel's speed-up
(main at 2a5ffc6) and kept in ``data/kernel_golden.json``: for every controller on the three
paper records at scale 0.4 (and one realism setting), a SHA-256 of the batch simulator's sample
rows, checkpoints of those rows (every ``CHECK_EVERY``-th row, each channel's peak and RMS) and
the study case indices (``CaseRunner``'s reduced kernel and tracking delay).

Why checkpoints beside the digest: the model-based law's rows differ in the last bits between
hosts (the host that wrote the first file and an AMD EPYC host of 2026-12-21, where the code
before the speed-up -- main at 393ab60, whose kernel is 2a5ffc6's -- gives that host's digests,
not the file's; the other four controllers agree bit for bit on both). The file keeps each
host's digests (``rows_sha256``, a list), each checked against the pre-speed-up code on that
host; a host whose digest is not listed is held to the checkpoints at ``CHECK_RTOL`` of each
channel's peak (a one-ulp change of the ground motion moves the rows by <= 1e-16 of the peak;
any change of the kernel's arithmetic, far more).

    PYTHONPATH=. .venv/bin/python tests/core/kernel_golden.py   # rewrites the file: only on purpose
"""

from __future__ import annotations

import hashlib
import json
import os

import numpy as np

from rt_engine.core.channels import N_CHANNELS
from rt_engine.core.hybrid import Stepper
from rt_engine.core.model.ground_motion import load_record
from rt_engine.core.params import Realism, SimulationParams

PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "kernel_golden.json")
RECORDS = ("elcentro", "lomaprieta", "northridge")
CONTROLLERS = ("uncontrolled", "passive-off", "passive-on", "clipped-qft", "model-qft")
REALISM = {"lvdt_noise_m": 2e-6, "loadcell_noise_n": 3.0, "adc_bits": 16, "extra_delay_steps": 2, "seed": 7}
SCALE = 0.4
CHECK_EVERY = 5000   # rows between checkpoints (2.5 s at Ts = 0.5 ms)
CHECK_RTOL = 1e-9    # of each channel's peak, for a host whose digest is not in the file


def cases():
    """(key, record, controller, realism dict or None) of every golden entry."""
    for rec in RECORDS:
        for c in CONTROLLERS:
            yield f"{rec}/{c}", rec, c, None
    for c in CONTROLLERS[1:]:
        yield f"elcentro/{c}/realism", "elcentro", c, REALISM


def rows_of(record: str, controller: str, realism: dict | None) -> np.ndarray:
    p = SimulationParams(controller=controller, realism=Realism(**realism) if realism else Realism())
    ag = load_record(record, SCALE).resample(p.dt)
    st = Stepper(p, ag)
    out = np.empty((st.n_steps + 1, N_CHANNELS))
    out[0] = st.initial_row
    st.run(out[1:])
    return out


def digest(rows: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(rows, dtype="<f8").tobytes()).hexdigest()


def study_indices(record: str, controller: str, realism: dict | None) -> dict:
    from rt_engine.core.study import CaseRunner

    base = {"record": record, "scale": SCALE, "controller": controller}
    if realism:
        base["realism"] = realism
    return CaseRunner({"base": base}).run(0)["indices"]


def checkpoints(rows: np.ndarray) -> dict:
    """Rows every ``CHECK_EVERY`` steps and the last, each channel's peak |x| and RMS."""
    return {"rows": rows[::CHECK_EVERY].tolist() + [rows[-1].tolist()],
            "peak": np.abs(rows).max(axis=0).tolist(), "rms": np.sqrt(np.mean(rows ** 2, axis=0)).tolist()}


def make() -> dict:
    out = {}
    for key, rec, c, r in cases():
        rows = rows_of(rec, c, r)
        out[key] = {"rows_sha256": [digest(rows)], "checkpoints": checkpoints(rows),
                    "study_indices": study_indices(rec, c, r)}
    return out


if __name__ == "__main__":
    with open(PATH, "w") as f:
        json.dump(make(), f, indent=1, sort_keys=True)
        f.write("\n")
    print("wrote", PATH)
