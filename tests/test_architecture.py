"""The pure physics/control core imports no web, DB, clock, socket or plotting modules.

Checked statically on the source (every import statement of every module in the pure part), so
a new module or a new import can't slip through.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PURE = ["rt_engine/model", "rt_engine/control", "rt_engine/qft", "rt_engine/hybrid.py",
        "rt_engine/simulate.py", "rt_engine/indices.py", "rt_engine/params.py", "rt_engine/channels.py"]
# Top-level modules the pure core may import (besides itself and the standard library's
# side-effect-free parts listed below).
ALLOWED_THIRD_PARTY = {"numpy", "scipy", "control", "numba"}
ALLOWED_STDLIB = {"__future__", "dataclasses", "math", "cmath", "typing", "functools", "itertools",
                  "collections", "enum", "copy", "warnings", "numbers", "abc", "re", "json",
                  "importlib", "operator", "types", "hashlib", "textwrap", "string", "bisect",
                  "ast"}  # ast: the QFT plant parser evaluates coefficient expressions safely
FORBIDDEN = {"time", "socket", "fastapi", "starlette", "sqlalchemy", "alembic", "httpx", "requests",
             "websockets", "uvicorn", "plotly", "threading", "asyncio", "subprocess", "psycopg"}
# The only module allowed to touch files: the ground-motion loader's thin load_record wrapper.
IO_ALLOWED = {"rt_engine/model/ground_motion.py"}


def _pure_files() -> list[Path]:
    files: list[Path] = []
    for entry in PURE:
        p = ROOT / entry
        if p.is_dir():
            files += sorted(p.rglob("*.py"))
        elif p.exists():
            files.append(p)
    # the QFT CLI is an I/O shell around the pure toolbox, not part of it
    return [f for f in files if f.name != "cli.py"]


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_pure_core_exists():
    assert len(_pure_files()) >= 5, "the pure core should have been found"


@pytest.mark.parametrize("path", _pure_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_pure_module_imports(path: Path):
    rel = str(path.relative_to(ROOT))
    bad = set()
    for name in _imports(path):
        if name in {"rt_engine"}:
            continue
        if name in FORBIDDEN:
            bad.add(name)
        elif name not in ALLOWED_THIRD_PARTY and name not in ALLOWED_STDLIB:
            bad.add(name)
    if rel in IO_ALLOWED:
        bad -= {"pathlib", "io", "os"}
    assert not bad, f"{rel} imports {sorted(bad)} — the pure core must stay free of I/O, web, DB and clocks"


@pytest.mark.parametrize("path", _pure_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_pure_module_does_not_import_impure_rt_engine_parts(path: Path):
    tree = ast.parse(path.read_text())
    impure = ("rt_engine.rigs", "rt_engine.engine", "rt_engine.safety", "rt_engine.telemetry",
              "rt_engine.engine_client", "rt_engine.cli_simulate", "rt_engine.engine_cli")
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(impure):
            pytest.fail(f"{path.name} imports {node.module}")
        if isinstance(node, ast.Import):
            for a in node.names:
                assert not a.name.startswith(impure), f"{path.name} imports {a.name}"
