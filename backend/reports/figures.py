"""The report's static figures (matplotlib, Agg): the ones a reader of the paper expects.

- floor responses: relative displacement and absolute acceleration of floors 1-3 over time;
- hysteresis: damper force against piston velocity and against piston displacement;
- force and voltage: desired and measured damper force, commanded and filtered voltage;
- for a comparison: the first-floor displacement and third-floor acceleration of each run
  overlaid, and J1..J6 of each run beside the paper's Table 2.

Every figure is drawn from at most ``MAX_POINTS`` rows per line (evenly strided).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import io  # noqa: E402

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from rt_engine.core.channels import CHANNEL_INDEX  # noqa: E402
from rt_engine.core.paper import J_KEYS, J_UNITS  # noqa: E402

__all__ = ["run_figures", "compare_figures", "study_figures", "svg", "PALETTE", "MAX_POINTS"]

MAX_POINTS = 4000
# Okabe-Ito: distinguishable with the common colour-vision deficiencies
PALETTE = ["#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000"]
FLOORS = ("1", "2", "3")


def _stride(a: np.ndarray) -> np.ndarray:
    return a[::max(1, -(-len(a) // MAX_POINTS))]


def _col(a: np.ndarray, name: str) -> np.ndarray:
    return a[:, CHANNEL_INDEX[name]]


def _fig(rows: int, cols: int = 1, h: float = 2.6) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(7.5, h * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for ax in axes:
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.tick_params(labelsize=8)
    return fig, axes


def _empty(title: str) -> Figure:
    fig = Figure(figsize=(7.5, 1.2))
    fig.text(0.5, 0.5, f"{title}: no samples stored", ha="center", va="center")
    return fig


def run_figures(signals: np.ndarray) -> list[tuple[str, Figure]]:
    """(caption, figure) of one run's signals (rows in channel order)."""
    if len(signals) < 2:
        return [("Responses", _empty("Responses"))]
    a = _stride(signals)
    t = _col(a, "t")
    out = []
    fig, (ax1, ax2) = _fig(2)
    for i, f in enumerate(FLOORS):
        ax1.plot(t, 100 * _col(a, f"x{f}"), lw=0.8, color=PALETTE[i], label=f"floor {f}")
        ax2.plot(t, _col(a, f"a{f}"), lw=0.8, color=PALETTE[i], label=f"floor {f}")
    ax1.set_ylabel("displacement [cm]", fontsize=8)
    ax2.set_ylabel("abs. acceleration [m/s²]", fontsize=8)
    ax2.set_xlabel("t [s]", fontsize=8)
    ax1.set_title("Floor responses (displacement relative to the ground, absolute acceleration)",
                  fontsize=9)
    ax1.legend(fontsize=7, loc="upper right", ncols=3)
    out.append(("Floor responses", fig))

    fig, (ax1, ax2) = _fig(1, 2, h=3.0)
    ax1.plot(_col(a, "vp"), _col(a, "f_d"), lw=0.6, color=PALETTE[0])
    ax1.set_xlabel("piston velocity [m/s]", fontsize=8)
    ax1.set_ylabel("damper force [N]", fontsize=8)
    ax1.set_title("Force-velocity", fontsize=9)
    ax2.plot(100 * _col(a, "xp"), _col(a, "f_d"), lw=0.6, color=PALETTE[3])
    ax2.set_xlabel("piston displacement [cm]", fontsize=8)
    ax2.set_title("Force-displacement", fontsize=9)
    out.append(("Damper hysteresis", fig))

    fig, (ax1, ax2) = _fig(2)
    ax1.plot(t, _col(a, "f_des"), lw=0.7, color=PALETTE[1], label="desired f_des")
    ax1.plot(t, _col(a, "f_d"), lw=0.7, color=PALETTE[0], label="measured f_d")
    ax1.set_ylabel("damper force [N]", fontsize=8)
    ax1.legend(fontsize=7, loc="upper right", ncols=2)
    ax1.set_title("Damper force and voltage", fontsize=9)
    ax2.plot(t, _col(a, "v_cmd"), lw=0.7, color=PALETTE[4], label="commanded v")
    ax2.plot(t, _col(a, "u_f"), lw=0.7, color=PALETTE[2], label="filtered u (Eq 11)")
    ax2.set_ylabel("voltage [V]", fontsize=8)
    ax2.set_xlabel("t [s]", fontsize=8)
    ax2.legend(fontsize=7, loc="upper right", ncols=2)
    out.append(("Force and voltage", fig))
    return out


def compare_figures(runs: list[tuple[str, np.ndarray]],
                    indices: list[tuple[str, dict | None, dict | None]]) -> list[tuple[str, Figure]]:
    """Overlays of ``runs`` ((label, signals)) and J1..J6 bars of ``indices`` ((label, ours, paper))."""
    out = []
    drawn = [(lab, _stride(s)) for lab, s in runs if len(s) >= 2]
    if drawn:
        fig, (ax1, ax2) = _fig(2)
        for i, (lab, a) in enumerate(drawn):
            c = PALETTE[i % len(PALETTE)]
            ax1.plot(_col(a, "t"), 100 * _col(a, "x1"), lw=0.7, color=c, label=lab)
            ax2.plot(_col(a, "t"), _col(a, "a3"), lw=0.7, color=c, label=lab)
        ax1.set_ylabel("floor 1 displ. [cm]", fontsize=8)
        ax2.set_ylabel("floor 3 abs. acc. [m/s²]", fontsize=8)
        ax2.set_xlabel("t [s]", fontsize=8)
        ax1.set_title("Responses overlaid", fontsize=9)
        ax1.legend(fontsize=7, loc="upper right")
        out.append(("Responses overlaid", fig))
    fig, axes = _fig(2, 3, h=2.4)
    n = len(indices)
    x = np.arange(n)
    for ax, k in zip(axes, J_KEYS, strict=True):
        ours = [np.nan if not o or o.get(k) is None else o[k] for _, o, _ in indices]
        paper = [np.nan if not p else p[k] for _, _, p in indices]
        ax.bar(x - 0.2, ours, 0.4, color=[PALETTE[i % len(PALETTE)] for i in range(n)], label="ours")
        ax.bar(x + 0.2, paper, 0.4, color="none", edgecolor="#444", hatch="//", label="paper")
        ax.set_title(f"{k} [{J_UNITS[k]}]", fontsize=9)
        ax.set_xticks(x, [lab for lab, _, _ in indices], fontsize=6, rotation=30, ha="right")
    axes[0].legend(fontsize=7)
    out.append(("J1-J6: ours (filled) and the paper's Table 2 (hatched)", fig))
    return out


def study_figures(columns: dict, ok: np.ndarray) -> list[tuple[str, Figure]]:
    """Histograms of J1..J6 over the study's cases that ran (``ok``)."""
    fig, axes = _fig(2, 3, h=2.3)
    for ax, k in zip(axes, J_KEYS, strict=True):
        v = np.asarray(columns.get(k, []), dtype=float)[ok] if k in columns else np.zeros(0)
        v = v[np.isfinite(v)]
        if len(v):
            ax.hist(v, bins=min(30, max(5, len(v) // 3)), color=PALETTE[0])
        ax.set_title(f"{k} [{J_UNITS[k]}] (n={len(v)})", fontsize=9)
    return [("Distribution of J1-J6 over the cases", fig)]


def svg(fig: Figure) -> str:
    """The figure as SVG text (no XML header: inlined in HTML)."""
    buf = io.StringIO()
    fig.savefig(buf, format="svg")
    text = buf.getvalue()
    return text[text.index("<svg"):]
