"""The realtime loop's pacing modes: ``spin`` (busy-wait each whole step; the default when the loop
is pinned, unless the kernel would throttle a spinning SCHED_FIFO loop) and ``sleep-spin`` (the
default on a shared CPU); the telemetry says which ran, and the loop process's own counters show
what each does (a spinning loop never blocks; no page fault per ring page after the prefault)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from engine_helpers import ROOT

from rt_engine.engine.executor import (
    RtOptions,
    RunExecutor,
    RunState,
    isolated_cpus,
    predict,
    prepare_run,
    resolve_pacing,
    rt_throttle_us,
    spin_throttled,
)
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


def test_auto_does_not_spin_where_the_kernel_would_throttle_a_spinning_fifo_loop():
    """Before: ``--rt`` (pinned, SCHED_FIFO 80) spun every whole step; with the kernel's default RT
    throttling (950 000 of every 1 000 000 us) that loop is stopped 50 ms of every second:
    bench_engine.py measured 5408 of 120 000 steps late (p99 39 ms) against 4 with sleep-spin."""
    pinned_fifo = {"cpu": 1, "sched_fifo": 80}
    throttled = {**pinned_fifo, "rt_throttle_us": [950_000, 1_000_000]}
    assert spin_throttled(throttled)
    assert resolve_pacing(RtOptions(cpu=1, fifo_priority=80), throttled) == "sleep-spin"
    # throttling off (runtime -1), a CPU isolated for the loop, or no SCHED_FIFO: it spins
    unthrottled = {**pinned_fifo, "rt_throttle_us": [-1, 1_000_000]}
    assert resolve_pacing(RtOptions(cpu=1, fifo_priority=80), unthrottled) == "spin"
    isolated = {**throttled, "isolated_cpus": [1, 2]}
    assert resolve_pacing(RtOptions(cpu=1, fifo_priority=80), isolated) == "spin"
    assert resolve_pacing(RtOptions(cpu=1, fifo_priority=80), {**isolated, "cpu": 0}) == "sleep-spin"
    assert resolve_pacing(RtOptions(cpu=1), {"cpu": 1, "rt_throttle_us": [950_000, 1_000_000]}) == "spin"
    assert resolve_pacing(RtOptions(cpu=1, fifo_priority=80), {"cpu": 1, "sched_fifo": "not set: EPERM",
                                                                  "rt_throttle_us": None}) == "spin"
    # asked for explicitly: it spins, and says what the kernel will do to it
    assert resolve_pacing(RtOptions(cpu=1, fifo_priority=80, pacing="spin"), throttled) == "spin"


def test_a_pinned_fifo_run_here_says_what_pacing_it_chose_and_why(tmp_path):
    rig = VirtualRig()
    prep = prepare_run({**SPEC, "duration": 0.5}, rig)
    cpu = max(os.sched_getaffinity(0))
    for pacing in ("auto", "spin"):
        rt_opts = RtOptions(cpu=cpu, fifo_priority=80, pacing=pacing)
        res = RunExecutor(prep, rig, tmp_path / pacing, rt=rt_opts, write_csv=False).run()
        assert res.state is RunState.COMPLETED
        rt = res.telemetry["rt"]
        if rt.get("sched_fifo") != 80:                      # not root here: nothing to throttle
            pinned = pacing == "spin" or rt.get("cpu") == cpu
            assert res.telemetry["pacing"] == ("spin" if pinned else "sleep-spin")
            continue
        assert rt["rt_throttle_us"] == rt_throttle_us() and rt["isolated_cpus"] == isolated_cpus()
        if spin_throttled(rt):
            want = "sleep-spin" if pacing == "auto" else "spin"
            assert res.telemetry["pacing"] == want
            assert ("warning" in rt) == (pacing == "spin")
            if pacing == "spin":
                assert "RT throttling" in rt["warning"] and "of every 1000 ms" in rt["warning"]
        else:
            assert res.telemetry["pacing"] == "spin" and "warning" not in rt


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
def test_qftlab_engine_spins_when_pinned_unless_told_or_throttled(tmp_path, args, pacing):
    (tmp_path / "spec.json").write_text(json.dumps(dict(SPEC, duration=0.5)))
    r = subprocess.run([sys.executable, "-m", "qftlab", "engine", "--run", str(tmp_path / "spec.json"),
                        "--out", str(tmp_path / "out"), "--no-csv", *args], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    tel = json.loads((tmp_path / "out" / "telemetry.json").read_text())
    if args == ["--rt"] and spin_throttled(tel["rt"]):   # SCHED_FIFO here with RT throttling on
        pacing = "sleep-spin"
    assert tel["pacing"] == pacing
    if args[0] == "--rt":
        assert tel["rt"]["cpu"] == max(os.sched_getaffinity(0))
