"""POST /api/v1/experiments/check: the pre-run envelope check (the spec predicted on the virtual rig
against the rig's hard limits tightened by the lab's and the spec's), and the queue refusing a
hardware run whose prediction exceeds them. On SQLite and on Postgres (the ``db`` fixture)."""

from __future__ import annotations

import secrets

import numpy as np
import pytest

from rt_engine.core.model.ground_motion import load_record
from rt_engine.core.params import SimulationParams
from rt_engine.core.safety import EnvelopeError, Limits, envelope_peaks
from rt_engine.engine.executor import predict, prepare_run
from rt_engine.rigs.base import Rig

CHECK = "/api/v1/experiments/check"
PEAK_KEYS = ("stroke_m", "force_n", "velocity_mps", "voltage_max", "drift_m")
HW = "bench1"   # the hardware rig the tests register (kind network, as the rig emulator's)
SPEC = {"record": "elcentro", "controller": "clipped-qft", "duration": 2.0}
# El Centro x 0.4, clipped QFT, first 2 s (predicted): stroke 0.33 mm, force 1016 N


class _HardwareRig(Rig):
    """Only what ``prepare_run`` looks at: a name, hard limits, ``hardware``."""

    kind = "network"
    hardware = True

    def prepare(self, setup):   # pragma: no cover - never run
        raise AssertionError

    def initial_row(self, row):   # pragma: no cover
        raise AssertionError

    def step(self, k, row):   # pragma: no cover
        raise AssertionError


@pytest.fixture
def hw(client, engine_headers):
    """Register an engine advertising a hardware network rig with the default hard limits and the
    virtual rig; returns the hard limits."""
    hard = Limits().to_dict()
    r = client.post("/api/v1/engine/register", headers=engine_headers, json={
        "name": f"hw-{secrets.token_hex(3)}",
        "rigs": [{"name": "virtual", "kind": "virtual", "hardware": False, "limits": hard},
                 {"name": HW, "kind": "network", "hardware": True, "limits": hard,
                  "address": "127.0.0.1:9100"}]})
    assert r.status_code == 200, r.text
    return hard


def _check(client, h, **body):
    return client.post(CHECK, headers=h, json={**SPEC, **body})


def _runs(client, h) -> int:
    return client.get("/api/v1/runs", headers=h).json()["count"]


def test_virtual_rig_ok_with_the_peaks_of_an_independent_prediction(client, viewer):
    r = _check(client, viewer, scale=0.3)
    assert r.status_code == 200, r.text
    v = r.json()
    assert v["ok"] is True and v["queueable"] is True and v["violations"] == []
    assert v["rig"] == "virtual" and v["hardware"] is False
    assert v["record"] == "elcentro" and v["controller"] == "clipped-qft" and v["n_steps"] == 4000
    assert v["limits"] == pytest.approx(Limits().to_dict())   # no engine advertises it: the defaults
    # the same spec, straight through the core, nothing of the backend in between
    params = SimulationParams(dt=5e-4, controller="clipped-qft", scale=0.3)
    ag = load_record("elcentro", 0.3).resample(5e-4, 2.0)
    want = envelope_peaks(predict(params, ag))
    assert want["stroke_m"] > 1e-5 and want["force_n"] > 100     # a prediction that moved
    assert v["peaks"] == pytest.approx(want, rel=1e-12)
    assert v["runs"] == [{k: v[k] for k in v if k != "runs"}]    # one run: the answer is its check
    # another scale is another prediction (the answer is not a constant)
    other = _check(client, viewer, scale=0.6).json()["peaks"]
    assert other["stroke_m"] > v["peaks"]["stroke_m"] and other["drift_m"] > v["peaks"]["drift_m"]


@pytest.mark.parametrize("limits, words", [
    ({"stroke_m": 1e-4, "force_n": 100}, ["predicted stroke", "predicted force"]),
    ({"voltage_max": 4.0}, []),   # a lower voltage limit clamps the law's voltage: no violation
    ({}, []),
], ids=["stroke+force", "voltage-clamped", "ok"])
def test_hardware_rig_verdict_is_the_engines_own_pre_run_check(client, viewer, hw, limits, words):
    r = _check(client, viewer, rig=HW, mode="realtime", limits=limits)
    assert r.status_code == 200, r.text
    v = r.json()
    assert v["hardware"] is True and v["rig"] == HW
    assert v["ok"] is (not words) and v["queueable"] is (not words)
    for w in words:
        assert any(w in x for x in v["violations"]), v["violations"]
    for key, value in limits.items():
        assert v["limits"][key] == value
    assert v["peaks"]["voltage_max"] <= v["limits"]["voltage_max"]   # predicted as it runs: clamped
    # the engine, at claim time, on a hardware rig with these hard limits, refuses exactly these
    rig = _HardwareRig(HW, Limits.from_dict(hw))
    spec = {**SPEC, "rig": HW, "mode": "realtime", "limits": limits}
    if words:
        with pytest.raises(EnvelopeError) as exc:
            prepare_run(spec, rig)
        assert exc.value.violations == v["violations"]
    else:
        prep = prepare_run(spec, rig)
        assert prep.envelope == pytest.approx(v["peaks"], rel=1e-12)


def test_stroke_and_force_violations_are_named_with_values(client, viewer, hw):
    v = _check(client, viewer, rig=HW, mode="realtime", limits={"stroke_m": 1e-4, "force_n": 100}).json()
    assert v["ok"] is False and len(v["violations"]) == 2, v
    stroke, force = v["violations"]
    assert stroke.startswith("predicted stroke") and "exceeds the limit 0.1 mm" in stroke
    assert force.startswith("predicted force") and "exceeds the limit 100 N" in force
    assert v["peaks"]["stroke_m"] > 1e-4 and v["peaks"]["force_n"] > 100


def test_lab_limits_tighter_than_the_spec_are_used(client, admin, viewer, hw):
    r = client.put(f"/api/v1/rigs/{HW}/limits", headers=admin, json={"limits": {"stroke_m": 2e-4}})
    assert r.status_code == 200, r.text
    # the spec asks for a looser stroke (lab wins) and a tighter force (spec wins)
    v = _check(client, viewer, rig=HW, mode="realtime", limits={"stroke_m": 5e-3, "force_n": 2500}).json()
    assert v["limits"]["stroke_m"] == 2e-4 and v["limits"]["force_n"] == 2500
    assert v["ok"] is False and v["violations"] == [v["violations"][0]]
    assert "exceeds the limit 0.2 mm" in v["violations"][0]
    # without the lab limit the same spec passes
    assert client.delete(f"/api/v1/rigs/{HW}/limits", headers=admin).status_code == 204
    v = _check(client, viewer, rig=HW, mode="realtime", limits={"stroke_m": 5e-3, "force_n": 2500}).json()
    assert v["ok"] is True and v["limits"]["stroke_m"] == 5e-3


def test_the_rigs_hard_limits_bound_everything(client, admin, viewer):
    # two engines advertise the rig: the tighter hard force limit of the two holds; a limit only
    # one advertises is that one's (even looser than the default); the rest are the defaults
    # (a bad value such as drift_m -1 is refused at registration: test_engine_identity.py)
    for adv in ({"force_n": 3000, "stroke_m": 0.05, "warp": 1}, {"force_n": 800}):
        tok = client.post("/api/v1/engines/tokens", headers=admin, json={}).json()["token"]   # one each
        r = client.post("/api/v1/engine/register", headers={"Authorization": f"Bearer {tok}"}, json={
            "name": f"hw-{secrets.token_hex(3)}",
            "rigs": [{"name": HW, "kind": "network", "hardware": True, "limits": adv}]})
        assert r.status_code == 200, r.text
    v = _check(client, viewer, rig=HW, mode="realtime").json()
    assert v["limits"] == {**Limits().to_dict(), "force_n": 800, "stroke_m": 0.05}   # (junk ignored)
    assert v["ok"] is False and v["violations"] == [v["violations"][0]]
    assert "exceeds the limit 800 N" in v["violations"][0]
    # an override looser than a hard limit: the engine refuses such a run, and says so here
    v = _check(client, viewer, rig=HW, mode="realtime", limits={"force_n": 2000, "stroke_m": 0.08}).json()
    assert v["limits"]["force_n"] == 800 and v["limits"]["stroke_m"] == 0.05
    assert any("limits.stroke_m: 0.08 exceeds the rig's hard limit 0.05" in x for x in v["violations"]), v
    assert any("limits.force_n: 2000.0 exceeds the rig's hard limit 800" in x for x in v["violations"]), v


@pytest.mark.parametrize("body, loc, words", [
    ({"scale": 0}, ["body", "scale"], "greater than 0"),
    ({"dt": 1e-3}, ["body", "dt"], "stability"),
    ({"duration": 601}, ["body", "duration"], "less than or equal"),
    ({"dt": 1e-6, "duration": 100}, ["body", "duration"], "at most"),
    ({"controller": "pid"}, ["body", "controller"], "clipped-qft"),
    ({"record": "atlantis"}, ["body", "record"], "unknown record"),
    ({"record": {"upload_id": 999}}, ["body", "record", "upload_id"], "no uploaded record"),
    ({"rig": "moon-rig"}, ["body", "rig"], "unknown rig"),
    ({"rig": HW, "mode": "fast"}, ["body", "mode"], "realtime"),
    ({"design_id": 999}, ["body", "design_id"], "no design"),
    ({"limits": {"warp_factor": 9}}, ["body", "limits", "warp_factor"], "unknown limit"),
    ({"limits": {"stroke_m": -1}}, ["body", "limits", "stroke_m"], "> 0"),
    ({"limits": {"force_n": "lots"}}, ["body", "limits", "force_n"], "number"),
    ({"colour": "red"}, ["body", "colour"], "Extra inputs"),
    ({"batch": {"records": ["elcentro", "nope"]}}, ["body", "batch", "records", 1], "unknown record"),
], ids=lambda v: str(v)[:30])
def test_bad_input_is_422_naming_the_field(client, viewer, hw, body, loc, words):
    r = _check(client, viewer, **body)
    assert r.status_code == 422, r.text
    errs = r.json()["errors"]
    assert any(e["loc"][:len(loc)] == loc for e in errs), errs
    assert words in r.json()["detail"]


def test_anonymous_is_401_and_a_check_is_not_audited(client, admin, viewer):
    assert client.post(CHECK, json=SPEC).status_code == 401
    assert client.post(CHECK, headers={"Authorization": "Bearer nope"}, json=SPEC).status_code == 401
    before = client.get("/api/v1/audit?limit=1000", headers=admin).json()["count"]
    runs = _runs(client, viewer)
    assert _check(client, viewer).status_code == 200
    assert _check(client, viewer, batch={"controllers": ["passive-on", "model-qft"]}).status_code == 200
    assert client.get("/api/v1/audit?limit=1000", headers=admin).json()["count"] == before
    assert _runs(client, viewer) == runs


def test_queue_refuses_a_hardware_run_beyond_the_limits_and_stores_nothing(client, operator, hw):
    before = _runs(client, operator)
    tight = {"stroke_m": 1e-4, "force_n": 100}
    r = client.post("/api/v1/experiments", headers=operator,
                    json={**SPEC, "rig": HW, "mode": "realtime", "limits": tight})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["loc"] == ["body", "limits"]
    detail = r.json()["detail"]
    assert "not queued" in detail and "predicted stroke" in detail and "predicted force" in detail
    assert _runs(client, operator) == before
    # within the limits it is queued; on the virtual rig the engine trips it instead (queued too)
    r = client.post("/api/v1/experiments", headers=operator, json={**SPEC, "rig": HW, "mode": "realtime"})
    assert r.status_code == 201, r.text
    r = client.post("/api/v1/experiments", headers=operator, json={**SPEC, "limits": {"stroke_m": 1e-4}})
    assert r.status_code == 201, r.text
    assert _runs(client, operator) == before + 2


def test_batch_answers_per_run(client, viewer, operator, hw):
    batch = {"records": ["elcentro", "northridge"], "controllers": ["passive-off", "clipped-qft"]}
    r = _check(client, viewer, rig=HW, mode="realtime", limits={"force_n": 500}, batch=batch)
    assert r.status_code == 200, r.text
    v = r.json()
    assert [(x["record"], x["controller"]) for x in v["runs"]] == [
        ("elcentro", "passive-off"), ("elcentro", "clipped-qft"),
        ("northridge", "passive-off"), ("northridge", "clipped-qft")]
    assert [x["ok"] for x in v["runs"]] == [True, False, True, True]
    assert v["ok"] is False and v["record"] is None and v["controller"] is None
    assert len(v["violations"]) == 1
    assert v["violations"][0].startswith("elcentro/clipped-qft: predicted force")
    for k in PEAK_KEYS:
        assert v["peaks"][k] == max(x["peaks"][k] for x in v["runs"])
    assert v["n_steps"] == sum(x["n_steps"] for x in v["runs"]) == 4 * 4000
    # each run of the batch is its own single check
    one = _check(client, viewer, rig=HW, mode="realtime", limits={"force_n": 500}, record="northridge",
                 controller="clipped-qft").json()
    assert one["peaks"] == v["runs"][3]["peaks"] and one["ok"] is True
    # queueing the batch on hardware: one bad run, nothing stored
    before = _runs(client, operator)
    r = client.post("/api/v1/experiments", headers=operator,
                    json={**SPEC, "rig": HW, "mode": "realtime", "limits": {"force_n": 500}, "batch": batch})
    assert r.status_code == 422 and "elcentro/clipped-qft: predicted force" in r.json()["detail"], r.text
    assert _runs(client, operator) == before


def test_nonfinite_prediction_is_a_violation_not_an_error(client, viewer):
    # El Centro x 100 for 10 s: the prediction blows up; the answer says so (null peaks, no 500)
    r = _check(client, viewer, scale=100, duration=10)
    assert r.status_code == 200, r.text
    v = r.json()
    assert v["ok"] is False and "the prediction contains NaN/inf" in v["violations"]
    assert v["peaks"]["stroke_m"] is None
    signals = predict(SimulationParams(scale=100.0), load_record("elcentro", 100.0).resample(5e-4, 10.0))
    assert not np.isfinite(signals).all()   # (the core agrees)
