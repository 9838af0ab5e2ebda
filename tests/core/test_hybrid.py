"""The one step function: compiled loop vs per-step calls, the split rig interface, realism."""

from __future__ import annotations

import control
import numpy as np
import pytest

from rt_engine.core.channels import CHANNEL_INDEX as CI
from rt_engine.core.channels import N_CHANNELS
from rt_engine.core.hybrid import PartitionedStepper, Stepper, StepperError, Substructure
from rt_engine.core.indices import compute_indices
from rt_engine.core.params import Realism, SimulationParams

DT = 5e-4


def synthetic_ag(seconds=6.0, dt=DT, amp=1.5):
    """A ground-acceleration burst near the first mode (1.09 Hz) plus a 3.2 Hz part, m/s^2."""
    t = np.arange(int(round(seconds / dt)) + 1) * dt
    env = np.sin(np.pi * t / t[-1]) ** 2
    return amp * env * (np.sin(2 * np.pi * 1.09 * t) + 0.4 * np.sin(2 * np.pi * 3.2 * t + 0.3))


def run_batch(params, ag):
    st = Stepper(params, ag)
    out = np.empty((st.n_steps + 1, N_CHANNELS))
    out[0] = st.initial_row
    st.run(out[1:])
    return out


def run_paced(params, ag):
    st = Stepper(params, ag)
    out = np.empty((st.n_steps + 1, N_CHANNELS))
    out[0] = st.initial_row
    for k in range(st.n_steps):
        st.step(out[k + 1])
    return out


def run_partitioned(params, ag):
    ps, rig = PartitionedStepper(params, ag), Substructure(params)
    out = np.empty((ps.n_steps + 1, N_CHANNELS))
    out[0] = ps.initial_row
    for k in range(ps.n_steps):
        d, v = ps.command()
        xp_cmd, xp, vp, fd, uf, z = rig.step(d, v)
        ps.advance(xp, fd, out[k + 1], (xp_cmd, vp, uf, z))
    return out


REALISM = Realism(lvdt_noise_m=2e-6, loadcell_noise_n=3.0, adc_bits=16, extra_delay_steps=2, seed=7)
CASES = [("clipped-qft", Realism()), ("model-qft", Realism()), ("passive-on", Realism()),
         ("clipped-qft", REALISM), ("model-qft", REALISM)]
CASE_IDS = ["clipped", "model", "passive-on", "clipped-realism", "model-realism"]


@pytest.mark.parametrize("controller, realism", CASES, ids=CASE_IDS)
def test_paced_steps_equal_compiled_loop_bit_for_bit(controller, realism):
    p = SimulationParams(controller=controller, realism=realism)
    ag = synthetic_ag(2.0)
    np.testing.assert_array_equal(run_paced(p, ag), run_batch(p, ag))


def test_steppers_do_not_share_noise_state():
    p = SimulationParams(controller="clipped-qft", realism=REALISM)
    ag = synthetic_ag(0.5)
    a, b = Stepper(p, ag), Stepper(p, ag)
    ra, rb = np.empty(N_CHANNELS), np.empty(N_CHANNELS)
    for _ in range(200):
        a.step(ra)
        b.step(rb)
        np.testing.assert_array_equal(ra, rb)


def test_noise_depends_on_seed_and_has_the_given_std():
    ag = synthetic_ag(2.0)
    base = run_batch(SimulationParams(controller="passive-off"), ag)
    r1 = run_batch(SimulationParams(controller="passive-off", realism=Realism(lvdt_noise_m=1e-5, seed=1)), ag)
    r2 = run_batch(SimulationParams(controller="passive-off", realism=Realism(lvdt_noise_m=1e-5, seed=2)), ag)
    e1 = r1[:, CI["xp"]] - base[:, CI["xp"]]
    assert np.std(e1) == pytest.approx(1e-5, rel=0.05)
    assert abs(np.mean(e1)) < 3 * 1e-5 / np.sqrt(e1.size) * 3
    assert not np.array_equal(r1[:, CI["xp"]], r2[:, CI["xp"]])
    # LVDT noise is recorded only: it does not feed back into the structure.
    np.testing.assert_array_equal(r1[:, CI["x1"]], base[:, CI["x1"]])


def test_adc_quantisation_step():
    p = SimulationParams(controller="passive-on", realism=Realism(adc_bits=10))
    f = run_batch(p, synthetic_ag(1.0))[:, CI["f_d"]]
    q = 2 * 3000.0 / 2**10
    np.testing.assert_allclose(f / q, np.round(f / q), atol=1e-9)


def test_extra_delay_shows_in_tracking_delay():
    ag = synthetic_ag(4.0)
    ref = run_batch(SimulationParams(controller="uncontrolled"), ag)
    d0 = compute_indices(run_batch(SimulationParams(controller="passive-off"), ag), ref,
                         {"controller": "passive-off"})["tracking_delay_ms"]
    p4 = SimulationParams(controller="passive-off", realism=Realism(extra_delay_steps=4))
    d4 = compute_indices(run_batch(p4, ag), ref, {"controller": "passive-off"})["tracking_delay_ms"]
    assert d4 - d0 == pytest.approx(4 * DT * 1e3, abs=0.25)


# Tolerance of the split interface: the rig holds the displacement command over the step (D/A
# zero-order hold) and the structure holds the force measured at the end of the step, so the
# coupling is first-order in Ts instead of the coupled RK4's fourth order. Measured on El Centro
# (20 s): |dJ| <= 1.3 % (J3 of model-qft); on this synthetic record less. We allow 3 %.
SPLIT_RTOL = 0.03


@pytest.mark.parametrize("controller", ["passive-on", "clipped-qft", "model-qft"])
def test_partitioned_stepper_and_substructure_reproduce_coupled_indices(controller):
    p = SimulationParams(controller=controller)
    ag = synthetic_ag(6.0)
    ref = run_batch(p.replace(controller="uncontrolled"), ag)
    i_c = compute_indices(run_batch(p, ag), ref, p)
    i_s = compute_indices(run_partitioned(p, ag), ref, p)
    for key in ("J1", "J2", "J3", "J4", "J5", "J6"):
        assert i_s[key] == pytest.approx(i_c[key], rel=SPLIT_RTOL), key


def test_advance_structure_is_the_contract_spelling():
    p, ag = SimulationParams(controller="clipped-qft"), synthetic_ag(0.2)
    a, b = PartitionedStepper(p, ag), PartitionedStepper(p, ag)
    ra, rb = np.empty(N_CHANNELS), np.empty(N_CHANNELS)
    a.advance(1e-4, 50.0, ra)
    b.advance_structure(50.0, 1e-4, rb)
    np.testing.assert_array_equal(ra, rb)


def test_uncontrolled_matches_linear_building_response():
    p = SimulationParams(controller="uncontrolled")
    ag = synthetic_ag(6.0)
    out = run_batch(p, ag)
    b = p.building()
    A, _, E = b.state_space()
    sys = control.ss(A, E.reshape(6, 1), np.eye(6)[:1], 0)
    t = np.arange(ag.size) * DT
    ref = control.forced_response(sys, t, ag).outputs
    np.testing.assert_allclose(out[:, CI["x1"]], ref, atol=2e-6 * np.max(np.abs(ref)))
    assert np.all(out[:, [CI["f_d"], CI["F"], CI["v_cmd"], CI["xp"]]] == 0.0)


def test_row_layout_and_absolute_acceleration():
    p = SimulationParams(controller="passive-on")
    ag = synthetic_ag(2.0)
    out = run_batch(p, ag)
    np.testing.assert_allclose(out[:, CI["t"]], np.arange(ag.size) * DT)
    np.testing.assert_array_equal(out[:, CI["ag"]], ag)
    np.testing.assert_allclose(out[:, CI["F"]], 60.0 * out[:, CI["f_d"]])
    np.testing.assert_allclose(out[:, CI["xp_des"]], out[:, CI["x1"]] / 7.25)
    # a1 from the equation of motion equals the numerical derivative of v1 plus ag
    a1_num = np.gradient(out[:, CI["v1"]], DT) + ag
    np.testing.assert_allclose(out[50:-50, CI["a1"]], a1_num[50:-50], atol=0.02 * np.max(np.abs(a1_num)))
    assert np.all(out[:, CI["v_cmd"]] == 5.0)


def test_damper_dissipates_energy_in_the_coupled_run():
    out = run_batch(SimulationParams(controller="clipped-qft"), synthetic_ag(6.0))
    power = out[:, CI["f_d"]] * out[:, CI["vp"]]
    n = int(1 / 1.09 / DT)                       # one first-mode period
    windows = [np.sum(power[i:i + n]) * DT for i in range(0, power.size - n, n)]
    assert all(w > 0 for w in windows)


def test_state_copy_restores():
    p, ag = SimulationParams(controller="model-qft"), synthetic_ag(1.0)
    st = Stepper(p, ag)
    row = np.empty(N_CHANNELS)
    for _ in range(100):
        st.step(row)
    saved = st.state
    a = [st.step(row) or row.copy() for _ in range(50)]
    st.set_state(saved)
    b = [st.step(row) or row.copy() for _ in range(50)]
    np.testing.assert_array_equal(a, b)


def test_substructure_tracks_a_slow_command():
    rig = Substructure(SimulationParams(controller="passive-off"))
    t = np.arange(2000) * DT
    d = 0.003 * np.sin(2 * np.pi * 1.0 * t)
    xp = np.array([rig.step(di, 0.0)[1] for di in d])
    np.testing.assert_allclose(xp[400:], np.interp(t[400:] - 0.0013, t, d), atol=2e-5)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Stepper(SimulationParams(), np.array([0.0, np.nan, 1.0])), "ag"),
        (lambda: Stepper(SimulationParams(), np.zeros(1)), "ag"),
        (lambda: Stepper({"dt": 5e-4}, np.zeros(10)), "params"),
        (lambda: Stepper(SimulationParams(), np.zeros(3)).step(np.zeros(3)), "row_out"),
        (lambda: Substructure(SimulationParams()).step(float("nan"), 0.0), "xp_des"),
        (lambda: PartitionedStepper(SimulationParams(), np.zeros(3)).advance(0.0, float("inf"),
                                                                             np.zeros(N_CHANNELS)), "f_meas"),
    ],
    ids=["nan-ag", "short-ag", "dict-params", "bad-row", "nan-command", "inf-force"],
)
def test_bad_input(make, match):
    with pytest.raises(StepperError, match=match):
        make()


def test_stepping_past_the_end():
    st = Stepper(SimulationParams(), np.zeros(3))
    row = np.empty(N_CHANNELS)
    st.step(row)
    st.step(row)
    with pytest.raises(StepperError, match="ends at step 2"):
        st.step(row)
