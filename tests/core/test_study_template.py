"""The random axis "the template of design D" (vertices + interior points of a QFT design's
uncertain plant, mapped onto the simulation), and a case's full-signal re-run (its indices equal
the reduced kernel's)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rt_engine.core.channels import N_CHANNELS
from rt_engine.core.study import CaseRunner, StudyError, parse_study, resolve_case, template_values
from rt_engine.core.study.run import RESULT_INDEX_KEYS, indices_agree
from rt_engine.core.study.table import table_header

TPL = {"description": {"preset": "paper-clipped"}}
SPEC = {"base": {"record": "elcentro", "duration": 2.0},
        "grid": [{"param": "controller", "values": ["clipped-qft", "passive-on"]}],
        "random": {"samples": 3, "seed": 11, "nominal": True, "template": TPL}}


def test_template_of_the_paper_clipped_design_is_its_box():
    s = parse_study(SPEC)
    t = s.template
    assert [(p["name"], p["to"]) for p in t["params"]] == [("c11", "structure.c1"), ("k11", "structure.k1")]
    assert t["params"][0]["interval"] == pytest.approx([41.36 * 0.95, 41.36 * 1.05])
    assert t["params"][1]["nominal"] == 56720.0
    # nominal + 4 vertices + 3 interior, per controller
    assert s.n_samples == 8 and s.n_cases == 16
    q = [template_values(s, j) for j in range(s.n_samples)]
    assert q[0] == [41.36, 56720.0]                                    # the nominal plant
    lo_hi = [p["interval"] for p in t["params"]]
    assert q[1:5] == [list(v) for v in itertools.product(*lo_hi)]      # every vertex, once, in order
    for v in q[5:]:                                                    # interior points inside the box
        assert all(lo < x < hi for x, (lo, hi) in zip(v, lo_hi, strict=True))
    assert len({tuple(v) for v in q}) == 8


def test_template_values_map_onto_the_building_as_factors():
    s = parse_study(SPEC)
    c0 = resolve_case(s, 0)
    assert c0.params["structure"]["c1"] == 1.0 and c0.params["structure"]["k1"] == 1.0
    c = resolve_case(s, 2)                          # vertex (c11 lo, k11 hi)
    assert c.params["structure"]["c1"] == pytest.approx(0.95)
    assert c.params["structure"]["k1"] == pytest.approx(1.05)
    assert c.varied["template.c11"] == pytest.approx(41.36 * 0.95)
    assert c.params["damper"] == c0.params["damper"]                   # nothing else moved
    # common random numbers: the passive-on group sees the same plants
    assert resolve_case(s, 8 + 2).params["structure"] == c.params["structure"]


def test_same_spec_same_cases_bit_for_bit_and_the_stored_form_rebuilds_them():
    a = [resolve_case(SPEC, i) for i in range(16)]
    b = [resolve_case(parse_study(dict(SPEC)), i) for i in range(16)]
    stored = parse_study(parse_study(SPEC).to_dict())       # what the backend keeps (resolved params)
    c = [resolve_case(stored, i) for i in range(16)]
    assert a == b == c
    assert "template" in stored.to_dict()["random"] and "params" in stored.to_dict()["random"]["template"]
    other = {**SPEC, "random": {**SPEC["random"], "seed": 12}}
    assert resolve_case(other, 6) != a[6]
    assert resolve_case(other, 2) == a[2]          # vertices do not depend on the seed


def test_template_beside_random_params_and_in_the_table():
    spec = {**SPEC, "random": {**SPEC["random"], "params": [{"param": "damper.alpha_a", "dist": "normal",
                                                             "pct": 5}]}}
    s = parse_study(spec)
    assert s.n_cases == 16
    c = resolve_case(s, 2)                          # vertex (c11 lo, k11 hi), alpha_a perturbed too
    assert c.params["damper"]["alpha_a"] != 33.27 and c.params["structure"]["k1"] == pytest.approx(1.05)
    head = table_header(s)
    assert head[5:11] == ["controller", "template.c11", "structure.c1", "template.k11", "structure.k1",
                          "damper.alpha_a"]


def test_explicit_map_samples_a_parameter_the_default_leaves_to_the_model():
    spec = {"base": {}, "random": {"samples": 1, "template": {
        "description": {"preset": "paper-model"}, "map": {"a2": "damper.k0a"}}}}
    s = parse_study(spec)
    assert [p["name"] for p in s.template["params"]] == ["a2"] and s.n_samples == 3
    nom = s.template["params"][0]["nominal"]
    c = resolve_case(s, 1)                                           # the upper vertex of a2
    assert c.params["damper"]["k0a"] == pytest.approx(1137.57 * 8355.07 / nom)


@pytest.mark.parametrize("template, field", [
    ({"description": {"preset": "paper-model"}}, "random.template:"),
    ({"description": {"preset": "paper-clipped"}, "map": {"zz": "damper.eta"}}, "random.template.map.zz"),
    ({"description": {"plant": {"num": ["1"], "den": ["1", "q"]}, "params": {"q": {"interval": [1, 2]}},
                      "frequencies_hz": [1], "specs": []}}, "random.template.map.q"),
    ({"description": {"preset": "paper-clipped"}, "map": {"c11": "law.sc"}}, "random.template.map.c11"),
    ({"params": [{"name": "k", "to": "law.sc", "nominal": 1, "interval": [1, 2]}]},
     r"random.template.params\[0\].to"),
    ({"description": {"preset": "nope"}}, "random.template.description.preset"),
    ({"design_id": 3}, "random.template.design_id"),
    ({"params": [{"name": "k", "to": "structure.k1", "nominal": 0, "interval": [1, 2]}]},
     r"random.template.params\[0\].nominal"),
    ({"params": [{"name": "k", "to": "structure.k1", "nominal": 1, "interval": [2, 1]}]},
     r"random.template.params\[0\].interval"),
    ({"description": {"preset": "paper-clipped"}, "extra": 1}, "random.template: unknown"),
], ids=["nothing-mapped", "map-unknown", "unmapped", "bad-target", "bad-resolved-target", "bad-preset",
        "id-in-core", "zero-nominal", "reversed", "unknown-field"])
def test_bad_template_names_the_field(template, field):
    with pytest.raises(StudyError, match=rf"^{field}"):
        parse_study({"base": {}, "random": {"samples": 2, "template": template}})


def test_template_and_random_param_on_the_same_field_is_refused():
    with pytest.raises(StudyError, match=r"^random.params\[0\].param: 'structure.k1' appears twice"):
        parse_study({"base": {}, "random": {"samples": 2, "template": TPL, "params": [
            {"param": "structure.k1", "dist": "uniform", "pct": 1}]}})


def test_without_a_template_samples_are_still_at_least_one():
    with pytest.raises(StudyError, match=r"^random.samples"):
        parse_study({"base": {}, "random": {"samples": 0, "params": [
            {"param": "structure.k1", "dist": "uniform", "pct": 1}]}})


@pytest.mark.parametrize("index", [0, 3, 6, 10])
def test_full_signals_of_a_case_give_its_stored_indices(index):
    cr = CaseRunner(SPEC)
    res = cr.run(index)
    assert res["status"] == "ok"
    rows, ind = CaseRunner(SPEC).signals(index)            # a fresh runner: nothing shared but the spec
    assert rows.shape == (4001, N_CHANNELS) and np.isfinite(rows).all()
    ok, worst = indices_agree(ind, res["indices"])
    assert ok, (worst, ind, res["indices"])
    assert worst < 1e-12
    for k in ("J1", "J3", "J5", "stroke_m", "force_n", "voltage_max", "tracking_delay_ms"):
        assert ind[k] == res["indices"][k]                  # maxima and the delay: bit for bit
    assert set(ind) == set(RESULT_INDEX_KEYS)


def test_indices_agree_sees_a_difference():
    a = {k: 1.0 for k in RESULT_INDEX_KEYS}
    assert indices_agree(a, dict(a)) == (True, 0.0)
    assert not indices_agree(a, {**a, "J2": 1.0 + 1e-6})[0]
    assert not indices_agree(a, {**a, "J2": None})[0]
