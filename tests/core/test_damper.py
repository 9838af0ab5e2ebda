"""MR damper: Bouc-Wen (Eq 9-10) + voltage filter (Eq 11) with the identified parameters."""

from __future__ import annotations

import numpy as np
import pytest

from rt_engine.core.model.damper import BoucWenParams, DamperError, drive_damper, z_bound

AMP, FREQ = 0.00254, 5.0          # the paper's Fig. 5 test: 5 Hz, 0.254 cm


def _sine(t_end=2.0, dt=1e-4):
    t = np.arange(0.0, t_end, dt)
    w = 2 * np.pi * FREQ
    return t, AMP * np.sin(w * t), AMP * w * np.cos(w * t)


def test_bouc_wen_bound_matches_paper_z0():
    zb = z_bound(BoucWenParams())
    assert zb == pytest.approx(1.1034, abs=1e-4)
    assert zb == pytest.approx(1.11, rel=0.01)        # the paper's z0 = 1.11, within 1 %


def test_z_stays_within_bound_under_large_motion():
    t, xp, vp = _sine()
    _, z, _ = drive_damper(t, 4 * xp, 4 * vp, np.full(t.size, 5.0))
    assert np.max(np.abs(z)) <= z_bound(BoucWenParams()) + 1e-6
    assert np.max(np.abs(z)) > 1.09                 # and it does reach the plateau


def test_fig5_force_range_with_switching_voltage():
    # Voltage switching 0 V / 5 V every 0.5 s. Fig. 5 shows roughly +-1000..1500 N at 5 V and
    # under ~+-200 N at 0 V; we get +-1390 N and +-97 N.
    t, xp, vp = _sine()
    v = np.where((t % 1.0) < 0.5, 0.0, 5.0)
    f, _, u = drive_damper(t, xp, vp, v)
    on = (t > 0.8) & (t < 1.0)         # last 1 s of 5 V cycles (filter settled: 1/eta = 18 ms)
    off = (t > 0.3) & (t < 0.5)
    assert 1000 < np.max(f[on]) < 1600 and -1600 < np.min(f[on]) < -1000
    assert 50 < np.max(np.abs(f[off])) < 200
    assert np.max(u) <= 5.0 + 1e-9 and np.min(u) >= 0.0


def test_voltage_filter_time_constant():
    t = np.arange(0.0, 0.2, 1e-4)
    _, _, u = drive_damper(t, np.zeros_like(t), np.zeros_like(t), np.full(t.size, 5.0))
    k = np.searchsorted(t, 1 / 57.0)
    assert u[k] == pytest.approx(5.0 * (1 - np.exp(-1)), rel=2e-3)


@pytest.mark.parametrize("volts", [0.0, 2.5, 5.0], ids=["0V", "2.5V", "5V"])
def test_damper_never_injects_energy(volts):
    # For x0 = 0 the stiffness term is conservative, so the cyclic integral of f * xp' is the
    # Bouc-Wen + viscous dissipation and must be positive for every cycle.
    t, xp, vp = _sine(t_end=1.0)
    f, _, _ = drive_damper(t, xp, vp, np.full(t.size, volts))
    dt = t[1] - t[0]
    per = int(round(1 / FREQ / dt))
    for c in range(1, t.size // per):
        sl = slice(c * per, (c + 1) * per)
        assert np.sum(f[sl] * vp[sl]) * dt > 0.0


@pytest.mark.parametrize("field, value", [("eta", 0.0), ("gamma", float("nan")), ("n", 0.5), ("A", "x")],
                         ids=["eta-zero", "gamma-nan", "n-small", "A-text"])
def test_bad_damper_parameter_named(field, value):
    with pytest.raises(DamperError, match=f"damper.{field}"):
        BoucWenParams(**{field: value})


def test_drive_damper_bad_input():
    t = np.arange(5.0)
    with pytest.raises(DamperError, match="^vp"):
        drive_damper(t, t, np.r_[t[:4], np.nan], t)
