"""The house's walls, checked statically from the AST of every file (so a new module or a new
import can't slip through):

- the pure core (``rt_engine/core``) reaches, directly or through any other module, only the
  standard library's side-effect-free parts, numpy/scipy/control/numba and itself: never the
  engine, the rigs, ``backend``, ``qftlab``, web/DB/HTTP/socket libraries or clocks;
- nothing under ``rt_engine/`` or ``backend/`` imports ``qftlab`` (it stands above both);
- the backend reaches ``rt_engine`` only through the core.

The walk is transitive: imports inside functions count, ``from a import b`` counts ``a.b`` when
that is a module, and each first-party module is followed to its own imports.
"""

from __future__ import annotations

import ast
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIRST_PARTY = ("rt_engine", "backend", "qftlab")
CORE = "rt_engine.core"
ALLOWED_THIRD_PARTY = {"numpy", "scipy", "control", "numba"}
ALLOWED_STDLIB = {"__future__", "dataclasses", "math", "cmath", "typing", "functools", "itertools",
                  "collections", "enum", "copy", "warnings", "numbers", "abc", "re", "json",
                  "importlib", "operator", "types", "hashlib", "textwrap", "string", "bisect",
                  "ast"}  # ast: the QFT plant parser evaluates coefficient expressions safely
# The only core module allowed to touch files: the ground-motion loader's thin load_record wrapper.
IO_ALLOWED = {"rt_engine.core.model.ground_motion": {"pathlib", "io", "os"}}


def module_name(root: Path, path: Path) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def module_index(root: Path) -> dict[str, Path]:
    """Every first-party module under ``root``: dotted name -> file."""
    out = {}
    for top in FIRST_PARTY:
        for path in sorted((root / top).rglob("*.py")):
            out[module_name(root, path)] = path
    return out


def direct_imports(name: str, path: Path, index: dict[str, Path]) -> set[str]:
    """Dotted names a module imports, anywhere in it (functions included), resolved: relative
    imports made absolute, ``from pkg import mod`` giving ``pkg.mod`` when that is a module."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            for a in node.names:
                if f"{mod}.{a.name}" in index:
                    found.add(f"{mod}.{a.name}")
    return found


def _parents(name: str, index: dict[str, Path]) -> list[str]:
    """Importing ``a.b.c`` runs ``a/__init__``, ``a.b/__init__`` first."""
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts)) if ".".join(parts[:i]) in index]


def import_graph(index: dict[str, Path]) -> dict[str, set[str]]:
    """Each module's direct imports, each file parsed once (``reach`` walks this graph)."""
    return {mod: direct_imports(mod, path, index) for mod, path in index.items()}


def reach(start: str, index: dict[str, Path], graph: dict[str, set[str]] | None = None) -> dict[str, str]:
    """Every module ``start`` reaches, transitively: reached name -> the first-party module whose
    import statement reached it (for the error message)."""
    graph = import_graph(index) if graph is None else graph
    seen: dict[str, str] = {}
    todo = [start]
    done: set[str] = set()
    while todo:
        mod = todo.pop()
        if mod in done or mod not in index:
            continue
        done.add(mod)
        for imp in graph[mod]:
            for target in [*_parents(imp, index), imp]:
                seen.setdefault(target, mod)
                if target in index:
                    todo.append(target)
    return seen


def core_violations(root: Path) -> list[str]:
    """Each forbidden module the core reaches, as 'core module -> ... reached X (imported by Y)'."""
    index = module_index(root)
    graph = import_graph(index)
    bad = []
    for mod in sorted(m for m in index if m == CORE or m.startswith(CORE + ".")):
        for target, via in reach(mod, index, graph).items():
            top = target.split(".")[0]
            if top in FIRST_PARTY:
                ok = target == "rt_engine" or target == CORE or target.startswith(CORE + ".")
            else:
                ok = top in ALLOWED_THIRD_PARTY or top in ALLOWED_STDLIB or top in IO_ALLOWED.get(via, ())
            if not ok:
                bad.append(f"{mod} reaches {target} (imported by {via})")
    return bad


def upward_violations(root: Path) -> list[str]:
    """rt_engine/backend importing qftlab; backend reaching rt_engine outside the core."""
    index = module_index(root)
    bad = []
    for mod, path in index.items():
        top = mod.split(".")[0]
        if top == "qftlab":
            continue
        for imp in direct_imports(mod, path, index):
            if imp.split(".")[0] == "qftlab":
                bad.append(f"{mod} imports {imp}")
            if top == "backend" and imp.startswith("rt_engine") and imp != "rt_engine" \
                    and not (imp == CORE or imp.startswith(CORE + ".")):
                bad.append(f"{mod} imports {imp} (the backend may use only {CORE})")
    return bad


def test_core_is_found():
    index = module_index(ROOT)
    core = [m for m in index if m.startswith(CORE + ".")]
    assert len(core) >= 20, core
    for must in ("hybrid", "simulate", "indices", "params", "channels", "safety", "spec", "telemetry",
                 "qft.bounds", "model.damper", "control.laws"):
        assert f"{CORE}.{must}" in index, must


def test_core_reaches_nothing_impure():
    bad = core_violations(ROOT)
    assert not bad, "the pure core must stay free of I/O, web, DB, clocks and the engine:\n" + "\n".join(bad)


def test_nothing_below_imports_qftlab_and_backend_uses_only_the_core():
    bad = upward_violations(ROOT)
    assert not bad, "\n".join(bad)


def _copy_tree(tmp_path: Path) -> Path:
    dst = tmp_path / "tree"
    for top in FIRST_PARTY:
        shutil.copytree(ROOT / top, dst / top, ignore=shutil.ignore_patterns("__pycache__", "data"))
    return dst


@pytest.mark.parametrize("planted, where, expect", [
    # direct: a clock in the core
    ("import time\n", "rt_engine/core/indices.py", "reaches time"),
    # inside a function, through a first-party module outside the core
    ("def f():\n    from rt_engine.rigs import protocol\n", "rt_engine/core/params.py", "rt_engine.rigs"),
    # transitively: a core module imports a new helper in the core that imports httpx
    ("from rt_engine.core import _planted_helper\n", "rt_engine/core/simulate.py", "reaches httpx"),
    # from-import of a module
    ("from backend import main\n", "rt_engine/core/qft/bounds.py", "reaches backend"),
])
def test_a_planted_violation_is_caught(tmp_path, planted, where, expect):
    tree = _copy_tree(tmp_path)
    assert not core_violations(tree)   # the copy is clean before planting
    (tree / "rt_engine/core/_planted_helper.py").write_text("import httpx\n")
    target = tree / where
    target.write_text(target.read_text() + "\n" + planted)
    bad = core_violations(tree)
    assert any(expect in b for b in bad), bad


def test_a_planted_upward_import_is_caught(tmp_path):
    tree = _copy_tree(tmp_path)
    assert not upward_violations(tree)
    p = tree / "backend/live.py"
    p.write_text(p.read_text() + "\ndef f():\n    from qftlab.cli import main\n")
    q = tree / "backend/csv_export.py"
    q.write_text(q.read_text() + "\nfrom rt_engine.rigs.virtual import VirtualRig\n")
    bad = upward_violations(tree)
    assert any("backend.live imports qftlab.cli" in b for b in bad), bad
    assert any("backend.csv_export imports rt_engine.rigs.virtual" in b for b in bad), bad


def test_stdlib_list_is_really_stdlib():
    assert ALLOWED_STDLIB <= set(sys.stdlib_module_names) | {"__future__"}
