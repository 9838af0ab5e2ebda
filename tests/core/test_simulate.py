"""The batch simulator on the paper's records: convergence, control effect, errors."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from rt_engine.core.channels import N_CHANNELS
from rt_engine.core.model.ground_motion import load_record
from rt_engine.core.params import ParamsError, SimulationParams
from rt_engine.core.simulate import SimulateError, clear_reference_cache, simulate

RECORDS = ["elcentro", "lomaprieta", "northridge"]
JS = ("J1", "J2", "J3", "J4", "J5", "J6")


@pytest.fixture(scope="module")
def records():
    return {name: load_record(name, 0.4) for name in RECORDS}


@pytest.mark.parametrize("record", RECORDS)
@pytest.mark.parametrize("controller", ["passive-off", "passive-on"])
def test_rk4_convergence_halving_ts(records, record, controller):
    # With the voltage fixed, halving Ts isolates the RK4 error of the whole coupled chain.
    a = simulate(records[record], SimulationParams(controller=controller)).indices
    b = simulate(records[record], SimulationParams(controller=controller, dt=2.5e-4)).indices
    for key in JS:
        assert b[key] == pytest.approx(a[key], rel=0.005), key


@pytest.mark.parametrize("record", RECORDS)
@pytest.mark.parametrize("controller", ["clipped-qft", "model-qft"])
def test_halving_ts_with_sampled_laws(records, record, controller):
    # With a law, halving Ts also doubles the controller's sample rate and halves the
    # quantisation of the 0/5 V switching instants: a different sampled-data system, not only
    # a finer integration. Measured: J3/J5 change < 0.2 %, J1/J2/J4/J6 up to 1.7 % (clipped QFT,
    # Northridge, J2). See docs/model.md.
    a = simulate(records[record], SimulationParams(controller=controller)).indices
    b = simulate(records[record], SimulationParams(controller=controller, dt=2.5e-4)).indices
    for key in ("J3", "J5"):
        assert b[key] == pytest.approx(a[key], rel=0.005), key
    for key in ("J1", "J2", "J4", "J6"):
        assert b[key] == pytest.approx(a[key], rel=0.02), key


@pytest.mark.parametrize("record", RECORDS)
@pytest.mark.parametrize("controller", ["clipped-qft", "model-qft"])
def test_qft_laws_reduce_first_floor_drift(records, record, controller):
    res = simulate(records[record], SimulationParams(controller=controller))
    assert res.indices["J3"] < 0.8 * res.reference["J3"]
    assert res.indices["J2"] < 1.1          # RMS floor acceleration not (much) above uncontrolled


def test_result_shape_and_fields(records):
    res = simulate(records["elcentro"], SimulationParams(controller="model-qft"), duration=2.0,
                   clock=time.monotonic)
    assert res.signals.shape == (4001, N_CHANNELS) and res.steps == 4000 and res.dt == 5e-4
    assert res.record_name == "elcentro" and res.scale == 0.4 and res.wall_s > 0
    assert res.indices["uncontrolled_peak_acc"] == pytest.approx(res.reference["uncontrolled_peak_acc"])
    json.dumps(res.indices)
    json.dumps(res.params.snapshot())


def test_progress_is_reported_in_chunks(records):
    seen = []
    simulate(records["elcentro"], SimulationParams(), duration=10.0, progress=seen.append)
    assert len(seen) >= 3 and seen == sorted(seen) and seen[-1] == 1.0


def test_reference_is_cached(records):
    clear_reference_cache()
    p = SimulationParams(controller="passive-on")
    r1 = simulate(records["elcentro"], p, duration=3.0)
    r2 = simulate(records["elcentro"], p.replace(controller="passive-off"), duration=3.0)
    assert r1.reference == r2.reference
    unc = simulate(records["elcentro"], p.replace(controller="uncontrolled"), duration=3.0, reference=False)
    np.testing.assert_allclose(r1.reference["J3"], unc.indices["J3"])
    assert unc.indices["J1"] == pytest.approx(1.0)


def test_controller_override(records):
    p = SimulationParams(controller="clipped-qft",
                         controller_tf={"gain": 1.0, "zeros": [], "poles": [-100.0]})
    res = simulate(records["elcentro"], p, duration=4.0)
    default = simulate(records["elcentro"], SimulationParams(controller="clipped-qft"), duration=4.0)
    assert res.indices["J3"] != default.indices["J3"]


def test_params_round_trip_json():
    p = SimulationParams(controller="model-qft", dt=2.5e-4,
                         realism={"lvdt_noise_m": 1e-6, "adc_bits": 16, "seed": 3},
                         controller_tf={"gain": 2.0, "zeros": [[-1.0, 2.0], [-1.0, -2.0]],
                                        "poles": [-3.0, -4.0, -5.0]})
    assert SimulationParams.from_dict(json.loads(json.dumps(p.to_dict()))) == p


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(dt=0.0), r"^dt: must be > 0"),
        (dict(dt=-1e-3), r"^dt: must be > 0"),
        (dict(dt=float("nan")), r"^dt: must be finite"),
        (dict(dt=1e-3), r"^dt: .*RK4 stability limit 0\.00089"),
        (dict(controller="lqr"), r"^controller: unknown"),
        (dict(controller_tf={"gain": 1.0, "zeros": [-1.0, -2.0], "poles": [-1.0]}), r"^zeros: improper"),
        (dict(scale=-0.4), r"^scale"),
        (dict(integrator="euler"), r"^integrator"),
        (dict(realism={"adc_bits": 1}), r"^realism.adc_bits"),
        (dict(law={"sc": float("nan")}), r"^law.sc"),
    ],
    ids=["dt-zero", "dt-negative", "dt-nan", "dt-unstable", "unknown-controller", "improper-controller",
         "negative-scale", "unknown-integrator", "adc-bits", "law-nan"],
)
def test_bad_params(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SimulationParams(**kwargs)


def test_params_from_dict_unknown_field():
    with pytest.raises(ParamsError, match="unknown field"):
        SimulationParams.from_dict({"Ts": 1e-3})


def test_simulate_bad_inputs(records):
    with pytest.raises(SimulateError, match="record"):
        simulate(np.zeros(10), SimulationParams())
    with pytest.raises(SimulateError, match="progress"):
        simulate(records["elcentro"], SimulationParams(), duration=1.0, progress=3)
