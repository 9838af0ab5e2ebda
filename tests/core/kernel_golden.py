"""Golden figures of the whole-run kernel, made by the code as it was before the kernel's speed-up
(main at 2a5ffc6) and kept in ``data/kernel_golden.json``: for every controller on the three
paper records at scale 0.4 (and one realism setting), a SHA-256 of the batch simulator's sample
rows and the study case indices (``CaseRunner``'s reduced kernel and tracking delay).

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


def make() -> dict:
    return {key: {"rows_sha256": digest(rows_of(rec, c, r)), "study_indices": study_indices(rec, c, r)}
            for key, rec, c, r in cases()}


if __name__ == "__main__":
    with open(PATH, "w") as f:
        json.dump(make(), f, indent=1, sort_keys=True)
        f.write("\n")
    print("wrote", PATH)
