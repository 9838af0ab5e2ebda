"""Limits as data, the trip monitor, every limit tripping the run it should, e-stop within one
step, NaN/inf, and the pre-run envelope check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rt_engine.core.channels import CHANNEL_INDEX, N_CHANNELS
from rt_engine.core.safety import EnvelopeError, Limits, LimitsError, SafetyMonitor, envelope_peaks
from rt_engine.engine.executor import RunExecutor, RunState, prepare_run
from rt_engine.rigs.base import RigTrip
from rt_engine.rigs.network import NetworkRig
from rt_engine.rigs.virtual import VirtualRig

SPEC = {"record": "elcentro", "duration": 3.0, "mode": "fast"}


def test_default_limits_are_the_rd1005():
    lim = Limits()
    assert lim.stroke_m == 0.0127 and lim.force_n == 3000 and (lim.voltage_min, lim.voltage_max) == (0, 5)
    assert Limits.from_dict(lim.to_dict()) == lim


@pytest.mark.parametrize("over,field", [
    ({"stroke_m": 0.02}, "limits.stroke_m"), ({"force_n": 4000}, "limits.force_n"),
    ({"voltage_max": 6}, "limits.voltage_max"), ({"voltage_min": -1}, "limits.voltage_min"),
    ({"bogus": 1}, "limits.bogus"), ({"force_n": "a lot"}, "limits.force_n"),
    ({"drift_m": math.nan}, "limits.drift_m"), ({"timeout_steps": 11}, "limits.timeout_steps"),
], ids=["stroke", "force", "vmax", "vmin", "unknown", "string", "nan", "timeout"])
def test_overrides_beyond_the_hard_limits_are_refused_naming_the_field(over, field):
    with pytest.raises(LimitsError, match=field.replace(".", r"\.")):
        Limits().tightened(over)


def test_overrides_within_the_hard_limits_apply():
    lim = Limits().tightened({"stroke_m": 0.005, "voltage_max": 3})
    assert lim.stroke_m == 0.005 and lim.voltage_max == 3 and lim.force_n == 3000
    assert lim.clamp_voltage(4.0) == 3 and lim.clamp_voltage(-1) == 0 and lim.clamp_voltage(math.nan) == 0


def _row(**kw):
    r = np.zeros(N_CHANNELS)
    for k, v in kw.items():
        r[CHANNEL_INDEX[k]] = v
    return r


@pytest.mark.parametrize("row,code", [
    (_row(xp=0.013), "stroke"), (_row(xp=-0.013), "stroke"), (_row(f_d=3001), "force"),
    (_row(vp=-0.3), "velocity"), (_row(x1=0.05, x2=0.14), "drift"), (_row(a3=math.inf), "nonfinite"),
    (_row(z=math.nan), "nonfinite"),
])
def test_monitor_trips(row, code):
    tr = SafetyMonitor(Limits()).check(row, 12)
    assert tr is not None and tr.code == code and tr.step == 12


def test_monitor_passes_a_quiet_row():
    assert SafetyMonitor(Limits()).check(_row(xp=0.012, f_d=-2999, vp=0.2, x1=0.07), 1) is None


@pytest.fixture(scope="module")
def rig():
    return VirtualRig()


@pytest.fixture(scope="module")
def baseline(rig, tmp_path_factory):
    prep = prepare_run(SPEC, rig)
    res = RunExecutor(prep, rig, tmp_path_factory.mktemp("base"), write_csv=False).run()
    assert res.state is RunState.COMPLETED
    return res


@pytest.mark.parametrize("field,code", [("stroke_m", "stroke"), ("force_n", "force"),
                                        ("velocity_mps", "velocity"), ("drift_m", "drift")])
def test_every_limit_trips_the_run(rig, baseline, tmp_path, field, code):
    peak = envelope_peaks(baseline.signals)[field]
    spec = dict(SPEC, limits={field: peak * 0.5})
    res = RunExecutor(prepare_run(spec, rig), rig, tmp_path, write_csv=False).run()
    assert res.state is RunState.ABORTED and res.trip.code == code
    k = res.trip.step
    # every sample up to (and including) the tripping one is kept, bit-identical to the free run
    assert res.n_samples == k + 1
    np.testing.assert_array_equal(res.signals, baseline.signals[: k + 1])
    # the trip happened at the first sample beyond the limit
    assert SafetyMonitor(Limits().tightened({field: peak * 0.5})).check(baseline.signals[k], k) is not None
    assert all(SafetyMonitor(Limits().tightened({field: peak * 0.5})).check(baseline.signals[i], i) is None
               for i in range(k))
    assert f"step {k}" in res.reason


def test_voltage_is_clamped_not_tripped(rig, tmp_path):
    res = RunExecutor(prepare_run(dict(SPEC, limits={"voltage_max": 2.0}), rig), rig, tmp_path,
                      write_csv=False).run()
    assert res.state is RunState.COMPLETED
    v = res.signals[:, CHANNEL_INDEX["v_cmd"]]
    assert v.max() == pytest.approx(2.0) and v.min() >= 0.0


class NanRig(VirtualRig):
    def step(self, k, row):
        super().step(k, row)
        if k == 777:
            row[CHANNEL_INDEX["x2"]] = math.nan


def test_nan_trips_the_run_and_keeps_the_samples(baseline, tmp_path):
    rig = NanRig()
    res = RunExecutor(prepare_run(SPEC, rig), rig, tmp_path, write_csv=False).run()
    assert res.state is RunState.ABORTED and res.trip.code == "nonfinite" and res.trip.step == 777
    assert "x2" in res.trip.reason
    np.testing.assert_array_equal(res.signals[:777], baseline.signals[:777])


@pytest.mark.parametrize("mode", ["fast", "realtime"])
def test_estop_takes_effect_within_one_step(rig, baseline, tmp_path, mode):
    prep = prepare_run(dict(SPEC, mode=mode, duration=1.0), rig)
    ex = None

    def hook(k):
        if k == 300:
            ex.request_estop("e-stop by test")

    ex = RunExecutor(prep, rig, tmp_path, step_hook=hook, write_csv=False)
    res = ex.run()
    assert res.state is RunState.ABORTED and res.trip.code == "estop"
    assert res.trip.step == 300 and res.n_samples == 301   # the step after the request did not run
    assert "e-stop by test" in res.reason
    np.testing.assert_array_equal(res.signals, baseline.signals[:301])


def test_envelope_check_refuses_an_over_limit_hardware_run():
    rig = NetworkRig("net1", "127.0.0.1", 9)   # never contacted: the check runs before the rig
    with pytest.raises(EnvelopeError) as exc:
        prepare_run(dict(SPEC, limits={"stroke_m": 0.001, "force_n": 500}), rig)
    text = str(exc.value)
    assert "stroke" in text and "force" in text and "velocity" not in text
    assert len(exc.value.violations) == 2


def test_envelope_check_passes_a_run_within_limits_and_forces_realtime():
    prep = prepare_run(SPEC, NetworkRig("net1", "127.0.0.1", 9))
    assert prep.mode == "realtime"
    assert prep.envelope["stroke_m"] < 0.0127 and prep.envelope["voltage_max"] <= 5.0


def test_virtual_rig_runs_skip_the_envelope_check(rig):
    prep = prepare_run(dict(SPEC, limits={"stroke_m": 0.001}), rig)
    assert prep.envelope is None


class FaultyRig(VirtualRig):
    """A plugin rig that trips at step 50 before writing that step's row."""

    def step(self, k, row):
        if k == 50:
            row[:] = 123.0   # garbage in the slot: must not become a sample
            raise RigTrip("rig", "driver lost the DAQ")
        super().step(k, row)


def test_a_rig_trip_without_a_row_keeps_the_samples_before_it(baseline, tmp_path):
    rig = FaultyRig()
    res = RunExecutor(prepare_run(SPEC, rig), rig, tmp_path, write_csv=False).run()
    assert res.state is RunState.ABORTED and res.trip.code == "rig" and res.trip.step == 49
    assert res.n_samples == 50 and "driver lost the DAQ" in res.reason
    np.testing.assert_array_equal(res.signals, baseline.signals[:50])


def test_run_size_is_capped_in_steps_and_memory():
    """Issue 11: a run's size is checked before anything is allocated (the engine died on
    dt = 1e-12: 7.28 TiB); the error names dt and says how big the run would be."""
    import pytest as _pt

    from rt_engine.core.channels import N_CHANNELS
    from rt_engine.core.runspec import MAX_SIGNAL_BYTES, MAX_STEPS, SpecError, check_size

    assert check_size(5e-4, 600.0) == 1_200_000          # the longest run at the default step fits
    with _pt.raises(SpecError, match=r"^dt: 10 s at dt 1e-12 s is 1e\+13 steps"):
        check_size(1e-12, 10.0)
    by_memory = MAX_SIGNAL_BYTES // (8 * N_CHANNELS)      # rows of signals the memory cap allows
    assert by_memory < MAX_STEPS
    with _pt.raises(SpecError, match="MiB"):
        check_size(600.0 / (by_memory + 10), 600.0)     # within the step cap, beyond the memory cap
    with _pt.raises(SpecError, match="^dt: "):
        check_size(float("nan"), 10.0)
