"""A study's cases as a table: one row per case (index, group, sample, status, reason, the varied
parameters, the indices), shared by ``qftlab study --csv`` and ``GET /studies/{id}/cases.csv``."""

from __future__ import annotations

import json
import math

from rt_engine.core.study.run import RESULT_INDEX_KEYS
from rt_engine.core.study.spec import parse_study

__all__ = ["table_header", "table_row", "varied_columns"]


def varied_columns(spec) -> list[str]:
    spec = parse_study(spec)
    tpl = spec.template["params"] if spec.template else []
    return ([a.param for a in spec.grid] + [c for p in tpl for c in (f"template.{p['name']}", p["to"])]
            + [r.param for r in spec.random])


def table_header(spec) -> list[str]:
    """Column names of a study's case table."""
    return ["index", "group", "sample", "status", "reason", *varied_columns(spec), *RESULT_INDEX_KEYS]


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    if isinstance(v, dict | list):
        return json.dumps(v, separators=(",", ":"))
    return v


def table_row(spec, result: dict, varied: list[str] | None = None) -> list:
    """One case's row (``result``: a case result dict); floats in full precision, "" for none."""
    vv, ii = result.get("varied") or {}, result.get("indices") or {}
    names = varied_columns(spec) if varied is None else varied
    return [result["index"], result.get("group"), result.get("sample"), result["status"],
            result.get("reason") or "", *(_cell(vv.get(k)) for k in names),
            *(_cell(ii.get(k)) for k in RESULT_INDEX_KEYS)]
