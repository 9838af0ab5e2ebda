"""Reports of a run, a comparison or a study: a self-contained HTML page (tables, figures as
inline SVG: nothing is fetched, it opens offline) and a PDF (the same content, matplotlib's PDF
backend). Both come from one `Report` so they always say the same (docs/exports.md).
"""

from __future__ import annotations

import html
import io
import json
import math
import textwrap
from dataclasses import dataclass, field
from datetime import UTC, datetime

import numpy as np
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from backend.exports.formats import json_default
from backend.exports.tables import (
    INDEX_UNITS,
    PAPER_CITATION,
    compare_table,
    read_signals,
    run_table,
    study_table,
)
from backend.reports.figures import compare_figures, run_figures, study_figures, svg
from rt_engine.core.channels import CHANNELS
from rt_engine.core.paper import EARTHQUAKE_NAMES, J_KEYS, J_MEANING, TRACKING_KEYS

__all__ = ["Report", "run_report", "compare_report", "study_report", "to_html", "to_pdf", "MAX_OVERLAYS"]

MAX_OVERLAYS = 8        # runs drawn in a comparison's overlay figure
PARTIAL = "  [partial: the indices cover the stored part only]"
RUN_TABLE = ["Index", "Meaning", "Unit", "This run", "Paper (Table 2)", "Difference"]


@dataclass
class Report:
    title: str
    stem: str
    facts: list[tuple[str, str]]                 # (label, value) under the title
    tables: list[tuple[str, list[str], list[list[str]]]]   # (caption, header, rows)
    figures: list[tuple[str, Figure]]
    provenance: list[tuple[str, dict]] = field(default_factory=list)   # (whose, facts)
    notes: list[str] = field(default_factory=list)


def _fmt(v, digits: int = 4) -> str:
    if v is None or isinstance(v, float) and not math.isfinite(v):
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        return f"{v:.{digits}g}"
    return str(v)


def _diff(ours, paper) -> str:
    if ours is None or paper in (None, 0) or not math.isfinite(float(ours)):
        return "–"
    return f"{100 * (ours - paper) / paper:+.0f} %"


def _eq(record: str, earthquake: str | None) -> str:
    return f"{record} ({EARTHQUAKE_NAMES[earthquake]})" if earthquake else record


def run_report(sessionmaker, run_id: int) -> Report:
    t = run_table(sessionmaker, run_id)
    m = t.meta
    signals = np.column_stack([t.columns[c.name] for c in CHANNELS]) if t.n_rows else np.zeros((0, 0))
    ind, paper = m["indices"] or {}, m["paper_table2"]
    rows = [[k, J_MEANING[k], INDEX_UNITS[k], _fmt(ind.get(k)), _fmt(paper.get(k) if paper else None, 6),
             _diff(ind.get(k), paper.get(k)) if paper else "–"] for k in J_KEYS]
    rows += [[k, k.replace("_", " "), INDEX_UNITS[k], _fmt(ind.get(k)), "–", "–"]
             for k in TRACKING_KEYS if k in ind]
    state = m["state"] + (f" ({m['reason']})" if m["reason"] else "")
    facts = [("Run", f"#{m['run_id']} — experiment #{m['experiment_id']} {m['experiment_name'] or ''}"),
             ("State", state + (PARTIAL if m["partial"] else "")),
             ("Record", _eq(m["record"], m["earthquake"])), ("Scale", _fmt(m["scale"])),
             ("Controller", m["controller"]), ("Law parameters", json.dumps(m["law"] or {})),
             ("Ts", f"{_fmt(m['Ts'])} s"), ("Rig / mode", f"{m['rig']} / {m['mode']}"),
             ("Samples stored", f"{m['n_rows']} of {m['n_steps']}"),
             ("Started / finished (UTC)", f"{m['started_at'] or '–'} / {m['finished_at'] or '–'}")]
    caption = ("Indices in the layout of the paper's Table 2" +
               ("" if paper else " (the paper has no value for this record and controller)"))
    prov = [("run", m["provenance"] or {"note": "no provenance: the run never started"})]
    return Report(f"Run {m['run_id']}: {m['record']}, {m['controller']}", t.stem, facts,
                  [(caption, RUN_TABLE, rows)],
                  run_figures(signals), prov, [f"Paper: {PAPER_CITATION}.", _stamp(m)])


def _stamp(meta: dict) -> str:
    when = meta.get("exported_at", datetime.now(UTC).isoformat())
    return f"Made {when} by {meta.get('exported_by', 'qftlab')}."


def compare_report(sessionmaker, ids: list[int]) -> Report:
    t = compare_table(sessionmaker, ids)
    runs = t.meta["runs"]
    labels = [f"#{m['run_id']} {m['record']} {m['controller']}" for m in runs]
    header = ["Index", "Unit"]
    for m in runs:
        header += [f"#{m['run_id']}", "paper"]
    rows = []
    for k in (*J_KEYS, *TRACKING_KEYS):
        row = [k, INDEX_UNITS[k]]
        for m in runs:
            row += [_fmt((m["indices"] or {}).get(k)),
                    _fmt((m["paper_table2"] or {}).get(k), 6) if k in J_KEYS else "–"]
        rows.append(row)
    who = [[f"#{m['run_id']}", _eq(m["record"], m["earthquake"]), _fmt(m["scale"]), m["controller"],
            f"{_fmt(m['Ts'])} s", m["state"] + (" (partial)" if m["partial"] else "")] for m in runs]
    overlays = []
    for m, lab in list(zip(runs, labels, strict=True))[:MAX_OVERLAYS]:
        _, a = read_signals(sessionmaker, m["run_id"])
        overlays.append((lab, a))
    figs = compare_figures(overlays, [(f"#{m['run_id']}", m["indices"], m["paper_table2"]) for m in runs])
    notes = [f"Paper: {PAPER_CITATION}.", _stamp(t.meta)]
    if len(runs) > MAX_OVERLAYS:
        notes.insert(0, f"The overlay figure shows the first {MAX_OVERLAYS} of {len(runs)} runs.")
    title = f"Comparison of runs {', '.join(str(i) for i in ids[:12])}" + ("…" if len(ids) > 12 else "")
    return Report(title,
                  t.stem, [("Runs", str(len(runs)))],
                  [("Runs", ["Run", "Record", "Scale", "Controller", "Ts", "State"], who),
                   ("Indices in the layout of the paper's Table 2 (each run beside the paper's value)",
                    header, rows)],
                  figs, [(f"run {m['run_id']}", m["provenance"] or {}) for m in runs], notes)


def study_report(sessionmaker, study_id: int) -> Report:
    t = study_table(sessionmaker, study_id)
    s = t.meta["study"]
    status = np.array(t.columns["status"], dtype=object)
    ok = status == "ok"
    rows = []
    for k in (*J_KEYS, *TRACKING_KEYS):
        v = np.asarray(t.columns.get(k, []), dtype=float)
        v = v[ok & np.isfinite(v)] if len(v) else v
        rows.append([k, INDEX_UNITS[k], str(len(v))] + ([_fmt(x) for x in (v.min(), np.median(v), v.max())]
                                                        if len(v) else ["–", "–", "–"]))
    facts = [("Study", f"#{s['id']} {s['name'] or ''}"), ("State", s["state"] + (f" ({s['reason']})"
                                                                                 if s.get("reason") else "")),
             ("Cases", f"{t.n_rows} stored of {s['n_cases']}: {int(ok.sum())} ok, "
                       f"{int((status == 'tripped').sum())} tripped, "
                       f"{int((status == 'failed').sum())} failed"),
             ("Varied", ", ".join(t.meta["varied"]) or "–"),
             ("Base", json.dumps((s.get("spec") or {}).get("base", {}), default=json_default))]
    head = list(t.columns)[:5 + len(t.meta["varied"])] + list(J_KEYS)
    first = [[_fmt(t.columns[c][i]) if isinstance(t.columns[c][i], float | np.floating) else
              str(t.columns[c][i]) for c in head] for i in range(min(t.n_rows, 40))]
    return Report(f"Study {s['id']}: {s['name'] or 'cases'}", t.stem, facts,
                  [("J1–J6 over the cases that ran (min, median, max)",
                    ["Index", "Unit", "n", "min", "median", "max"], rows),
                   (f"The first {len(first)} cases (all {t.n_rows} in the export)", head, first)],
                  study_figures(t.columns, ok), [("study spec", s.get("spec") or {})], [_stamp(t.meta)])


# ---- HTML
CSS = """body{font:14px/1.45 system-ui,sans-serif;margin:2em auto;max-width:60em;color:#222;padding:0 1em}
h1{font-size:1.5em}h2{font-size:1.15em;margin-top:1.6em}table{border-collapse:collapse;margin:.5em 0}
td,th{border:1px solid #ccc;padding:.2em .5em;text-align:left}
td.n{text-align:right;font-variant-numeric:tabular-nums}
dl{display:grid;grid-template-columns:max-content 1fr;gap:.1em 1em}dt{font-weight:600}
dd{margin:0;word-break:break-all}
figure{margin:1em 0}figure svg{max-width:100%;height:auto}figcaption{font-style:italic;color:#555}
.note{color:#555;font-size:.9em}"""


def _e(s) -> str:
    return html.escape(str(s))


def _numeric(s: str) -> bool:
    try:
        float(s.replace(" %", ""))
        return True
    except ValueError:
        return False


def to_html(r: Report) -> str:
    out = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{_e(r.title)}</title>",
           f"<style>{CSS}</style></head><body><h1>{_e(r.title)}</h1><dl>"]
    out += [f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in r.facts]
    out.append("</dl>")
    for caption, header, rows in r.tables:
        out.append(f"<h2>{_e(caption)}</h2><table><thead><tr>")
        out += [f"<th>{_e(h)}</th>" for h in header]
        out.append("</tr></thead><tbody>")
        for row in rows:
            out.append("<tr>" + "".join(f"<td class='n'>{_e(c)}</td>" if _numeric(str(c))
                                        else f"<td>{_e(c)}</td>" for c in row) + "</tr>")
        out.append("</tbody></table>")
    out.append("<h2>Figures</h2>")
    for caption, fig in r.figures:
        out.append(f"<figure>{svg(fig)}<figcaption>{_e(caption)}</figcaption></figure>")
    out.append("<h2>Provenance</h2>")
    for whose, facts in r.provenance:
        out.append(f"<h3>{_e(whose)}</h3><dl>")
        out += [f"<dt>{_e(k)}</dt><dd>{_e(_plain(v))}</dd>" for k, v in facts.items()]
        out.append("</dl>")
    out += [f"<p class='note'>{_e(n)}</p>" for n in r.notes]
    out.append("</body></html>")
    return "".join(out)


def _plain(v) -> str:
    return v if isinstance(v, str) else json.dumps(v, default=json_default)


# ---- PDF
A4 = (8.27, 11.69)


def _text_page(r: Report) -> list[Figure]:
    """The title page(s): facts, tables, provenance, laid out top to bottom."""
    pages: list[Figure] = []
    fig, y = None, 0.0

    def need(h: float):
        nonlocal fig, y
        if fig is None or y - h < 0.04:
            fig = Figure(figsize=A4)
            pages.append(fig)
            y = 0.96

    need(0.05)
    fig.text(0.06, y, r.title, fontsize=15, weight="bold", va="top")
    y -= 0.045
    for k, v in r.facts:
        lines = textwrap.wrap(str(v), 95) or [""]
        need(0.017 * len(lines))
        fig.text(0.06, y, k, fontsize=8.5, weight="bold", va="top")
        fig.text(0.30, y, "\n".join(lines), fontsize=8.5, va="top",
                 family="monospace" if k == "Law parameters" else None)
        y -= 0.017 * len(lines) + 0.003
    for caption, header, rows in r.tables:
        cols = header if len(header) <= 14 else header[:14]
        h = 0.02 * (len(rows) + 1) + 0.04
        need(min(h, 0.9))
        y -= 0.01
        fig.text(0.06, y, caption, fontsize=10, weight="bold", va="top")
        y -= 0.025
        rows_fit = rows[:int((y - 0.04) / 0.02) - 1]
        ax = fig.add_axes((0.06, y - 0.02 * (len(rows_fit) + 1), 0.88, 0.02 * (len(rows_fit) + 1)))
        ax.axis("off")
        cells = [row[:len(cols)] for row in rows_fit] or [["–"] * len(cols)]
        widths = [max(4, len(str(c)), *(len(str(row[j])) for row in cells)) for j, c in enumerate(cols)]
        tab = ax.table(cellText=cells, colLabels=cols, colWidths=[w / sum(widths) for w in widths],
                       loc="upper left", cellLoc="left", bbox=(0, 0, 1, 1))
        tab.auto_set_font_size(False)
        tab.set_fontsize(7 if len(cols) > 8 else 8)
        for (i, _), cell in tab.get_celld().items():
            cell.set_linewidth(0.3)
            if i == 0:
                cell.set_facecolor("#eee")
        y -= 0.02 * (len(rows_fit) + 1) + 0.02
    need(0.05)
    fig.text(0.06, y, "Provenance", fontsize=10, weight="bold", va="top")
    y -= 0.025
    for whose, facts in r.provenance:
        need(0.016)
        fig.text(0.06, y, whose, fontsize=7.5, va="top", weight="bold")
        y -= 0.016
        for k, v in facts.items():
            lines = textwrap.wrap(_plain(v), 100) or [""]
            need(0.014 * len(lines))
            fig.text(0.08, y, str(k), fontsize=7, va="top")
            fig.text(0.30, y, "\n".join(lines), fontsize=7, va="top", family="monospace")
            y -= 0.014 * len(lines)
        y -= 0.006
    for n in r.notes:
        lines = textwrap.wrap(n, 110)
        need(0.014 * len(lines))
        fig.text(0.06, y, "\n".join(lines), fontsize=7, va="top", color="#555")
        y -= 0.014 * len(lines) + 0.004
    return pages


def to_pdf(r: Report) -> bytes:
    buf = io.BytesIO()
    with PdfPages(buf, metadata={"Title": r.title, "Creator": "qftlab"}) as pdf:
        for page in _text_page(r):
            pdf.savefig(page)
        for caption, fig in r.figures:
            fig.suptitle(caption, fontsize=10, weight="bold")
            pdf.savefig(fig)
    return buf.getvalue()
