"""Runs the frontend's pure-JS unit tests (ring buffer, decimation, Nichols grid, parsers) with node."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_node_unit_tests_pass():
    node = shutil.which("node") or "/usr/bin/node"
    if not Path(node).exists():
        pytest.fail("node is needed for the frontend unit tests (/usr/bin/node)")
    r = subprocess.run([node, "--test", "frontend/tests/"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "# fail 0" in r.stdout and "# pass " in r.stdout


def test_js_channel_list_matches_rt_engine():
    from rt_engine.channels import CHANNELS

    text = (ROOT / "frontend" / "js" / "channels.js").read_text()
    for c in CHANNELS:
        assert f'["{c.name}", "{c.unit}", ' in text, c.name
    assert text.count('", "') >= len(CHANNELS)
