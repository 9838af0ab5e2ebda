"""The rig emulator's sensor realism (noise, A/D, extra delay, seed), tested on a real
`qftlab rig-emulator` process over loopback UDP.

Most tests drive the emulator in lockstep from the test (send a command, wait for its answer
without a deadline), so that what is measured is the sensor model and not this shared VM's
scheduling: in a paced run a late answer makes the engine hold the previous measurement, which
would blur exactly the statistics tested here. One test runs the real engine path (paced
`RunExecutor` + `NetworkRig` with ``realism=forward``) for the Setup message end to end.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess

import numpy as np
import pytest
from support.procs import QFTLAB, ROOT, Proc, free_port

from qftlab.cli import main
from rt_engine.core.channels import CHANNEL_INDEX, N_CHANNELS
from rt_engine.core.hybrid import PartitionedStepper, Stepper
from rt_engine.core.model.ground_motion import load_record
from rt_engine.core.params import Realism, SimulationParams
from rt_engine.core.safety import Limits
from rt_engine.engine.executor import RtOptions, RunExecutor, RunState, prepare_run
from rt_engine.rigs import protocol as P
from rt_engine.rigs.base import RigError, RigSetup
from rt_engine.rigs.network import NetworkRig

DT = 5e-4
N = 6000                                   # 3 s at 2 kHz
T = np.arange(N) * DT                      # t of each command (start of its step)
XP_DES = 0.004 * np.sin(2 * np.pi * 2.0 * T)          # m: a 4 mm, 2 Hz stroke
V_CMD = 2.5 + 2.5 * np.sin(2 * np.pi * 0.7 * T)       # V: sweeping the damper's whole range
# Sample std of n white-noise values: relative standard error 1/sqrt(2n) = 0.9 % for n = 6000;
# the stated tolerance is 5 % (> 5 standard errors: a wrong std fails, a right one never does).
STD_RTOL = 0.05
LVDT_RANGE, LC_RANGE = 0.0127, 3000.0
I_XP, I_F = CHANNEL_INDEX["xp"], CHANNEL_INDEX["f_d"]


@pytest.fixture
def rig_emulator():
    """Start `qftlab rig-emulator --port P ARGS...` (real process); yields a starter -> port."""
    procs = []

    def _start(*args: str) -> int:
        port = free_port(socket.SOCK_DGRAM)
        proc = Proc(QFTLAB + ["rig-emulator", "--port", str(port), "--watchdog-ms", "5000", *args],
                    stderr_apart=True)
        procs.append(proc)
        proc.wait_line(f"listening on 127.0.0.1:{port}", 60)
        return port

    yield _start
    for p in procs:
        p.stop()


class Lockstep:
    """A minimal engine side of the protocol: one command, then wait (2 s at most) for its answer."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", port))
        self.sock.settimeout(2.0)

    def close(self):
        self.sock.close()

    def _answer(self, seq: int) -> P.Measurement:
        while True:
            m = P.decode_measurement(self.sock.recv(2048))
            if m.session == self.session and m.seq == seq:
                return m

    def arm(self, setup: Realism | bytes | None = None, dt: float = DT, session: int | None = None):
        self.session = session or int.from_bytes(os.urandom(4), "little") or 1
        if isinstance(setup, Realism):
            setup = P.encode_realism_setup(self.session, setup)
        if setup is not None:
            self.sock.send(setup)
        self.sock.send(P.encode_command(self.session, 0, P.FLAG_ARM, dt, 0.0, 0.0))
        return self._answer(0)

    def step(self, k: int, xp_des: float, v_cmd: float) -> P.Measurement:
        self.sock.send(P.encode_command(self.session, k, 0, (k - 1) * DT, xp_des, v_cmd))
        return self._answer(k)


def open_loop(port: int, setup: Realism | None = None) -> tuple[np.ndarray, int]:
    """The fixed command sequence through one session: (N x 2 array of measured [xp, f], status)."""
    c = Lockstep(port)
    try:
        status = c.arm(setup).status
        out = np.empty((N, 2))
        for k in range(N):
            m = c.step(k + 1, XP_DES[k], V_CMD[k])
            out[k] = m.xp, m.f
            status |= m.status
        return out, status
    finally:
        c.close()


def test_noise_std_matches_the_setting_and_the_seed_reproduces_it(rig_emulator):
    clean_port = rig_emulator()
    noisy_port = rig_emulator("--lvdt-noise-m", "2e-5", "--loadcell-noise-n", "5", "--seed", "7")
    clean, st0 = open_loop(clean_port)
    noisy, st1 = open_loop(noisy_port)
    assert not (st0 | st1) & (P.STATUS_SAFE | P.STATUS_SETUP)
    # the emulator is open loop (the measurement does not drive its physics): the difference is the noise
    d = noisy - clean
    assert np.std(d[:, 0]) == pytest.approx(2e-5, rel=STD_RTOL)
    assert np.std(d[:, 1]) == pytest.approx(5.0, rel=STD_RTOL)
    for col, sigma in ((0, 2e-5), (1, 5.0)):
        x = d[:, col]
        assert abs(x.mean()) < 5 * sigma / math.sqrt(N)                  # zero mean
        lag1 = np.corrcoef(x[:-1], x[1:])[0, 1]
        assert abs(lag1) < 5 / math.sqrt(N)                              # white
    assert abs(np.corrcoef(d[:, 0], d[:, 1])[0, 1]) < 5 / math.sqrt(N)   # independent channels
    # the seed makes it reproducible: a second session (and a second process) repeats it bit for bit
    again, _ = open_loop(noisy_port)
    assert np.array_equal(again, noisy)
    other_port = rig_emulator("--lvdt-noise-m", "2e-5", "--loadcell-noise-n", "5", "--seed", "7")
    assert np.array_equal(open_loop(other_port)[0], noisy)
    seed8 = rig_emulator("--lvdt-noise-m", "2e-5", "--loadcell-noise-n", "5", "--seed", "8")
    d8 = open_loop(seed8)[0] - clean
    assert abs(np.corrcoef(d8[:, 1], d[:, 1])[0, 1]) < 5 / math.sqrt(N)   # another seed, another noise
    assert np.std(d8[:, 1]) == pytest.approx(5.0, rel=STD_RTOL)


def test_quantised_measurements_lie_on_the_ad_grid(rig_emulator):
    bits = 12
    clean_port = rig_emulator()
    q_port = rig_emulator("--adc-bits", str(bits))
    clean, _ = open_loop(clean_port)
    q, _ = open_loop(q_port)
    qx, qf = 2 * LVDT_RANGE / 2**bits, 2 * LC_RANGE / 2**bits      # 6.2 um, 1.46 N
    for col, step in ((0, qx), (1, qf)):
        codes = q[:, col] / step
        np.testing.assert_allclose(codes, np.round(codes), rtol=0, atol=1e-6)
        # rounding to the nearest code: within half a step of the true value (all inside the range)
        assert np.max(np.abs(q[:, col] - clean[:, col])) <= step / 2 * (1 + 1e-9)
        assert len(np.unique(codes)) > 50                                 # the signal moves over the grid
    assert np.abs(clean[:, 0]).max() < LVDT_RANGE and np.abs(clean[:, 1]).max() < LC_RANGE
    # noise and quantisation together (noise first, as on a real A/D): still on the grid
    nq_port = rig_emulator("--adc-bits", "10", "--loadcell-noise-n", "20", "--lvdt-range-m", "0.01",
                           "--loadcell-range-n", "2000")
    nq, _ = open_loop(nq_port)
    np.testing.assert_allclose(nq[:, 1] / (4000 / 1024), np.round(nq[:, 1] / (4000 / 1024)), atol=1e-6)
    np.testing.assert_allclose(nq[:, 0] / (0.02 / 1024), np.round(nq[:, 0] / (0.02 / 1024)), atol=1e-6)


@pytest.mark.parametrize("args,steps", [(("--delay-steps", "3"), 3), (("--delay-ms", "2.5"), 5)])
def test_delay_shifts_the_measured_signal_by_whole_steps(rig_emulator, args, steps):
    clean, _ = open_loop(rig_emulator())
    late, _ = open_loop(rig_emulator(*args))
    # the rig at rest until the first delayed command arrives, then exactly the undelayed response
    assert np.all(late[:steps] == 0.0)
    assert np.array_equal(late[steps:], clean[:-steps])
    # and the cross-correlation of the measured displacement peaks at that lag
    a, b = clean[:, 0] - clean[:, 0].mean(), late[:, 0] - late[:, 0].mean()
    lags = np.arange(0, 20)
    xc = [np.dot(a[: N - lag], b[lag:]) for lag in lags]
    assert lags[int(np.argmax(xc))] == steps


def test_engine_setup_overrides_the_rigs_own_settings_unless_refused(rig_emulator):
    clean, _ = open_loop(rig_emulator())
    port = rig_emulator("--lvdt-noise-m", "1e-4", "--loadcell-noise-n", "50")
    own, st = open_loop(port)
    assert not st & P.STATUS_SETUP and np.std(own[:, 1] - clean[:, 1]) == pytest.approx(50, rel=STD_RTOL)
    # a Setup for the session: ideal sensors this session (confirmed by STATUS_SETUP), own settings after
    ideal, st = open_loop(port, Realism())
    assert st & P.STATUS_SETUP and np.array_equal(ideal, clean)
    r = Realism(loadcell_noise_n=5.0, seed=3, adc_bits=14)
    set_up, st = open_loop(port, r)
    assert st & P.STATUS_SETUP
    assert np.std(set_up[:, 1] - clean[:, 1]) == pytest.approx(math.sqrt(5**2 + (6000 / 2**14) ** 2 / 12),
                                                               rel=STD_RTOL)
    assert np.array_equal(open_loop(port)[0], own)      # the next plain session: the rig's own again
    # an invalid Setup (1-bit A/D) makes the arming answer a fault; --no-setup drops Setups
    c = Lockstep(port)
    m = c.arm(P.encode_setup(0xBAD5E7, adc_bits=1), session=0xBAD5E7)
    c.close()
    assert m.status & P.STATUS_SAFE and m.status & P.STATUS_FAULT and not m.status & P.STATUS_ARMED
    refusing = rig_emulator("--no-setup", "--lvdt-noise-m", "1e-4", "--loadcell-noise-n", "50")
    got, st = open_loop(refusing, Realism())
    assert not st & P.STATUS_SETUP and np.array_equal(got, own)
    # the engine side: realism=forward refuses to start on a rig that does not confirm the Setup
    rig = NetworkRig("lab", "127.0.0.1", refusing, realism="forward", arm_timeout_s=0.5)
    params = SimulationParams(realism=r)
    with pytest.raises(RigError, match="did not apply the forwarded realism"):
        rig.prepare(RigSetup(params, np.zeros(11), 10, Limits()))
    rig.close()


# -- the emulator against the virtual rig --------------------------------------------------------
# The same experiment (El Centro at 0.4, 3 s, the clipped QFT law) on the virtual rig (the coupled
# step function, in process) and on the emulator (the partitioned form: the structure and the law
# here, the damper + actuator in the emulator process, one UDP round trip per step, lockstep).
REALISM = Realism(lvdt_noise_m=2e-5, loadcell_noise_n=5.0, seed=11)
# Response statistics: without any realism the two forms differ by the partitioning (the measured
# force is held over each step instead of integrated with the structure): measured 0.17 % on the
# rms force, 0.12 % on the peak drift, 0.03 % on the mean voltage. With the realism on (both draw
# the same noise, but it now feeds the clipped law's switching, which the partitioned form sees one
# step later): 0.01 %, 0.44 %, 0.90 %. Stated tolerance 2 %. (Lockstep makes these runs
# deterministic: the same numbers on every run, whatever the machine's load.)
RESPONSE_RTOL = 0.02
# Noise estimate from the second difference of the measured force (std / sqrt(6) for white noise):
# it also sees the force's own jumps when the clipped law switches (~0.95 N without noise); with
# 5 N set: 5.183 N emulator, 5.187 N virtual (0.08 % apart). Stated: within 3 % of each other and
# within 10 % of the setting.
NOISE_EST_RTOL = 0.03


def _virtual(params, ag) -> np.ndarray:
    st = Stepper(params, ag)
    rows = np.empty((st.n_steps + 1, N_CHANNELS))
    rows[0] = st.initial_row
    st.run(rows[1:])
    return rows


def _over_emulator(port: int, params, ag, setup: Realism | None) -> np.ndarray:
    c = Lockstep(port)
    try:
        assert c.arm(setup).status & P.STATUS_ARMED
        ps = PartitionedStepper(params, ag)
        rows = np.empty((ps.n_steps + 1, N_CHANNELS))
        rows[0] = ps.initial_row
        for k in range(1, ps.n_steps + 1):
            xp_des, v = ps.command()
            m = c.step(k, xp_des, min(max(v, 0.0), 5.0))
            assert not m.status & P.STATUS_SAFE
            ps.advance(m.xp, m.f, rows[k], (m.xp_cmd, m.vp, m.u_f, m.z))
        return rows
    finally:
        c.close()


def _stats(rows: np.ndarray) -> dict:
    return {"rms_force": float(np.sqrt(np.mean(rows[:, I_F] ** 2))),
            "peak_x1": float(np.max(np.abs(rows[:, CHANNEL_INDEX["x1"]]))),
            "mean_v": float(np.mean(rows[:, CHANNEL_INDEX["v_cmd"]]))}


def test_emulator_with_realism_gives_the_virtual_rigs_statistics(rig_emulator):
    ag = load_record("elcentro", 0.4).resample(DT, 3.0)
    clean_p = SimulationParams(dt=DT, controller="clipped-qft")
    noisy_p = SimulationParams(dt=DT, controller="clipped-qft", realism=REALISM)
    v_clean, v_noisy = _virtual(clean_p, ag), _virtual(noisy_p, ag)
    plain = rig_emulator()
    own = rig_emulator("--lvdt-noise-m", "2e-5", "--loadcell-noise-n", "5", "--seed", "11")
    e_clean = _over_emulator(plain, clean_p, ag, None)
    e_noisy = _over_emulator(own, noisy_p, ag, None)              # the rig's own settings (CLI)
    e_forwarded = _over_emulator(plain, noisy_p, ag, REALISM)     # the spec's, through a Setup
    # one model, one noise stream (counter-based on (seed, step, channel)): the same noise draws
    assert np.array_equal(e_forwarded, e_noisy)
    # LVDT noise alone does not feed back (only the load-cell force drives the structure and the
    # law): it is exactly the virtual rig's noise, sample for sample (row 0 is the state at t = 0,
    # before the first measurement over the wire)
    lvdt = Realism(lvdt_noise_m=2e-5, seed=11)
    lvdt_p = SimulationParams(dt=DT, controller="clipped-qft", realism=lvdt)
    e_lvdt = _over_emulator(plain, lvdt_p, ag, lvdt)
    v_lvdt = _virtual(lvdt_p, ag)
    np.testing.assert_allclose(e_lvdt[1:, I_XP] - e_clean[1:, I_XP], v_lvdt[1:, I_XP] - v_clean[1:, I_XP],
                               rtol=0, atol=1e-15)
    assert np.std(e_lvdt[1:, I_XP] - e_clean[1:, I_XP]) == pytest.approx(2e-5, rel=STD_RTOL)
    # the load-cell noise drives the structure and the law: compare statistics
    for key, ve in _stats(v_clean).items():
        assert _stats(e_clean)[key] == pytest.approx(ve, rel=RESPONSE_RTOL), ("no realism", key)
    for key, vn in _stats(v_noisy).items():
        assert _stats(e_noisy)[key] == pytest.approx(vn, rel=RESPONSE_RTOL), ("realism", key)

    def noise_est(rows):
        return float(np.std(np.diff(rows[:, I_F], 2)) / math.sqrt(6))

    assert noise_est(e_noisy) == pytest.approx(noise_est(v_noisy), rel=NOISE_EST_RTOL)
    for rows in (e_noisy, v_noisy):
        assert noise_est(rows) == pytest.approx(5.0, rel=0.10)
    assert noise_est(e_clean) < 2.0 and noise_est(v_clean) < 2.0    # ... and it is the noise


def test_a_paced_engine_run_forwards_the_specs_realism(rig_emulator, tmp_path):
    """The engine path: `realism=forward` sends the spec's realism in a Setup before arming; the
    emulator (started with other settings) applies it, so every measurement the run stores lies
    on the spec's A/D grid. (A missed answer on this shared VM holds the previous measurement,
    which is on the grid too.)"""
    port = rig_emulator("--adc-bits", "16", "--lvdt-noise-m", "1e-3")      # overridden for the session
    rig = NetworkRig("lab", "127.0.0.1", port, limits=Limits(timeout_steps=4000), realism="forward")
    spec = {"record": "elcentro", "duration": 1.0, "mode": "realtime", "rig": "lab",
            "realism": {"adc_bits": 10, "loadcell_noise_n": 5.0, "seed": 5}}
    prep = prepare_run(spec, rig)
    res = RunExecutor(prep, rig, tmp_path, rt=RtOptions(), write_csv=False).run()
    rig.close()
    assert res.state is RunState.COMPLETED, res.reason
    c = res.telemetry["counters"]
    assert c["realism"] == "forwarded" and "setup" in c["last_status"] and c["valid"] > 0.5 * prep.n_steps
    sig = res.signals
    for col, step in ((I_XP, 2 * LVDT_RANGE / 1024), (I_F, 2 * LC_RANGE / 1024)):
        codes = sig[1:, col] / step
        np.testing.assert_allclose(codes, np.round(codes), rtol=0, atol=1e-6)
    assert len(np.unique(sig[1:, I_F])) > 20
    # the default (realism=rig) leaves the rig's own sensors: 16 bits and 1 mm of LVDT noise
    rig2 = NetworkRig("lab", "127.0.0.1", port, limits=Limits(timeout_steps=4000))
    res2 = RunExecutor(prepare_run(spec, rig2), rig2, tmp_path / "b", write_csv=False).run()
    rig2.close()
    assert res2.state is RunState.COMPLETED, res2.reason
    assert res2.telemetry["counters"]["realism"] == "rig"
    assert np.std(np.diff(res2.signals[1:, I_XP])) > 5e-4           # 1 mm noise: nothing like the 10-bit run


@pytest.mark.parametrize("args,option", [
    (["--lvdt-noise-m=-1e-5"], "--lvdt-noise-m"), (["--loadcell-noise-n", "nan"], "--loadcell-noise-n"),
    (["--loadcell-noise-n", "inf"], "--loadcell-noise-n"), (["--adc-bits", "1"], "--adc-bits"),
    (["--adc-bits", "33"], "--adc-bits"), (["--delay-steps", "-1"], "--delay-steps"),
    (["--delay-steps", "10001"], "--delay-steps"), (["--delay-ms=-0.5"], "--delay-ms"),
    (["--seed", "-3"], "--seed"), (["--lvdt-range-m", "0"], "--lvdt-range-m"),
    (["--loadcell-range-n=-5"], "--loadcell-range-n"), (["--spin-us=-1"], "--spin-us"),
    (["--spin-us", "nan"], "--spin-us"),
])
def test_bad_realism_options_exit_2_naming_the_option(capsys, args, option):
    assert main(["rig-emulator", "--port", "0", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and option in err, err


def test_bad_realism_options_in_a_real_process_exit_2():
    for args, option in ((["--adc-bits", "x"], "--adc-bits"), (["--delay-steps", "2", "--delay-ms", "1"],
                                                                "--delay-ms"),
                         (["--lvdt-noise-m=-1"], "--lvdt-noise-m")):
        r = subprocess.run(QFTLAB + ["rig-emulator", "--port", "0", *args], cwd=ROOT, capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and option in r.stderr, r.stderr
