"""Nothing is sent to the rig that is not on disk: a real ``qftlab engine --run`` against a real rig
emulator, killed -9 mid-run; every step command the emulator received has its sample rows on disk
(what a restarted engine would upload), but for the one step in flight."""

from __future__ import annotations

import json
import os
import re
import signal
import time

import numpy as np
import pytest
from engine_helpers import start_engine

from rt_engine.core.channels import N_CHANNELS
from rt_engine.engine.loop_process import RING_FILE
from rt_engine.engine.spill_resume import recover_ring

ROW_BYTES = N_CHANNELS * 8


def _rows_on_disk(out) -> int:
    spill = out / "samples.f64"
    return spill.stat().st_size // ROW_BYTES if spill.exists() else 0


def _last_step_received(emu) -> int:
    """The sequence number of the last step command the emulator took (= the step)."""
    emu.stop()
    err = emu.err_text()
    m = re.search(r"last_seq=(\d+)", err)
    assert m, err
    return int(m.group(1))


@pytest.mark.parametrize("kill_after_s", [1.3, 2.1, 3.7])
def test_every_step_the_rig_received_is_on_disk_after_a_kill_9(emulator, tmp_path, kill_after_s):
    emu, port = emulator(watchdog_ms=5000)
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"record": "elcentro", "duration": 30.0, "mode": "realtime", "rig": "emu"}))
    out = tmp_path / "run"
    eng = start_engine(["--run", str(spec), "--rig", f"emu=network:127.0.0.1:{port}+timeout_steps=100000",
                        "--out", str(out), "--no-csv"])
    try:
        t_end = time.monotonic() + 120
        while _rows_on_disk(out) < 100:   # the run is going
            assert eng.poll() is None, eng.err_text()
            assert time.monotonic() < t_end, "the run never started"
            time.sleep(0.01)
        time.sleep(kill_after_s)
        os.kill(eng.pid, signal.SIGKILL)
        assert eng.wait(10) == -signal.SIGKILL
        time.sleep(0.5)   # the loop process dies with the engine (PR_SET_PDEATHSIG)
    finally:
        eng.stop()
    recover_ring(out)   # what a restarted engine does first: the ring's rows onto the spill file
    rows = _rows_on_disk(out)
    sent = _last_step_received(emu)
    assert sent > 1000
    # rows 0..k-1 are on disk before step k's command goes out: rows >= steps sent; and the
    # rows are the run's (contiguous from t = 0), at most the row of the step in flight missing
    assert sent <= rows, f"{sent - rows} steps sent to the rig were not on disk ({rows} rows)"
    assert rows <= sent + 1
    sig = np.fromfile(out / "samples.f64", dtype="<f8").reshape(-1, N_CHANNELS)
    assert np.isfinite(sig).all()
    np.testing.assert_allclose(np.diff(sig[:, 0]), 5e-4, rtol=1e-9)
    assert not (out / RING_FILE).exists()


def test_recover_ring_cuts_a_torn_row_and_appends_what_the_writer_had_not_copied(tmp_path):
    from rt_engine.engine.loop_process import HEAD, TAIL, SharedBlock

    blk = SharedBlock(64, N_CHANNELS, path=tmp_path / RING_FILE)
    rows = np.arange(150 * N_CHANNELS, dtype=float).reshape(150, N_CHANNELS)
    for k in range(150):
        blk.ring[k % 64] = rows[k]
    blk.ctl[HEAD], blk.ctl[TAIL] = 150, 100
    # the writer had put 103 rows and part of the 104th on the spill file when the engine died
    (tmp_path / "samples.f64").write_bytes(rows[:103].tobytes() + rows[103].tobytes()[:50])
    assert recover_ring(tmp_path) == 47
    got = np.fromfile(tmp_path / "samples.f64", dtype="<f8").reshape(-1, N_CHANNELS)
    assert np.array_equal(got, rows)
    assert not (tmp_path / RING_FILE).exists()
    assert recover_ring(tmp_path) == 0          # nothing left: a second call is a no-op


def test_a_run_that_ends_leaves_no_ring_file(tmp_path):
    from rt_engine.engine.executor import RunExecutor, prepare_run
    from rt_engine.rigs.virtual import VirtualRig

    rig = VirtualRig()
    res = RunExecutor(prepare_run({"record": "elcentro", "duration": 0.2, "mode": "realtime"}, rig),
                      rig, tmp_path, write_csv=False).run()
    assert res.n_samples == 401 and not (tmp_path / RING_FILE).exists()
