"""Actuator G_xu (Eq 12-18) and feedforward compensator G_ff (Eq 19-25)."""

from __future__ import annotations

import control
import numpy as np
import pytest

from rt_engine.core.model.actuator import (
    BLOCK_NAMES,
    ActuatorError,
    ActuatorParams,
    state_space_blocks,
    transfer_functions,
)


@pytest.fixture(scope="module")
def tfs():
    return transfer_functions()


@pytest.mark.parametrize("name", ["xu_V0", "xu_Vmax", "ff_V0", "ff_Vmax"])
def test_dc_gains_are_one(tfs, name):
    assert float(np.real(control.dcgain(tfs[name]))) == pytest.approx(1.0, abs=2e-3)


def test_gt_maps_5v_to_one(tfs):
    assert float(np.real(control.dcgain(tfs["t"]))) * 5.0 == pytest.approx(1.0)


@pytest.mark.parametrize("v", ["V0", "Vmax"])
def test_compensated_actuator_is_unity_in_band(tfs, v):
    # G_ff * G_xu ~ 1 up to 10 Hz: magnitude within 1 %, and the remaining phase is a pure lag
    # of about 1 ms (the compensator's own poles at ~2400-2900 rad/s), which is what the
    # tracking-delay index of a simulated run then shows.
    w = 2 * np.pi * np.linspace(0.1, 10.0, 50)
    g = tfs[f"ff_{v}"](1j * w) * tfs[f"xu_{v}"](1j * w)
    np.testing.assert_allclose(np.abs(g), 1.0, atol=0.01)
    delay = -np.angle(g) / w
    assert np.all(delay > 0.5e-3) and np.all(delay < 1.2e-3)
    raw = -np.angle(tfs[f"xu_{v}"](1j * w)) / w
    assert np.all(raw > 5 * delay)                   # the uncompensated actuator lags much more


def test_uncompensated_actuator_lags(tfs):
    g = tfs["xu_V0"](1j * 2 * np.pi * 5.0)
    assert np.degrees(np.angle(g)) < -10.0          # ~ several ms of delay at 5 Hz


def test_state_space_blocks_match_transfer_functions(tfs):
    A, B, C, D = state_space_blocks()
    s = 1j * 2 * np.pi * np.array([0.5, 3.0, 20.0, 100.0])
    for i, name in enumerate(BLOCK_NAMES):
        ss = np.array([C[i] @ np.linalg.solve(si * np.eye(3) - A[i], B[i]) + D[i] for si in s])
        np.testing.assert_allclose(ss, tfs[name](s), rtol=1e-9, err_msg=name)
    # G_xu blocks are strictly proper with relative degree 3: x_p' = C A x exactly.
    for i in (2, 3):
        assert D[i] == 0.0
        assert abs(C[i] @ B[i]) < 1e-12 * np.linalg.norm(C[i]) * np.linalg.norm(B[i])


@pytest.mark.parametrize("field, value", [("xu0_k", -1.0), ("tau_t", float("inf")), ("vmax", 0)],
                         ids=["negative-gain", "inf-tau", "zero-vmax"])
def test_bad_parameter_named(field, value):
    with pytest.raises(ActuatorError, match=f"actuator.{field}"):
        ActuatorParams(**{field: value})
