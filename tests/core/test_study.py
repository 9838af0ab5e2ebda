"""Studies in the core: spec checks naming the field, deterministic cases, the reduced kernel
against the full-signal path, failed/tripped cases, the summary; and the core changes studies
needed (building perturbations, the vectorised RK4 step limit)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rt_engine.core.channels import N_CHANNELS
from rt_engine.core.hybrid import Stepper
from rt_engine.core.indices import compute_indices
from rt_engine.core.model.building import C_PRINTED, K_PRINTED, Building, StructureParams
from rt_engine.core.model.ground_motion import load_record
from rt_engine.core.params import SimulationParams, _rk4_amp, linear_eigenvalues, rk4_step_limit
from rt_engine.core.safety import envelope_peaks
from rt_engine.core.simulate import simulate
from rt_engine.core.study import (
    CaseRunner,
    StudyError,
    check_study,
    parse_study,
    resolve_case,
    sample_deltas,
    summarise,
)
from rt_engine.core.study.kernel import run_reduced

BASE = {"record": "elcentro", "duration": 3.0}
SPEC = {"base": BASE,
        "grid": [{"param": "controller", "values": ["passive-on", "model-qft"]},
                 {"param": "scale", "values": [0.2, 0.4]}],
        "random": {"samples": 4, "seed": 5, "params": [
            {"param": "damper.alpha_a", "dist": "uniform", "pct": 20},
            {"param": "structure.k2", "dist": "normal", "pct": 5}]}}


@pytest.mark.parametrize("spec, field", [
    ({"grid": []}, "base"),
    ({"base": {}, "grid": [{"param": "law.nope", "values": [1]}]}, "grid[0].param"),
    ({"base": {}, "grid": [{"param": "scale", "values": []}]}, "grid[0].values"),
    ({"base": {}, "grid": [{"param": "controller", "values": ["pid"]}]}, "grid[0].values[0]"),
    ({"base": {}, "random": {"samples": 0, "params": []}}, "random.samples"),
    ({"base": {}, "random": {"samples": 2, "params": [{"param": "damper.eta", "dist": "beta", "pct": 1}]}},
     "random.params[0].dist"),
    ({"base": {}, "random": {"samples": 2, "params": [{"param": "dt", "dist": "normal", "pct": 1}]}},
     "random.params[0].param"),
    ({"base": {"rig": "shake-table"}}, "base.rig"),
    ({"base": {}, "thresholds": {"J7": 1}}, "thresholds.J7"),
    ({"base": {}, "random": {"samples": 20000, "params": [{"param": "damper.eta", "dist": "normal",
                                                            "pct": 1}]},
      "grid": [{"param": "scale", "values": [0.1, 0.2]}]}, "study"),
], ids=["no-base", "grid-param", "no-values", "controller", "samples", "dist", "random-param", "rig",
        "threshold", "size-cap"])
def test_bad_spec_names_the_field(spec, field):
    with pytest.raises(StudyError, match=rf"^{field.replace('[', '.').replace(']', '.')}"):
        parse_study(spec)


@pytest.mark.parametrize("spec, field", [
    ({"base": {"scale": 0}}, "base.scale"),
    ({"base": {"dt": 2e-3}}, "base.dt"),
    ({"base": {"record": "nowhere"}}, "base.record"),
    ({"base": {}, "grid": [{"param": "dt", "values": [5e-4, 1e-3]}]}, r"grid\[0\].values\[1\]: dt"),
    ({"base": {}, "grid": [{"param": "record", "values": ["nowhere"]}]}, r"grid\[0\].values\[0\]"),
], ids=["scale", "dt", "record", "grid-dt", "grid-record"])
def test_check_study_refuses_what_the_core_refuses(spec, field):
    with pytest.raises(StudyError, match=rf"^{field}"):
        check_study(spec)


def test_cases_are_the_grid_product_times_samples_deterministically():
    s = parse_study(SPEC)
    assert s.n_groups == 4 and s.n_samples == 4 and s.n_cases == 16
    a = [resolve_case(SPEC, i) for i in range(s.n_cases)]
    b = [resolve_case(parse_study(dict(SPEC)), i) for i in range(s.n_cases)]
    assert a == b                                                  # same spec -> same cases, bit for bit
    assert [c.varied["controller"] for c in a[::4]] == ["passive-on", "passive-on", "model-qft", "model-qft"]
    assert [c.params["scale"] for c in a[::4]] == [0.2, 0.4, 0.2, 0.4]   # last axis fastest
    # common random numbers: sample j is the same plant in every group
    for j in range(4):
        plants = {(c.params["damper"]["alpha_a"], c.params["structure"]["k2"]) for c in a[j::4]}
        assert len(plants) == 1
    assert len({c.params["damper"]["alpha_a"] for c in a[:4]}) == 4
    d = sample_deltas(s, 1)
    assert a[1].params["damper"]["alpha_a"] == 33.27 * (1 + d[0]) and abs(d[0]) <= 0.2
    other = parse_study({**SPEC, "random": {**SPEC["random"], "seed": 6}})
    assert sample_deltas(other, 1) != d


def test_nominal_sample_and_controller_tf_dropped_for_baselines():
    spec = {"base": {**BASE, "controller_tf": {"gain": 2.0, "zeros": [], "poles": [[-10.0, 0.0]]},
                     "controller": "clipped-qft"},
            "grid": [{"param": "controller", "values": ["clipped-qft", "passive-off"]}],
            "random": {"samples": 2, "nominal": True,
                       "params": [{"param": "actuator.tau_t", "dist": "uniform", "pct": 10}]}}
    cases = [resolve_case(spec, i) for i in range(6)]
    assert cases[0].params["actuator"]["tau_t"] == 0.0048 and cases[1].params["actuator"]["tau_t"] != 0.0048
    assert cases[0].params["controller_tf"]["gain"] == 2.0 and cases[3].params["controller_tf"] is None


@pytest.mark.parametrize("controller", ["uncontrolled", "passive-on", "clipped-qft", "model-qft"])
def test_reduced_run_matches_the_full_signals(controller):
    p = SimulationParams(controller=controller, realism={"loadcell_noise_n": 2.0, "extra_delay_steps": 2})
    ag = load_record("lomaprieta", 0.4).resample(p.dt, 4.0)
    st = Stepper(p, ag)
    sig = np.empty((ag.size, N_CHANNELS))
    sig[0] = st.initial_row
    st.run(sig[1:])
    red = run_reduced(p, ag)
    assert red.bad_step is None and red.rows == ag.size
    np.testing.assert_array_equal(red.xpd, sig[:, 11])              # the same trajectory, bit for bit
    np.testing.assert_array_equal(red.xpm, sig[:, 13])
    from rt_engine.core.study.run import indices_of

    ref = (1.7, 0.6)
    got = indices_of(red, ref, p)
    want = {**compute_indices(sig, {"uncontrolled_peak_acc": 1.7, "uncontrolled_rms_acc": 0.6}, p),
            **envelope_peaks(sig)}
    for k in ("J1", "J3", "J4", "J5", "stroke_m", "force_n", "velocity_mps", "voltage_max", "drift_m",
              "tracking_peak_pct", "tracking_delay_ms"):
        assert got[k] == want[k], k                                  # maxima and the delay: exact
    for k in ("J2", "J6", "tracking_rms_pct"):   # sums: they differ by the summation order only
        assert got[k] == (None if want[k] is None else pytest.approx(want[k], rel=1e-12, abs=0)), k


def test_case_runner_agrees_with_simulate_on_a_perturbed_building():
    spec = {"base": {"record": "northridge", "duration": 6.0, "controller": "clipped-qft"},
            "random": {"samples": 2, "seed": 3,
                       "params": [{"param": "structure.m1", "dist": "uniform", "pct": 10},
                                  {"param": "damper.eta", "dist": "uniform", "pct": 20}]}}
    r = CaseRunner(spec).run(1)
    case = resolve_case(spec, 1)
    p = SimulationParams.from_dict(case.params)
    assert p.structure.m1 != 20253.0 and r["status"] == "ok"
    res = simulate(load_record("northridge", 0.4), p, duration=6.0)
    assert r["indices"]["J1"] == res.indices["J1"]                  # J1 against the same building's reference
    assert r["indices"]["J5"] == res.indices["J5"]                  # W from the perturbed masses
    nominal = simulate(load_record("northridge", 0.4), p.replace(structure=StructureParams()), duration=6.0)
    assert nominal.reference["uncontrolled_peak_acc"] != res.reference["uncontrolled_peak_acc"]


def test_diverging_refused_and_tripped_cases_are_results_not_exceptions():
    spec = {"base": {**BASE, "controller": "passive-on"},
            "grid": [{"param": "damper.A", "values": [10246.0, 1e12]}, {"param": "actuator.tau_t",
                                                                       "values": [0.0048, 1e-6]}],
            "envelope_limits": {"stroke_m": 0.0005}}
    out = [CaseRunner(spec).run(i) for i in range(4)]
    assert out[0]["status"] == "tripped" and "stroke" in out[0]["reason"] and out[0]["indices"]["J1"] > 0
    assert out[1]["status"] == "failed" and out[1]["reason"].startswith("ParamsError: dt")   # refused
    assert out[2]["status"] == "failed" and out[2]["reason"].startswith("diverged"), out[2]["reason"]
    assert all(r["index"] == i for i, r in enumerate(out))


def test_summary_statistics_and_fractions():
    spec = {"base": {}, "grid": [{"param": "controller", "values": ["passive-on", "model-qft"]}],
            "random": {"samples": 4, "params": [{"param": "damper.eta", "dist": "uniform", "pct": 1}]},
            "thresholds": {"J3": 2.0}}
    j1 = [0.5, 0.9, 1.1, None]
    res = [{"group": 0, "index": i, "status": "failed" if v is None else "ok",
            "indices": {} if v is None else {"J1": v, "J2": 0.4, "J3": 1.0 + i}} for i, v in enumerate(j1)]
    res.append({"group": 1, "index": 4, "status": "tripped", "indices": {"J1": 2.0, "J3": 5.0}})
    s = summarise(spec, res)
    g0, g1 = s["groups"]
    assert g0["values"] == {"controller": "passive-on"} and g0["n"] == 4 and g1["n"] == 1
    st = g0["stats"]["J1"]
    assert st["n"] == 3 and st["mean"] == pytest.approx(2.5 / 3) and st["min"] == 0.5 and st["max"] == 1.1
    assert st["p50"] == 0.9 and st["std"] == pytest.approx(np.std([0.5, 0.9, 1.1]))
    assert g0["counts"] == {"J1<1": 2, "J2<1": 3, "tripped": 0, "failed": 1, "J3<2": 1}
    assert g0["fractions"]["J1<1"] == 0.5 and g1["fractions"]["tripped"] == 1.0
    assert s["overall"]["n"] == 5 and s["stored"] == 5 and s["cases"] == 8


def test_nominal_structure_is_the_paper_building_exactly():
    b = Building.paper(1000.0, StructureParams())
    np.testing.assert_array_equal(b.K, K_PRINTED * 1000.0)
    np.testing.assert_array_equal(b.C, C_PRINTED)
    s = StructureParams(k2=1.1, c3=0.5, m1=1.0e4)
    p = Building.paper(1000.0, s)
    dK = p.K - K_PRINTED * 1000.0
    np.testing.assert_allclose(dK, 0.1 * 5661e3 * np.array([[1, -1, 0], [-1, 1, 0], [0, 0, 0]]), rtol=1e-12)
    dC = p.C - C_PRINTED
    np.testing.assert_allclose(dC, -0.5 * 2070 * np.array([[0, 0, 0], [0, 1, -1], [0, -1, 1]]), atol=1e-9)
    assert p.M[0, 0] == 1.0e4 and p.weight == pytest.approx((1e4 + 2 * 20253) * 9.80665)
    with pytest.raises(ValueError, match="structure.k1"):
        StructureParams(k1=0.0)
    assert SimulationParams.from_dict(SimulationParams(structure=s).to_dict()).structure == s


def _old_step_limit(eigenvalues) -> float:
    """rk4_step_limit as it was before it was vectorised (the scalar scan), for comparison."""
    limit = math.inf
    for lam in np.asarray(eigenvalues, complex):
        if abs(lam) == 0 or lam.real >= 0:
            continue
        grid = np.linspace(1e-3, 3.0, 3000) / abs(lam)
        bad = [h for h in grid if _rk4_amp(h * lam) > 1.0 + 1e-12]
        if not bad:
            continue
        hi = bad[0]
        lo = grid[max(0, np.searchsorted(grid, hi) - 1)]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _rk4_amp(mid * lam) <= 1.0 + 1e-12 else (lo, mid)
        limit = min(limit, lo)
    return limit


def test_vectorised_step_limit_is_the_scalar_scan_exactly():
    from rt_engine.core.model.actuator import ActuatorParams
    from rt_engine.core.model.damper import BoucWenParams

    rng = np.random.default_rng(1)
    sets = [linear_eigenvalues(Building.paper(), ActuatorParams(), BoucWenParams())]
    for _ in range(8):
        a = ActuatorParams(**{k: v * (1 + 0.3 * rng.uniform(-1, 1))
                              for k, v in ActuatorParams().to_dict().items()})
        sets.append(linear_eigenvalues(Building.paper(1000 * (1 + 0.2 * rng.uniform(-1, 1))), a,
                                       BoucWenParams(eta=57 * (1 + 0.5 * rng.uniform(-1, 1)))))
    sets.append(rng.uniform(-5000, -1, 20) + 1j * rng.uniform(-3000, 3000, 20))
    for e in sets:
        assert rk4_step_limit(e) == _old_step_limit(e)
