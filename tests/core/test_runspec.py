"""The run spec: defaults, bounds and checks in one place (rt_engine.core.runspec.RunSpec), every
error located as data (``loc``/``msg``), and the core's other input errors located the same way."""

from __future__ import annotations

import math
import pickle

import pytest

from rt_engine.core.control.controllers import ControllerError, ControllerTF
from rt_engine.core.control.laws import CONTROLLERS, LawError, LawParams
from rt_engine.core.errors import FieldError, format_loc
from rt_engine.core.model.damper import BoucWenParams, DamperError
from rt_engine.core.model.ground_motion import GroundMotion, RecordError, check_scale, load_record
from rt_engine.core.params import ParamsError, Realism, SimulationParams
from rt_engine.core.runspec import MAX_DURATION_S, SPEC_KEYS, RunSpec, SpecError
from rt_engine.core.safety import Limits, LimitsError
from rt_engine.core.spec import RigProfile, prepare_run


def test_defaults_are_the_contracts():
    d = RunSpec.from_dict({}).to_dict()
    assert set(d) == SPEC_KEYS
    assert d == {"record": "elcentro", "scale": 0.4, "controller": "clipped-qft", "controller_tf": None,
                 "design_id": None, "law": {"sc": 175.1, "feedback_sign": -1, "coupling": True},
                 "rig": "virtual", "mode": "fast", "dt": 5e-4, "duration": None, "limits": {},
                 "realism": {"lvdt_noise_m": 0.0, "loadcell_noise_n": 0.0, "adc_bits": None,
                             "extra_delay_steps": 0, "seed": 0}}


def test_to_dict_round_trips_and_writes_complex_numbers_as_pairs():
    spec = RunSpec.from_dict({"scale": 0.3, "controller": "model-qft", "design_id": 7, "dt": 2.5e-4,
                              "controller_tf": {"gain": 2.0, "zeros": [-1.0], "poles": [[-2, 3], [-2, -3]]},
                              "law": {"sc": 100}, "limits": {"stroke_m": 0.005, "timeout_steps": 12},
                              "realism": {"adc_bits": 12, "seed": 5}, "duration": 3})
    d = spec.to_dict()
    assert d["controller_tf"] == {"gain": 2.0, "zeros": [[-1.0, 0.0]], "poles": [[-2.0, 3.0], [-2.0, -3.0]]}
    assert d["law"] == {"sc": 100.0, "feedback_sign": -1, "coupling": True}
    assert d["limits"] == {"stroke_m": 0.005, "timeout_steps": 12} and d["duration"] == 3.0
    assert RunSpec.from_dict(d) == spec
    p = spec.params()
    assert isinstance(p, SimulationParams) and p.dt == 2.5e-4 and p.realism.adc_bits == 12
    assert p.controller_tf == spec.controller_tf and p.law.sc == 100.0


BAD = [   # (spec, loc, words in the message)
    ({"scale": 0}, ("scale",), "greater than 0"),
    ({"scale": -1}, ("scale",), "greater than 0"),
    ({"scale": 101}, ("scale",), "less than or equal to 100"),
    ({"scale": "0.4"}, ("scale",), "must be a number"),
    ({"scale": None}, ("scale",), "must be a number"),
    ({"scale": math.nan}, ("scale",), "finite"),
    ({"dt": 0}, ("dt",), "greater than 0"),
    ({"dt": 0.1}, ("dt",), "less than or equal"),
    ({"dt": 1e-3}, ("dt",), "RK4 stability limit"),
    ({"duration": 601}, ("duration",), "less than or equal"),
    ({"duration": -2}, ("duration",), "greater than 0"),
    ({"duration": True}, ("duration",), "must be a number"),
    ({"controller": "pid"}, ("controller",), "clipped-qft"),
    ({"mode": "slow"}, ("mode",), "realtime"),
    ({"record": ""}, ("record",), "record name"),
    ({"record": 3}, ("record",), "record name"),
    ({"rig": ""}, ("rig",), "rig name"),
    ({"rig": "r" * 101}, ("rig",), "1..100"),
    ({"design_id": 0}, ("design_id",), "design id"),
    ({"design_id": 3, "controller": "passive-on"}, ("design_id",), "QFT controller"),
    ({"law": {"feedback_sign": 2}}, ("law", "feedback_sign"), "-1 or +1"),
    ({"law": {"sc": -1}}, ("law", "sc"), "> 0"),
    ({"law": {"vmax": 3}}, ("law", "vmax"), "unknown field"),
    ({"law": [1]}, ("law",), "object"),
    ({"realism": {"adc_bits": 1}}, ("realism", "adc_bits"), "[2, 32]"),
    ({"realism": {"lvdt_noise_m": 2.0}}, ("realism", "lvdt_noise_m"), "<= 1"),
    ({"realism": {"lvdt_range_m": 1}}, ("realism", "lvdt_range_m"), "unknown field"),
    ({"limits": {"stroke_m": -1}}, ("limits", "stroke_m"), "> 0"),
    ({"limits": {"warp_factor": 9}}, ("limits", "warp_factor"), "unknown limit"),
    ({"limits": {"force_n": "lots"}}, ("limits", "force_n"), "number"),
    ({"limits": {"voltage_min": 6}}, ("limits", "voltage_min"), "voltage_max"),
    ({"limits": None}, ("limits",), "object"),
    ({"controller_tf": {"gain": 0}}, ("controller_tf", "gain"), "nonzero"),
    ({"controller_tf": {"gain": 1, "zeros": [-1, -2], "poles": [-1]}}, ("controller_tf", "zeros"),
     "improper"),
    ({"controller_tf": {"gain": 1, "poles": [[-1, 2]]}}, ("controller_tf", "poles"), "conjugate"),
    ({"controller_tf": {"gain": 1, "poles": [[-1, "x"]]}}, ("controller_tf", "poles", 0, 1), "number"),
    ({"controller_tf": {"gain": 1, "poles": [-1.0] * 51}}, ("controller_tf", "poles"), "at most 50"),
    ({"controller_tf": {"gain": 1, "k": 2}}, ("controller_tf",), "unknown field"),
    ({"controller_tf": "1/s"}, ("controller_tf",), "object"),
    ({"controller_tf": {"gain": 1}, "controller": "uncontrolled"}, ("controller_tf",), "QFT controller"),
    ({"colour": "red"}, ("colour",), "unknown field"),
]


@pytest.mark.parametrize("spec, loc, words", BAD, ids=[format_loc(b[1]) + ":" + str(b[0])[:30] for b in BAD])
def test_every_error_names_its_field_as_data(spec, loc, words):
    with pytest.raises(SpecError) as info:
        RunSpec.from_dict(spec)
    exc = info.value
    assert exc.loc == loc and words in exc.msg, (exc.loc, exc.msg)
    assert str(exc) == f"{format_loc(loc)}: {exc.msg}"   # the text says the same, once
    assert exc.errors[0].loc == loc
    # prepare_run refuses the same spec with the same error (it checks through RunSpec)
    with pytest.raises(SpecError) as again:
        prepare_run(spec, RigProfile(), envelope=False, reference=False)
    assert again.value.loc == loc


def test_all_problems_are_reported_one_per_field():
    with pytest.raises(SpecError) as info:
        RunSpec.from_dict({"scale": -1, "dt": 0.05, "mode": "slow", "limits": {"stroke_m": 0}})
    assert [e.loc for e in info.value.errors] == [("scale",), ("dt",), ("mode",), ("limits", "stroke_m")]
    assert info.value.loc == ("scale",)


def test_not_an_object():
    with pytest.raises(SpecError, match="JSON object") as info:
        RunSpec.from_dict([1, 2])
    assert info.value.loc == ()


def test_with_controller_keeps_a_controller_of_its_own_only_for_a_qft_law():
    spec = RunSpec.from_dict({"controller_tf": {"gain": 2, "poles": [-3]}, "design_id": 4})
    assert spec.with_controller("model-qft").controller_tf == spec.controller_tf
    off = spec.with_controller("passive-off")
    assert off.controller == "passive-off" and off.controller_tf is None and off.design_id is None
    with pytest.raises(SpecError) as info:
        spec.with_controller("lqr")
    assert info.value.loc == ("controller",)
    assert [RunSpec.from_dict({}).with_controller(c).controller for c in CONTROLLERS] == list(CONTROLLERS)


def test_prepare_run_takes_a_runspec_and_bounds_it_by_the_rig():
    spec = RunSpec.from_dict({"duration": 1.0, "limits": {"force_n": 2000}})
    prep = prepare_run(spec, RigProfile(), reference=False)
    assert prep.n_steps == 2000 and prep.limits.force_n == 2000 and prep.spec["rig"] == "virtual"
    assert prep.spec == {**spec.to_dict(), "mode": "fast"}
    with pytest.raises(LimitsError) as info:   # looser than the rig's hard limit
        prepare_run(spec, RigProfile(limits=Limits(force_n=1000)), reference=False)
    assert info.value.loc == ("limits", "force_n") and "hard limit" in info.value.msg
    # a record longer than the engine's maximum, with no duration given
    long = GroundMotion("long", 0.5, [0.0] * int(2 * MAX_DURATION_S + 10), 0.4)
    with pytest.raises(SpecError) as info:
        prepare_run({}, RigProfile(), long, reference=False)
    assert info.value.loc == ("duration",) and "maximum" in info.value.msg


# --- the core's other input errors carry loc the same way ---------------------------------
OTHER = [
    (lambda: SimulationParams(dt=1e-3), ParamsError, ("dt",)),
    (lambda: SimulationParams(controller="lqr"), ParamsError, ("controller",)),
    (lambda: SimulationParams.from_dict({"Ts": 1}), ParamsError, ("params",)),
    (lambda: Realism(adc_bits=1), ParamsError, ("realism", "adc_bits")),
    (lambda: Realism.from_dict({"warp": 1}), ParamsError, ("realism",)),
    (lambda: LawParams(feedback_sign=3), LawError, ("law", "feedback_sign")),
    (lambda: ControllerTF(1.0, (), ((-1.0, "x"),)), ControllerError, ("poles", 0, 1)),
    (lambda: BoucWenParams(eta=0), DamperError, ("damper", "eta")),
    (lambda: Limits.from_dict({"stroke_m": 0}), LimitsError, ("limits", "stroke_m")),
    (lambda: Limits().tightened({"force_n": 4000}), LimitsError, ("limits", "force_n")),
    (lambda: check_scale(-1), RecordError, ("scale",)),
    (lambda: load_record("atlantis"), RecordError, ("record",)),
    (lambda: load_record("elcentro").resample(1e-3, -1), RecordError, ("duration",)),
]


@pytest.mark.parametrize("make, cls, loc", OTHER, ids=[f"{o[1].__name__}:{format_loc(o[2])}" for o in OTHER])
def test_core_input_errors_are_located(make, cls, loc):
    with pytest.raises(cls) as info:
        make()
    exc = info.value
    assert isinstance(exc, FieldError) and isinstance(exc, ValueError)
    assert exc.loc == loc and exc.msg and exc.msg in str(exc)
    # picklable (the engine's processes), loc and msg kept
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is cls and back.loc == exc.loc and back.msg == exc.msg and str(back) == str(exc)


def test_record_errors_keep_their_text_and_a_message_for_their_field():
    exc = RecordError("non-numeric value 'x'", "upload.csv", 3)
    assert str(exc) == "upload.csv, line 3: non-numeric value 'x'" and exc.loc == ("record",)
    assert exc.msg == str(exc)   # the file and line are not in the location: the message keeps them
    scale = RecordError("scale must be finite", "scale", loc=("scale",))
    assert scale.msg == "scale must be finite" and str(scale) == "scale: scale must be finite"
