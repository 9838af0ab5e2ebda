"""Plotting layer: Plotly figure dicts and HTML for a QFT design result (the core never imports plotly).

``nichols_figure(result)`` draws the M-circle / N-contour grid, the templates, the bounds per design
frequency (edges of the allowed |L0| intervals) and the nominal loop L0; ``validation_figure``
draws the paper's Figs. 15/22 style worst-case curves; ``write_html`` writes both to a file.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mn_grid", "nichols_figure", "validation_figure", "write_html"]

_M_DB = (-20, -12, -6, -3, -1, 0, 0.5, 1, 2, 3, 6, 12)
_N_DEG = (-1, -5, -10, -20, -30, -60, -90, -120, -150, -180, -210, -240, -270, -300, -330, -355)
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def _nichols_of(L):
    ph = np.degrees(np.angle(L))
    ph = np.where(ph > 0, ph - 360, ph)
    with np.errstate(divide="ignore"):
        return ph, 20 * np.log10(np.abs(L))


def mn_grid(m_db=_M_DB, n_deg=_N_DEG):
    """Closed-loop |T| (M) and ∠T (N) contours on the Nichols plane, L = T/(1−T).

    Returns
    -------
    list of dict
        ``{"kind": "M"|"N", "value", "phase_deg": [...], "mag_db": [...]}``.
    """
    out = []
    for m in m_db:
        M = 10 ** (m / 20)
        t = np.radians(np.linspace(-359.9, -0.1, 720))
        L = M * np.exp(1j * t) / (1 - M * np.exp(1j * t))
        ph, mag = _nichols_of(L)
        order = np.argsort(ph)
        out.append({"kind": "M", "value": m, "phase_deg": ph[order].tolist(), "mag_db": mag[order].tolist()})
    for n in n_deg:
        M = np.logspace(-2, 2, 400)
        L = M * np.exp(1j * np.radians(n)) / (1 - M * np.exp(1j * np.radians(n)))
        ph, mag = _nichols_of(L)
        out.append({"kind": "N", "value": n, "phase_deg": ph.tolist(), "mag_db": mag.tolist()})
    return out


def _bound_edges(phases, intervals):
    """Lower and upper edges of the allowed intervals as (x, y) lines with None breaks."""
    xs, ys = [], []
    for ph, row in zip(phases, intervals, strict=True):
        for lo, hi in row:
            for v in (lo, hi):
                if v is not None:
                    xs.append(ph)
                    ys.append(v)
        if not row:                       # no solution: mark the phase
            xs.append(ph)
            ys.append(None)
    return xs, ys


def nichols_figure(result: dict, grid: bool = True) -> dict:
    """A Plotly figure dict (``{"data", "layout"}``) of the design on the Nichols chart."""
    data = []
    if grid:
        for c in mn_grid():
            data.append({"type": "scatter", "mode": "lines", "x": c["phase_deg"], "y": c["mag_db"],
                         "line": {"color": "#cccccc", "width": 1,
                                  "dash": "dot" if c["kind"] == "N" else "solid"},
                         "hoverinfo": "skip", "showlegend": False, "name": f"{c['kind']} {c['value']}"})
    phases = result["phase_grid_deg"]
    for i, b in enumerate(result["bounds"]):
        col = _COLORS[i % len(_COLORS)]
        x, y = _bound_edges(phases, b["combined"])
        data.append({"type": "scatter", "mode": "markers", "x": x, "y": y,
                     "marker": {"size": 3, "color": col},
                     "name": f"bound {b['f_hz']:g} Hz"})
    for i, t in enumerate(result["templates"]):
        col = _COLORS[i % len(_COLORS)]
        data.append({"type": "scatter", "mode": "markers", "x": t["phase_deg"], "y": t["mag_db"],
                     "marker": {"size": 4, "color": col, "symbol": "x"}, "name": f"template {t['f_hz']:g} Hz",
                     "visible": "legendonly"})
    if result.get("loop"):
        lp = result["loop"]
        data.append({"type": "scatter", "mode": "lines", "x": lp["phase_deg"], "y": lp["mag_db"],
                     "line": {"color": "black", "width": 2}, "name": "L0",
                     "text": [f"{f:.3g} Hz" for f in lp["f_hz"]]})
        pts = result["design_points"]
        data.append({"type": "scatter", "mode": "markers", "x": [p["phase_deg"] for p in pts],
                     "y": [p["mag_db"] for p in pts], "name": "L0 at design frequencies",
                     "marker": {"size": 9, "color": [_COLORS[i % len(_COLORS)] for i in range(len(pts))],
                                "line": {"color": "black", "width": 1}},
                     "text": [f"{p['f_hz']:g} Hz, margin {p['margin_db']} dB" for p in pts]})
    layout = {"title": {"text": f"Nichols chart: {result['name']}"},
              "xaxis": {"title": {"text": "open-loop phase (deg)"}, "range": [-360, 0]},
              "yaxis": {"title": {"text": "open-loop magnitude (dB)"}, "range": [-60, 60]},
              "legend": {"orientation": "h"}}
    return {"data": data, "layout": layout}


def validation_figure(result: dict) -> dict:
    """Worst case over the template of each spec on the dense grid vs its bound (Figs. 15, 22)."""
    data = []
    f = result.get("loop", {}).get("f_hz", [])
    for i, v in enumerate(result.get("validation", [])):
        col = _COLORS[i % len(_COLORS)]
        data.append({"type": "scatter", "mode": "lines", "x": f, "y": v["worst_db"], "line": {"color": col},
                     "name": f"{v['spec']} worst case"})
        data.append({"type": "scatter", "mode": "lines", "x": f, "y": v["bound_db"],
                     "line": {"color": col, "dash": "dash"}, "name": f"{v['spec']} bound"})
    layout = {"title": {"text": "Closed-loop validation over the template"},
              "xaxis": {"title": {"text": "frequency (Hz)"}, "type": "log"},
              "yaxis": {"title": {"text": "magnitude (dB)"}}}
    return {"data": data, "layout": layout}


def write_html(result: dict, path: str) -> None:
    """Write the Nichols and validation charts of a result to a standalone HTML file."""
    import plotly.graph_objects as go
    import plotly.io as pio

    parts = [pio.to_html(go.Figure(nichols_figure(result)), include_plotlyjs=True, full_html=False)]
    if result.get("validation"):
        fig = go.Figure(validation_figure(result))
        parts.append(pio.to_html(fig, include_plotlyjs=False, full_html=False))
    html = "<!doctype html><html><head><meta charset='utf-8'><title>qftlab design</title></head><body>" \
        + "\n".join(parts) + "</body></html>"
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(html)
