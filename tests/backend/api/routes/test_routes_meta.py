"""GET /api/v1/meta: the core's facts the browser uses, straight from the core."""

from __future__ import annotations

import pytest

from rt_engine.core.channels import CHANNELS
from rt_engine.core.control.laws import CONTROLLER_LABELS, CONTROLLERS
from rt_engine.core.params import SimulationParams
from rt_engine.core.runspec import MAX_DT, MAX_DURATION_S, MAX_SCALE, MODES, QFT_CONTROLLERS, RunSpec
from rt_engine.core.safety import LIMIT_KEYS, PEAK_KEYS, Limits


def test_meta_is_the_cores(client, viewer):
    r = client.get("/api/v1/meta", headers=viewer)
    assert r.status_code == 200, r.text
    m = r.json()
    assert [c["name"] for c in m["controllers"]] == list(CONTROLLERS)
    assert {c["name"]: c["label"] for c in m["controllers"]} == CONTROLLER_LABELS
    assert {c["name"] for c in m["controllers"] if c["qft"]} == set(QFT_CONTROLLERS)
    # the live page hides tracking and damper panels for runs without a damper
    assert {c["name"] for c in m["controllers"] if not c["damper"]} == {"uncontrolled"}
    assert m["modes"] == list(MODES)
    assert [(c["name"], c["unit"], c["description"]) for c in m["channels"]] == [
        (c.name, c.unit, c.description) for c in CHANNELS]
    assert [k["key"] for k in m["limit_keys"]] == list(Limits().to_dict())
    assert m["limit_keys"] == [{"key": k.key, "unit": k.unit, "label": k.label, "lower": k.lower,
                                "peak": k.peak, "shown_factor": k.shown_as[0], "shown_unit": k.shown_as[1]}
                               for k in LIMIT_KEYS]
    assert m["peak_keys"] == list(PEAK_KEYS)
    assert m["dt"] == {"default": 5e-4, "exclusive_min": 0.0, "max": MAX_DT}
    assert m["scale"]["max"] == MAX_SCALE and m["duration"]["max"] == MAX_DURATION_S
    assert m["dt_rk4_limit"] == pytest.approx(SimulationParams().dt_limit())
    assert m["defaults"] == RunSpec().to_dict()


def test_meta_needs_a_token(client):
    assert client.get("/api/v1/meta").status_code == 401
