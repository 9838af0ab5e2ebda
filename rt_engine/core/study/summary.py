"""The summary of a study's results per group of grid values (and over all cases).

For every index: count, mean, std (population), min, p5, p50, p95, max over the cases where it is
defined (failed cases have none). Fractions over every stored case of the group (a failed case
counts as not meeting a criterion): ``J1<1``, ``J2<1``, ``tripped``, ``failed``, and for each
user threshold ``X``: ``INDEX<X``.
"""

from __future__ import annotations

import numpy as np

from rt_engine.core.study.cases import group_values
from rt_engine.core.study.spec import INDEX_NAMES, parse_study

__all__ = ["summarise", "index_stats"]


def index_stats(values) -> dict | None:
    """Statistics of one index over cases (None values skipped); None if there is none."""
    v = np.array([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    p5, p50, p95 = np.percentile(v, [5, 50, 95])
    return {"n": int(v.size), "mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()),
            "p5": float(p5), "p50": float(p50), "p95": float(p95), "max": float(v.max())}


def _below(results, key: str, limit: float) -> int:
    n = 0
    for r in results:
        x = (r.get("indices") or {}).get(key)
        if r.get("status") != "failed" and x is not None and x < limit:
            n += 1
    return n


def _block(results: list[dict], thresholds) -> dict:
    n = len(results)
    stats = {k: index_stats((r.get("indices") or {}).get(k) for r in results) for k in INDEX_NAMES}
    counts = {"J1<1": _below(results, "J1", 1.0), "J2<1": _below(results, "J2", 1.0),
              "tripped": sum(r.get("status") == "tripped" for r in results),
              "failed": sum(r.get("status") == "failed" for r in results)}
    for key, limit in thresholds:
        counts[f"{key}<{limit:g}"] = _below(results, key, limit)
    return {"n": n, "counts": counts, "fractions": {k: (c / n if n else None) for k, c in counts.items()},
            "stats": stats}


def summarise(spec, results) -> dict:
    """Summary of the stored results of a study.

    Parameters
    ----------
    spec : StudySpec or dict
    results : iterable of dict
        Case results (``CaseRunner.run``'s dicts, or rows shaped like them: ``group``, ``status``,
        ``indices``).

    Returns
    -------
    dict
        ``{"cases": n_cases, "stored": n, "groups": [{"group", "values", "n", "counts", "fractions",
        "stats"}], "overall": {...}}``; groups with no stored case are listed with ``n = 0``.
    """
    spec = parse_study(spec)
    results = list(results)
    by_group: dict[int, list] = {}
    for r in results:
        by_group.setdefault(int(r["group"]), []).append(r)
    groups = []
    for g in range(spec.n_groups):
        block = _block(by_group.get(g, []), spec.thresholds)
        groups.append({"group": g, "values": group_values(spec, g), **block})
    return {"cases": spec.n_cases, "stored": len(results), "groups": groups,
            "overall": _block(results, spec.thresholds)}
