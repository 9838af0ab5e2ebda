"""Runs the frontend's pure-JS unit tests (ring buffer, decimation, Nichols grid, parsers) with node;
checks that frontend/js/channels.js, filled from GET /api/v1/meta, holds rt_engine/core/channels.py's
list channel by channel in order; and that no JS file keeps a copy of the core's facts."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
from support.procs import ROOT

CHANNELS_JS = ROOT / "frontend" / "js" / "channels.js"


def _node() -> str:
    node = shutil.which("node") or "/usr/bin/node"
    if not Path(node).exists():
        pytest.fail("node is needed for the frontend unit tests (/usr/bin/node)")
    return node


def test_node_unit_tests_pass():
    r = subprocess.run([_node(), "--test", "frontend/tests/"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "# fail 0" in r.stdout and "# pass " in r.stdout


def js_channels(module: Path, served: list[dict]) -> dict:
    """channels.js as node evaluates it after ``setChannels(served)`` (what meta.js does with the
    meta answer): its CHANNELS and CHANNEL_INDEX, and unitOf of every channel."""
    script = ("const m = await import(process.argv[1]); m.setChannels(JSON.parse(process.argv[2]));"
              "console.log(JSON.stringify({channels: m.CHANNELS, index: m.CHANNEL_INDEX,"
              " units: m.CHANNELS.map((c) => m.unitOf(c.name))}));")
    args = [module.resolve().as_uri(), json.dumps(served)]
    r = subprocess.run([_node(), "--input-type=module", "-e", script, *args], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout)


def layout_differences(js: list[dict], py) -> list[str]:
    """Where the JS channel list differs from rt_engine's, position by position (name, unit,
    description), and in length; empty when they are the same list in the same order."""
    diffs = [f"{i}: js {j.get('name')!r} [{j.get('unit')}] != {c.name!r} [{c.unit}]"
             for i, (j, c) in enumerate(zip(js, py, strict=False))
             if (j.get("name"), j.get("unit"), j.get("description")) != (c.name, c.unit, c.description)]
    if len(js) != len(py):
        diffs.append(f"js has {len(js)} channels, rt_engine {len(py)}")
    return diffs


def _served() -> list[dict]:
    """The channels GET /api/v1/meta answers."""
    from backend.api.routes.meta import meta

    return meta()["channels"]


def test_js_channel_list_is_rt_engines_in_order():
    from rt_engine.core.channels import CHANNELS

    js = js_channels(CHANNELS_JS, _served())
    assert layout_differences(js["channels"], CHANNELS) == []
    assert js["index"] == {c.name: i for i, c in enumerate(CHANNELS)}
    assert js["units"] == [c.unit for c in CHANNELS]


def test_the_channel_comparison_fails_on_a_swapped_list():
    """The comparison above sees order: a list with x1 and x3 swapped is caught at both places;
    a dropped channel, or a changed unit, is caught too."""
    from rt_engine.core.channels import CHANNELS

    served = _served()
    i1, i3 = (i for i, c in enumerate(CHANNELS) if c.name in ("x1", "x3"))
    swapped = list(served)
    swapped[i1], swapped[i3] = served[i3], served[i1]
    js = js_channels(CHANNELS_JS, swapped)["channels"]
    assert sorted(c["name"] for c in js) == sorted(c.name for c in CHANNELS)   # the same set ...
    diffs = layout_differences(js, CHANNELS)                                    # ... in another order
    assert [d.split(":")[0] for d in diffs] == [str(i1), str(i3)], diffs
    assert "'x3'" in diffs[0] and "'x1'" in diffs[1]
    n = len(CHANNELS)
    good = js_channels(CHANNELS_JS, served)["channels"]
    assert layout_differences(good[:-1], CHANNELS) == [f"js has {n - 1} channels, rt_engine {n}"]
    good[i1] = {**good[i1], "unit": "mm"}
    assert [d.split(":")[0] for d in layout_differences(good, CHANNELS)] == [str(i1)]


def test_the_frontend_keeps_no_copy_of_the_cores_facts():
    """Channels, controllers, limit keys and the envelope check are the backend's (GET /api/v1/meta,
    POST /experiments/check, GET /rigs' effective limits): no JS file repeats them."""
    from rt_engine.core.channels import CHANNELS
    from rt_engine.core.control.laws import CONTROLLER_LABELS
    from rt_engine.core.safety import LIMIT_KEYS

    js = {p: p.read_text() for p in (ROOT / "frontend" / "js").rglob("*.js")}
    for p, text in js.items():   # (a plot may name a channel as its description does; not a list)
        assert sum(c.description in text for c in CHANNELS) <= 2, p
        for label in CONTROLLER_LABELS.values():
            assert label not in text, (p, label)
        for k in LIMIT_KEYS:
            assert k.label not in text, (p, k.key)
        for copy in ("envelopeVerdict", "hasRoute", "tighterOf", "openapi.json"):
            assert copy not in text, (p, copy)
