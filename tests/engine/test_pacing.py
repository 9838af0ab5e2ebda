"""The realtime loop's pacing modes: ``spin`` (busy-wait each whole step; the default when the loop
is pinned) and ``sleep-spin`` (the default on a shared CPU); the telemetry says which ran, and the
loop process's own counters show what each does (a spinning loop never blocks; no page fault per
ring page after the prefault)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from engine_helpers import ROOT

from rt_engine.engine.executor import RtOptions, RunExecutor, RunState, predict, prepare_run, resolve_pacing
from rt_engine.rigs.virtual import VirtualRig

SPEC = {"record": "elcentro", "duration": 5.0, "mode": "realtime"}


def test_pacing_is_checked_and_auto_spins_only_when_pinned():
    with pytest.raises(ValueError, match="pacing"):
        RtOptions(pacing="nap")
    assert resolve_pacing(RtOptions(), {}) == "sleep-spin"
    assert resolve_pacing(RtOptions(cpu=1), {"cpu": 1}) == "spin"
    assert resolve_pacing(RtOptions(cpu=7), {"cpu": "not set: invalid argument"}) == "sleep-spin"
    assert resolve_pacing(RtOptions(pacing="spin"), {}) == "spin"
    assert resolve_pacing(RtOptions(cpu=1, pacing="sleep-spin"), {"cpu": 1}) == "sleep-spin"


@pytest.mark.parametrize("pacing", ["spin", "sleep-spin"])
def test_each_pacing_gives_the_same_samples_and_says_what_it_did(tmp_path, pacing):
    rig = VirtualRig()
    prep = prepare_run(SPEC, rig)
    res = RunExecutor(prep, rig, tmp_path, rt=RtOptions(pacing=pacing), write_csv=False).run()
    assert res.state is RunState.COMPLETED
    np.testing.assert_array_equal(res.signals, predict(prep.params, prep.ag))
    tel = res.telemetry
    assert tel["pacing"] == pacing and tel["steps"] == prep.n_steps
    use = tel["loop_usage"]
    if pacing == "spin":      # busy-waits: the loop never blocks (a sleep is a voluntary switch)
        assert use["voluntary_switches"] <= 20, use
    else:                     # sleeps before the deadlines (here a switch for about half of them)
        assert use["voluntary_switches"] >= 0.2 * prep.n_steps, use
    # the ring's and telemetry's pages are touched before the first deadline: no fault per ring
    # page (24 rows) inside the steps
    assert use["minor_faults"] < prep.n_steps / 48, use


def test_a_fast_run_says_it_was_not_paced(tmp_path):
    rig = VirtualRig()
    res = RunExecutor(prepare_run(dict(SPEC, mode="fast", duration=0.5), rig), rig, tmp_path,
                      write_csv=False).run()
    assert res.telemetry["pacing"] == "none (fast)"


@pytest.mark.parametrize("args,pacing", [(["--rt"], "spin"),
                                         (["--rt", "--pacing", "sleep-spin"], "sleep-spin"),
                                         (["--no-rt"], "sleep-spin")],
                         ids=["rt", "rt-sleep", "no-rt"])
def test_qftlab_engine_spins_when_pinned_unless_told(tmp_path, args, pacing):
    (tmp_path / "spec.json").write_text(json.dumps(dict(SPEC, duration=0.5)))
    r = subprocess.run([sys.executable, "-m", "qftlab", "engine", "--run", str(tmp_path / "spec.json"),
                        "--out", str(tmp_path / "out"), "--no-csv", *args], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    tel = json.loads((tmp_path / "out" / "telemetry.json").read_text())
    assert tel["pacing"] == pacing
    if args[0] == "--rt":
        assert tel["rt"]["cpu"] == max(os.sched_getaffinity(0))
