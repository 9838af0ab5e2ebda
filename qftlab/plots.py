"""Interactive Plotly page of one run: floor responses, damper force and voltage, hysteresis
loops, desired vs measured piston displacement.

Plotting lives outside the pure core: this module only reads sample rows (the channel order of
:mod:`rt_engine.core.channels`). The page embeds plotly.js from the installed ``plotly`` package
(works offline, no CDN).
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from rt_engine.core.channels import CHANNEL_INDEX

__all__ = ["run_figure", "write_run_html", "TRACE_NAMES", "MAX_POINTS"]

MAX_POINTS = 20000      # per trace; longer runs are decimated for the page (the CSV has every sample)

PANELS = (
    "Floor drift (relative to ground) [cm]", "Floor absolute acceleration [m/s²]",
    "Damper force (damper scale) [N]", "Damper voltage [V]",
    "Hysteresis: force vs piston displacement", "Hysteresis: force vs piston velocity",
    "Piston displacement: desired vs measured [mm]", "Tracking error xp − xp_des [mm]",
)

# (row, col, x channel or None for time, y channel, y factor, trace name)
_TRACES = (
    (1, 1, None, "x1", 100.0, "x1 floor 1 drift"),
    (1, 1, None, "x2", 100.0, "x2 floor 2 drift"),
    (1, 1, None, "x3", 100.0, "x3 floor 3 drift"),
    (1, 2, None, "ag", 1.0, "ag ground acceleration"),
    (1, 2, None, "a1", 1.0, "a1 floor 1 acceleration"),
    (1, 2, None, "a2", 1.0, "a2 floor 2 acceleration"),
    (1, 2, None, "a3", 1.0, "a3 floor 3 acceleration"),
    (2, 1, None, "f_des", 1.0, "f_des desired force"),
    (2, 1, None, "f_d", 1.0, "f_d measured force"),
    (2, 2, None, "v_cmd", 1.0, "v_cmd commanded voltage"),
    (2, 2, None, "u_f", 1.0, "u_f filtered voltage"),
    (3, 1, "xp", "f_d", 1.0, "force-displacement loop"),
    (3, 2, "vp", "f_d", 1.0, "force-velocity loop"),
    (4, 1, None, "xp_des", 1000.0, "xp_des desired piston displacement"),
    (4, 1, None, "xp", 1000.0, "xp measured piston displacement"),
)
# the clipped law's desired force can be far larger than the damper can give (only its sign
# against the measured force matters): hidden at first so f_d keeps its scale; a legend click shows it
_HIDDEN = {"f_des": "legendonly"}
TRACE_NAMES = tuple(t[5] for t in _TRACES) + ("tracking error",)


def _decimation(n: int, max_points: int) -> int:
    return max(1, -(-n // max_points))


def run_figure(signals, title: str = "qftlab run", max_points: int = MAX_POINTS) -> go.Figure:
    """Build the figure of one run.

    Parameters
    ----------
    signals : array_like, shape (n, N_CHANNELS)
        Sample rows.
    title : str
        Figure title.
    max_points : int
        Most points drawn per trace; every k-th sample is shown beyond that (said in the title).

    Returns
    -------
    plotly.graph_objects.Figure
    """
    s = np.asarray(signals, dtype=float)
    k = _decimation(s.shape[0], max_points)
    d = s[::k].astype(np.float32)          # half the page size; ample for drawing
    t = d[:, CHANNEL_INDEX["t"]]
    fig = make_subplots(rows=4, cols=2, subplot_titles=PANELS, vertical_spacing=0.07,
                        horizontal_spacing=0.08)
    for row, col, xch, ych, factor, name in _TRACES:
        x = t if xch is None else d[:, CHANNEL_INDEX[xch]] * (1000.0 if xch == "xp" else 1.0)
        fig.add_trace(go.Scattergl(x=x, y=d[:, CHANNEL_INDEX[ych]] * factor, name=name, mode="lines",
                                   line={"width": 1}, visible=_HIDDEN.get(ych, True)), row=row, col=col)
    err = (d[:, CHANNEL_INDEX["xp"]] - d[:, CHANNEL_INDEX["xp_des"]]) * 1000.0
    fig.add_trace(go.Scattergl(x=t, y=err, name="tracking error", mode="lines", line={"width": 1}),
                  row=4, col=2)
    for row, col in ((1, 1), (1, 2), (2, 1), (2, 2), (4, 1), (4, 2)):
        fig.update_xaxes(title_text="t [s]", row=row, col=col)
    fig.update_xaxes(title_text="xp [mm]", row=3, col=1)
    fig.update_xaxes(title_text="vp [m/s]", row=3, col=2)
    fig.update_yaxes(title_text="f_d [N]", row=3, col=1)
    fig.update_yaxes(title_text="f_d [N]", row=3, col=2)
    note = "" if k == 1 else f" (every {k}-th sample shown)"
    fig.update_layout(title=title + note, height=1500, template="plotly_white",
                      legend={"orientation": "h", "y": -0.04})
    return fig


def write_run_html(path: str | Path, signals, title: str = "qftlab run", meta: dict | None = None,
                   max_points: int = MAX_POINTS) -> Path:
    """Write the run's page (plotly.js embedded) and return its path.

    Parameters
    ----------
    path : str or pathlib.Path
        Output ``.html`` file.
    signals : array_like, shape (n, N_CHANNELS)
        Sample rows.
    title : str
        Page and figure title.
    meta : dict, optional
        Shown as JSON under the figure (record, controller, indices, ...).
    max_points : int
        See :func:`run_figure`.
    """
    p = Path(path)
    fig = run_figure(signals, title, max_points)
    body = fig.to_html(include_plotlyjs=True, full_html=False)
    info = "" if meta is None else (
        "<h2>Run</h2><pre id=\"run-meta\">" + html.escape(json.dumps(meta, indent=2, default=str)) + "</pre>")
    page = ("<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>" + html.escape(title) + "</title>"
            "</head><body style=\"font-family: sans-serif\">" + body + info + "</body></html>")
    p.write_text(page, encoding="utf-8")
    return p
