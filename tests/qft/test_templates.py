"""Exact templates: computed boundaries against brute force over dense parameter grids."""

import numpy as np
import pytest
from qft_brute import brute_allowed, discrepancy_db

from rt_engine.core.qft import evaluate_design
from rt_engine.core.qft.bounds import compute_bounds
from rt_engine.core.qft.design import evaluator_for, parse_description
from rt_engine.core.qft.plant import UncertainParameter
from rt_engine.core.qft.presets import preset
from rt_engine.core.qft.specs import SPEC_TYPES

TYPE1 = {"plant": {"num": ["k"], "den": [1, "a", 0]},
         "params": {"k": {"interval": [1, 10]}, "a": {"interval": [1, 5]}},
         "frequencies_hz": [0.02, 0.1, 0.5, 2],
         "specs": [{"type": "stability", "weight": 1.3, "name": "W1"},
                   {"type": "sensitivity", "weight": 2.0, "name": "W2"}]}


def dense_reference(desc, n=101, n_third=21):
    """The same design on an n × n (× discrete) Cartesian grid, linear spacing: the brute force.
    A third interval (vibration-model's z0, a pure gain factor of the plant) gets `n_third`
    points: 101³ points per frequency would be a million."""
    seen = []

    def dense(v):
        if isinstance(v, dict) and "interval" in v:
            seen.append(v)
            return {"interval": v["interval"], "n": n if len(seen) <= 2 else n_third, "spacing": "linear"}
        return v
    params = {k: dense(v) for k, v in desc["params"].items()}
    d = parse_description({**desc, "params": params, "template": "grid"})
    P, P0 = d.plant.response(d.omegas), d.plant.nominal_response(d.omegas)
    return d, compute_bounds(d.specs, d.omegas, P, P0, d.phase_deg), P, P0


def worst(ev, ref, what="combined"):
    out = []
    for f in range(len(ev.bounds)):
        b = ev.bounds[f][what] if what == "combined" else ev.bounds[f]["specs"][what]
        r = ref[f][what] if what == "combined" else ref[f]["specs"][what]
        out.append(discrepancy_db(b, r))
    return np.max(out, axis=0)


def test_five_grid_points_on_a_decade_gain_are_unsafe_and_the_exact_template_is_not():
    d_ref, ref, _, _ = dense_reference(TYPE1)
    five = {"k": {"interval": [1, 10], "n": 5, "spacing": "linear"}, "a": {"interval": [1, 5], "n": 5}}
    grid = evaluator_for(parse_description({**TYPE1, "template": "grid", "params": five}))
    unsafe_grid, _ = worst(grid, ref)
    assert unsafe_grid > 5.0                       # the finding: up to ~10 dB on the unsafe side
    ev = evaluator_for(parse_description(TYPE1))
    unsafe, conservative = worst(ev, ref)
    assert unsafe <= 0.05 and conservative <= 0.05, (unsafe, conservative)


# vibration-model has three intervals: 101 × 101 × 21 points (214 k per frequency) take minutes
# here, so its reference is 41 × 41 × 9 (bench_qft.py --part templates runs the full one)
@pytest.mark.parametrize("name, n, n_third", [("paper-clipped", 101, 21), ("paper-model", 101, 21),
                                              ("vibration-clipped", 101, 21), ("vibration-model", 41, 9)])
def test_preset_combined_bounds_agree_with_a_dense_template_at_every_phase(name, n, n_third):
    desc = preset(name)
    ev = evaluator_for(parse_description({"preset": name}))
    assert ev.template.report["converged"] and not ev.template.report["warnings"]
    d_ref, ref, P, P0 = dense_reference(desc, n, n_third)
    for f in range(len(ev.omegas)):
        unsafe, conservative = discrepancy_db(ev.bounds[f]["combined"], ref[f]["combined"])
        assert unsafe <= 0.05 and conservative <= 0.05, (name, f, unsafe, conservative)
    # the dense reference itself, spot-checked by direct evaluation of the specs (qft_brute) near
    # every finite edge of the exact bound: 0.05 dB inside it the brute force allows, 0.05 dB
    # outside it forbids (phases every 20°, all design frequencies)
    for f, omega in enumerate(ev.omegas):
        a_lo, a_hi = ev.bounds[f]["combined"]
        for q in range(0, ev.phase_deg.size, 20):
            for k in range(a_lo.shape[1]):
                lo, hi = a_lo[q, k], a_hi[q, k]
                if np.isnan(lo) or (hi / max(lo, 1e-300) < 10 ** (0.15 / 20)):
                    continue                        # no interval, or too narrow for a ±0.05 dB probe
                for edge, inward in ((lo, 1), (hi, -1)):
                    if not (np.isfinite(edge) and edge > 0):
                        continue
                    probes = edge * 10 ** (np.array([inward, -inward]) * 0.05 / 20)
                    ok = brute_allowed(ev.specs, omega, P[f], P0[f], ev.phase_deg[q], probes)
                    assert ok[0] and not ok[1], (name, f, ev.phase_deg[q], 20 * np.log10(edge), ok)


def test_template_report_in_the_result_and_a_warning_when_not_converged():
    r = evaluate_design({"preset": "paper-clipped", "controller": None})
    t = r["template"]
    assert t["method"] == "exact" and t["converged"] and t["tol"] == 0.01 and t["max_spacing"] == 0.25
    assert t["n_points"] == r["n_template_points"] > 25 and len(t["n_points_per_frequency"]) == 3
    assert t["max_outline_error"] <= t["tol"] and t["max_point_spacing"] <= t["max_spacing"]
    assert t["value_set"] == "exact (affine coefficients)"
    r = evaluate_design({"preset": "paper-model", "controller": None, "template": {"max_points": 100}})
    assert r["template"]["converged"] is False
    assert any("not converged" in w for w in r["template"]["warnings"])


def test_discrete_set_gives_a_union_of_box_templates():
    ev = evaluator_for(parse_description({"preset": "paper-model"}))
    assert ev.template.report["n_boxes"] == 2
    assert len(ev.template.outlines) == 2                  # one loop round each z0 box
    z0 = ev.plant.grid()["z0"]
    assert set(np.unique(z0)) == {-1.11, 1.11}
    # the two templates are 180° apart (P ∝ z0)
    for f in range(3):
        ph = [np.angle(ev.P[f][z0 == s].mean()) for s in (1.11, -1.11)]
        assert abs(abs(np.angle(np.exp(1j * (ph[0] - ph[1])))) - np.pi) < 0.2


def test_log_spacing_for_a_parameter_spanning_a_decade():
    k = UncertainParameter.interval("k", 1, 10, 5)
    assert k.spacing == "log"
    np.testing.assert_allclose(k.values, np.logspace(0, 1, 5))
    a = UncertainParameter.interval("a", 1, 5, 5)
    assert a.spacing == "linear"
    assert UncertainParameter.interval("a", 1, 5, 5, spacing="log").spacing == "log"
    with pytest.raises(ValueError, match=r"params.a.spacing"):
        UncertainParameter.interval("a", -1, 5, 5, spacing="log")
    with pytest.raises(ValueError, match=r"params.k.bogus"):
        parse_description({**TYPE1, "params": {**TYPE1["params"], "k": {"interval": [1, 10], "bogus": 1}}})
    with pytest.raises(ValueError, match=r"template.tol"):
        parse_description({**TYPE1, "template": {"tol": -1}})
    with pytest.raises(ValueError, match=r"template.method"):
        parse_description({**TYPE1, "template": "sampled"})


def test_fold_inside_the_box_is_found_and_the_bound_agrees_with_brute_force():
    # P = 1/((s+a)(s+b)), a, b in [1, 3]: symmetric in a and b, so the map folds along a = b and
    # the diagonal's image 1/(s+a)² is part of the template's boundary (not a box edge)
    desc = {"plant": {"num": [1], "den": [1, "a + b", "a*b"]},
            "params": {"a": {"interval": [1, 3]}, "b": {"interval": [1, 3]}},
            "frequencies_hz": [0.3], "specs": [{"type": "stability", "weight": 1.2, "name": "W1"}]}
    ev = evaluator_for(parse_description(desc))
    assert ev.template.report["faces_with_folds"] == 1
    _, ref, _, _ = dense_reference(desc)
    unsafe, conservative = worst(ev, ref)
    assert unsafe <= 0.05 and conservative <= 0.05, (unsafe, conservative)


def test_grid_method_keeps_the_cartesian_grid():
    r = evaluate_design({"preset": "paper-clipped", "template": "grid", "controller": None})
    assert r["n_template_points"] == 25 and r["template"]["method"] == "grid"


def test_robust_stability_over_the_whole_box_by_zero_exclusion():
    # P = k/(s+a)², k in [0.5, 4], a in [1, 2], G = 1: 1 + L = ((s+a)² + k)/(s+a)², stable for
    # every k, a > 0; with G = −1 the plants with k > a² are unstable — a box vertex (k = 4,
    # a = 1) is, and so is the zero exclusion (the value set contains 0 at ω = 0)
    base = {"plant": {"num": ["k"], "den": [1, "2*a", "a*a"]},
            "params": {"k": {"interval": [0.5, 4]}, "a": {"interval": [1, 2]}},
            "frequencies_hz": [0.1], "specs": [{"type": "stability", "weight": 3}]}
    r = evaluate_design({**base, "controller": {"gain": 1}})
    assert r["stability"]["robust"] and r["stability"]["zero_exclusion"]["ok"]
    r = evaluate_design({**base, "controller": {"gain": -1}})
    assert not r["stability"]["robust"] and not r["stability"]["zero_exclusion"]["ok"]
    assert r["stability"]["zero_exclusion"]["omega_hz"] == 0.0


# three interval parameters: most of the box's 12 edges map inside the template
THREE = {"plant": {"num": ["k"], "den": [1, "c", "w"]},
         "params": {"k": {"interval": [1, 2]}, "c": {"interval": [0.2, 0.6]}, "w": {"interval": [1, 4]}},
         "frequencies_hz": [0.1, 0.3, 0.6]}
ONE_OF_EACH = [{"type": "stability", "weight": 1.3}, {"type": "sensitivity", "weight": 2.0},
               {"type": "input_disturbance", "weight": 0.8}, {"type": "control_effort", "weight": 3.0},
               {"type": "noise", "weight": 1.2}, {"type": "tracking", "lower": 0.3, "upper": 1.5},
               {"type": "relative_disturbance", "weight": 0.5}, {"type": "input_effort", "weight": 1.25}]


@pytest.mark.parametrize("spec", ONE_OF_EACH, ids=[s["type"] for s in ONE_OF_EACH])
def test_points_inside_the_template_do_not_change_any_spec_type_bound(spec):
    # the bounds from the outline (edge points inside another face's outline dropped, the
    # critical region cut as the union of the faces') equal those from every edge point
    assert {s["type"] for s in ONE_OF_EACH} == set(SPEC_TYPES)
    ev = evaluator_for(parse_description({**THREE, "specs": [spec]}))
    T = ev.template
    kept = [T.bound_points(f, s).size for f, s in enumerate(ev.subsets)]
    assert all(k < 0.8 * s.size for k, s in zip(kept, ev.subsets, strict=True)), kept
    full = compute_bounds(ev.specs, ev.omegas, ev.P, ev.P0, ev.phase_deg, template=T, subsets=ev.subsets,
                          outline_only=False)
    for f in range(len(ev.omegas)):
        assert discrepancy_db(ev.bounds[f]["combined"], full[f]["combined"]) == (0.0, 0.0), (spec, f)


def test_preset_with_three_intervals_bounds_from_the_outline_equal_those_from_every_point():
    ev = evaluator_for(parse_description({"preset": "vibration-model"}))
    full = compute_bounds(ev.specs, ev.omegas, ev.P, ev.P0, ev.phase_deg, template=ev.template,
                          subsets=ev.subsets, outline_only=False)
    for f in range(len(ev.omegas)):
        assert ev.template.bound_points(f, ev.subsets[f]).size < 0.6 * ev.subsets[f].size
        for got, exp in zip([ev.bounds[f]["combined"]] + ev.bounds[f]["specs"],
                            [full[f]["combined"]] + full[f]["specs"], strict=True):
            assert discrepancy_db(got, exp) == (0.0, 0.0)
