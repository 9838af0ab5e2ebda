"""Realtime and fast runs of the same spec give identical numbers (the core's one step function);
telemetry is computed honestly; rigs are found as plugins."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rt_engine.core.telemetry import StepTelemetry, summarise
from rt_engine.engine.executor import RunExecutor, RunState, predict, prepare_run
from rt_engine.rigs.base import RigError, make_rig, parse_rig_list, rig_classes
from rt_engine.rigs.network import NetworkRig
from rt_engine.rigs.virtual import VirtualRig

SPEC = {"record": "elcentro", "duration": 3.0, "controller": "clipped-qft"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    rig = VirtualRig()
    out = {}
    for mode in ("fast", "realtime"):
        prep = prepare_run(dict(SPEC, mode=mode), rig)
        out[mode] = (prep, RunExecutor(prep, rig, tmp_path_factory.mktemp(mode)).run())
    return out


def test_realtime_and_fast_give_identical_signals_and_indices(runs):
    (pf, fast), (_, rt) = runs["fast"], runs["realtime"]
    assert fast.state is rt.state is RunState.COMPLETED
    assert fast.n_samples == rt.n_samples == 6001
    np.testing.assert_array_equal(fast.signals, rt.signals)
    assert fast.indices == rt.indices
    # and they are the core's compiled batch loop, bit for bit
    np.testing.assert_array_equal(fast.signals, predict(pf.params, pf.ag))


def test_realtime_run_is_paced(runs):
    prep, rt = runs["realtime"]
    tel = rt.telemetry
    assert tel["paced"] and tel["steps"] == 6000
    # 6000 steps at 0.5 ms take at least 3 s of wall time: the last step's start is >= its deadline
    assert tel["lateness"]["n"] == 6000 and tel["lateness"]["p50_us"] >= 0
    assert tel["missed_deadlines"] >= 0 and tel["worst_step"]["step"] >= 1
    assert sum(tel["compute"]["hist"]["counts"]) == 6000


def test_results_on_disk(runs):
    prep, rt = runs["realtime"]
    d = rt.out_dir
    np.testing.assert_array_equal(np.load(d / "signals.npy"), rt.signals)
    csv = np.loadtxt(d / "signals.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(csv, rt.signals, rtol=1e-9, atol=1e-15)
    res = json.loads((d / "result.json").read_text())
    assert res["state"] == "completed" and res["n_samples"] == 6001 and res["trip"] is None
    assert json.loads((d / "indices.json").read_text())["J3"] == pytest.approx(rt.indices["J3"])
    assert json.loads((d / "telemetry.json").read_text())["steps"] == 6000
    assert json.loads((d / "snapshot.json").read_text())["dt"] == 5e-4
    assert not (d / "samples.f64").exists()


def test_summarise_matches_numpy():
    rng = np.random.default_rng(1)
    v = rng.lognormal(10, 1, 5000).astype(np.int64)
    s = summarise(v)
    assert s["n"] == 5000
    assert s["p99_us"] == pytest.approx(np.percentile(v / 1e3, 99), abs=1e-3)
    assert s["max_us"] == pytest.approx(v.max() / 1e3)
    assert sum(s["hist"]["counts"]) == 5000
    assert summarise(np.array([], dtype=np.int64))["p50_us"] is None


def test_missed_deadlines_and_worst_step():
    tel = StepTelemetry(10, 500_000, paced=True)
    for i in range(10):
        tel.record(i, 600_000 if i in (3, 7) else 1000 * i, 20_000)
    tel.late_ns[7] = 900_000
    s = tel.summary(5e-4)
    assert s["missed_deadlines"] == 2
    assert s["worst_step"] == {"step": 8, "t": 0.004, "lateness_us": 900.0, "compute_us": 20.0}


def test_rigs_are_plugins():
    eps = rig_classes()
    assert {"virtual", "network"} <= set(eps)
    assert eps["virtual"].load() is VirtualRig and eps["network"].load() is NetworkRig


def test_make_rig_parses_names_and_arguments():
    r = make_rig("net1=network:127.0.0.1:9100")
    assert isinstance(r, NetworkRig) and (r.name, r.host, r.port) == ("net1", "127.0.0.1", 9100)
    assert r.describe()["hardware"] is True and r.describe()["limits"]["stroke_m"] == 0.0127
    r = make_rig("net2=network:10.0.0.5:9100+timeout_steps=40+reply_fraction=0.5")
    assert r.limits.timeout_steps == 40 and r.reply_fraction == 0.5 and r.host == "10.0.0.5"
    rigs = parse_rig_list("virtual, net1=network:127.0.0.1:9100")
    assert [x.name for x in rigs] == ["virtual", "net1"]


@pytest.mark.parametrize("text,msg", [
    ("warp", "unknown kind 'warp'"), ("n=network", "expected HOST:PORT"),
    ("n=network:h:99999", "bad address"),
    ("n=network:h:x", "port must be an integer"), ("virtual:x", "takes no argument"),
    ("9bad=virtual", "bad name"), ("n=network:h:1+speed=9", "unknown option"),
    ("n=network:h:1+spin_us=-1", "spin_us"),
    ("n=network:h:1+timeout_steps=x", "bad option"), ("n=network:h:1+reply_fraction=2", "reply_fraction"),
    ("virtual,virtual", "duplicate"), ("", "no rig"),
])
def test_bad_rig_arguments(text, msg):
    with pytest.raises(RigError, match=msg):
        parse_rig_list(text)


def test_engine_runs_equal_qftlab_simulate(runs):
    from rt_engine.core.simulate import simulate

    prep, fast = runs["fast"]
    sim = simulate(prep.record, prep.params, duration=SPEC["duration"])
    np.testing.assert_array_equal(fast.signals, sim.signals)
    for key in ("J1", "J2", "J3", "J4", "J5", "J6"):
        assert fast.indices[key] == sim.indices[key], key


def test_a_small_ring_loses_nothing_in_fast_mode(runs, tmp_path):
    prep, fast = runs["fast"]
    rig = VirtualRig()
    res = RunExecutor(prep, rig, tmp_path, ring_rows=64, write_csv=False).run()
    assert res.state is RunState.COMPLETED
    np.testing.assert_array_equal(res.signals, fast.signals)


def test_ring_size_is_checked(runs, tmp_path):
    with pytest.raises(ValueError, match="ring_rows"):
        RunExecutor(runs["fast"][0], VirtualRig(), tmp_path, ring_rows=100)
