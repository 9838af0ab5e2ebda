"""Designs: evaluate without storing, save, read back, run one; bad descriptions are 422."""

from __future__ import annotations

import pytest
from bt_utils import queue, sqlite_db

from rt_engine.core.control import paper


@pytest.fixture(scope="module")
def preset_result():
    from rt_engine.core.qft import evaluate_design

    return evaluate_design({"preset": "paper-clipped"})


@pytest.fixture
def db(tmp_path):
    """SQLite only here: this module tests the API, not the data layer (which runs on both)."""
    yield from sqlite_db(tmp_path)


def test_evaluate_does_not_store(client, operator, preset_result):
    r = client.post("/api/v1/designs/evaluate", headers=operator,
                    json={"description": {"preset": "paper-clipped"}})
    assert r.status_code == 200, r.text
    assert r.json()["frequencies_hz"] == preset_result["frequencies_hz"]
    assert r.json()["controller"]["gain"] == pytest.approx(paper.EQ39_GAIN)
    assert client.get("/api/v1/designs", headers=operator).json()["count"] == 0


def test_save_read_and_run_a_design(client, operator, viewer):
    r = client.post("/api/v1/designs", headers=operator,
                    json={"name": "eq39", "description": {"preset": "paper-clipped"}})
    assert r.status_code == 201, r.text
    d = r.json()
    assert d["controller_tf"]["gain"] == pytest.approx(paper.EQ39_GAIN)
    assert sorted(z[0] for z in d["controller_tf"]["zeros"]) == pytest.approx(sorted(paper.EQ39_ZEROS))
    got = client.get(f"/api/v1/designs/{d['id']}", headers=viewer).json()
    assert got["result"]["bounds"] == d["result"]["bounds"]
    rid = queue(client, operator, design_id=d["id"])[0]
    spec = client.get(f"/api/v1/runs/{rid}", headers=operator).json()["spec"]
    assert spec["design_id"] == d["id"] and spec["controller_tf"] == d["controller_tf"]


def test_bad_description_is_422(client, operator):
    r = client.post("/api/v1/designs/evaluate", headers=operator, json={"description": {"warp": 9}})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "description"]
    assert "warp" in r.json()["detail"]
    r = client.post("/api/v1/designs", headers=operator, json={"description": {}})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "name"]


def test_unknown_design_404(client, viewer):
    assert client.get("/api/v1/designs/424242", headers=viewer).status_code == 404


# a problem the loop shaper has to work on (tests/qft/test_autoshape_cli.py): about 2 s of search
# here without a clock, however small its time limit
FEEDBACK_NEEDED = {
    "name": "needs-feedback", "plant": {"num": ["k"], "den": [1, "a", 0]},
    "params": {"k": {"interval": [1, 10], "n": 4}, "a": {"interval": [1, 5], "n": 4}},
    "frequencies_hz": [0.02, 0.1, 0.5, 2],
    "specs": [{"type": "stability", "weight": 1.3},
              {"type": "sensitivity", "weight": {"table": [[0.01, 0.05], [0.1, 0.5], [1, 1.3]]}}],
    "controller": {"gain": 1, "zeros": [-1], "poles": [-10]},
}


@pytest.mark.parametrize("path", ["/api/v1/designs/evaluate", "/api/v1/designs"])
def test_time_limit_is_honoured_for_web_requests(client, operator, path):
    """The backend hands the toolbox the monotonic clock: ``auto.time_limit_s`` stops the search
    (the pure core without a clock only has maxiter, measured 3.4 s for a 0.5 s limit)."""
    import time

    from rt_engine.core.qft import evaluate_design

    desc = {**FEEDBACK_NEEDED, "auto": {"time_limit_s": 0.3, "seed": 1}}
    evaluate_design(desc)                      # warm the evaluator cache and the kernels
    t0 = time.monotonic()
    baseline = evaluate_design(desc)           # no clock: as the routes did before
    t_without = time.monotonic() - t0
    assert baseline["auto"]["elapsed_s"] is None
    t0 = time.monotonic()
    name = {"name": "timed"} if path.endswith("designs") else {}
    r = client.post(path, headers=operator, json={**name, "description": desc})
    t_request = time.monotonic() - t0
    assert r.status_code in (200, 201), r.text
    auto = (r.json()["result"] if path.endswith("designs") else r.json())["auto"]
    assert auto["elapsed_s"] is not None and auto["elapsed_s"] < 0.3 + 1.0    # the search was timed ...
    assert auto["evaluations"] < baseline["auto"]["evaluations"]              # ... and stopped early
    assert t_request < t_without, (t_request, t_without)


@pytest.mark.parametrize("opts, loc", [
    ({"auto": {"maxiter": 1001}}, ["body", "description", "auto", "maxiter"]),
    ({"auto": {"popsize": 51}}, ["body", "description", "auto", "popsize"]),
    ({"auto": {"time_limit_s": 31}}, ["body", "description", "auto", "time_limit_s"]),
    ({"auto_prefilter": {"maxiter": 5000}}, ["body", "description", "auto_prefilter", "maxiter"]),
    ({"auto_prefilter": {"time_limit_s": 600}}, ["body", "description", "auto_prefilter", "time_limit_s"]),
])
def test_search_options_beyond_the_caps_are_422_naming_the_field(client, operator, opts, loc):
    for path, extra in (("/api/v1/designs/evaluate", {}), ("/api/v1/designs", {"name": "big"})):
        desc = {"preset": "paper-clipped", **opts}
        r = client.post(path, headers=operator, json={**extra, "description": desc})
        assert r.status_code == 422, r.text
        assert r.json()["errors"][0]["loc"] == loc and "at most" in r.json()["detail"]
    assert client.get("/api/v1/designs", headers=operator).json()["count"] == 0


def test_search_options_at_the_caps_are_the_toolbox_s(client, operator):
    r = client.post("/api/v1/designs/evaluate", headers=operator, json={"description": {
        "preset": "paper-clipped", "auto": {"maxiter": 1000, "popsize": 50, "time_limit_s": 0.2}}})
    assert r.status_code == 200, r.text
    r = client.post("/api/v1/designs/evaluate", headers=operator, json={"description": {
        "preset": "paper-clipped", "auto": {"popsize": 2}}})       # below the toolbox's own minimum
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "description"]


def test_toolbox_calls_take_turns_in_the_thread_pool(client, operator, monkeypatch):
    """The toolbox's evaluator cache is a process-wide dict the core does not lock: the backend
    never has two evaluations in it at once, however many requests arrive together."""
    import threading
    import time

    import rt_engine.core.qft as qft

    real = qft.evaluate_design
    inside, most = [0], [0]
    guard = threading.Lock()

    def spy(desc, clock=None, **kw):
        with guard:
            inside[0] += 1
            most[0] = max(most[0], inside[0])
        try:
            time.sleep(0.05)                  # hold it long enough for the others to arrive
            return real(desc, clock=clock, **kw)
        finally:
            with guard:
                inside[0] -= 1

    monkeypatch.setattr(qft, "evaluate_design", spy)
    codes = []

    def post(k):
        r = client.post("/api/v1/designs/evaluate", headers=operator,
                        json={"description": {"preset": "paper-clipped", "phase_step_deg": 5 + k}})
        codes.append(r.status_code)

    threads = [threading.Thread(target=post, args=(k,)) for k in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert codes == [200] * 6 and most[0] == 1


def test_a_g_zero_design_saves_as_what_it_is(client, operator):
    # the paper's specs are met with no feedback: auto returns G = 0; saving it works, it has no
    # controller for a run, and its result says why no controller is needed
    r = client.post("/api/v1/designs", headers=operator,
                    json={"name": "no feedback", "auto": True, "description": {"preset": "paper-clipped"}})
    assert r.status_code == 201, r.text
    d = r.json()
    assert d["controller_tf"] is None and d["result"]["controller"]["gain"] == 0
    assert any("No feedback is needed" in n for n in d["result"]["notes"])
    r = client.get(f"/api/v1/designs/{d['id']}/export?format=matlab", headers=operator)
    assert r.status_code == 200 and "tf(0)" in r.text
    r = client.post("/api/v1/experiments", headers=operator,
                    json={"record": "elcentro", "controller": "clipped-qft", "duration": 1.0,
                          "design_id": d["id"]})
    assert r.status_code == 422 and "has no controller" in r.text


def test_export_routes(client, operator, viewer):
    c = {"gain": 2.0, "zeros": [-1.0], "poles": [-3.0, [-1.0, 2.0], [-1.0, -2.0]]}
    r = client.post("/api/v1/designs/export", headers=viewer, json={"controller": c, "format": "python",
                                                                     "name": "my design"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    assert 'filename="my_design.py"' in r.headers["content-disposition"]
    assert "control.TransferFunction" in r.text and "complex(-1.0, 2.0)" in r.text
    r = client.post("/api/v1/designs/export", headers=viewer, json={"controller": c, "format": "json"})
    assert r.json()["poles"][1] == [-1.0, 2.0]
    r = client.post("/api/v1/designs/export", headers=viewer, json={"controller": c, "format": "simulink"})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"][-1] == "format"
    r = client.post("/api/v1/designs/export", headers=viewer,
                    json={"controller": {"gain": 1, "zeros": [-1, -2], "poles": [-3]}})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "controller"]
    saved = client.post("/api/v1/designs", headers=operator,
                        json={"name": "eq50", "description": {"preset": "paper-model"}}).json()
    r = client.get(f"/api/v1/designs/{saved['id']}/export?format=json", headers=viewer)
    assert r.status_code == 200 and r.json()["gain"] == pytest.approx(paper.EQ50_GAIN)
    assert client.get("/api/v1/designs/424242/export", headers=viewer).status_code == 404
