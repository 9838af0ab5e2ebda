"""The paper's two QFT design presets, as design descriptions (MODEL.md "QFT design presets").

Numbers come from :mod:`rt_engine.control.paper`; nothing is duplicated here.
"""

from __future__ import annotations

import copy

from rt_engine.control import paper

__all__ = ["PRESETS", "preset"]


def _roots(r):
    return [float(x.real) if complex(x).imag == 0 else [float(complex(x).real), float(complex(x).imag)]
            for x in r]


_SPECS = [{"type": "stability", "weight": paper.W1, "name": "W1 robust stability"},
          {"type": "input_disturbance", "weight": paper.W3, "name": "W3 input disturbance"}]

PRESETS = {
    "paper-clipped": {
        "name": "paper-clipped",
        "plant": {"num": ["1"], "den": ["m1", "c11", "k11"]},
        "params": {
            "m1": paper.M1_SCALED,
            "c11": {"interval": [paper.C11_SCALED * 0.95, paper.C11_SCALED * 1.05], "n": 5},
            "k11": {"interval": [paper.K11_SCALED * 0.95, paper.K11_SCALED * 1.05], "n": 5},
        },
        "nominal": {"c11": paper.C11_SCALED, "k11": paper.K11_SCALED},
        "frequencies_hz": list(paper.DESIGN_FREQS_HZ),
        "specs": _SPECS,
        "controller": {"gain": paper.EQ39_GAIN, "zeros": _roots(paper.EQ39_ZEROS),
                       "poles": _roots(paper.EQ39_POLES)},
    },
    "paper-model": {
        "name": "paper-model",
        "plant": {"num": ["S_F*z0"], "den": ["m1", "c11 + a1*S_F/S_L", "k11 + a2*S_F/S_L"]},
        "params": {
            "m1": paper.M1_SCALED, "c11": paper.C11_SCALED, "k11": paper.K11_SCALED,
            "S_F": paper.S_F, "S_L": paper.S_L,
            "a1": {"interval": list(paper.A1_RANGE), "n": 5},
            "a2": {"interval": list(paper.A2_RANGE), "n": 5},
            "z0": {"values": [-paper.Z0, paper.Z0]},
        },
        "nominal": {"z0": paper.Z0},
        "frequencies_hz": list(paper.DESIGN_FREQS_HZ),
        "specs": _SPECS,
        "controller": {"gain": paper.EQ50_GAIN, "zeros": _roots(paper.EQ50_ZEROS),
                       "poles": _roots(paper.EQ50_POLES)},
    },
}


def preset(name: str) -> dict:
    """A deep copy of a preset description (``paper-clipped`` or ``paper-model``)."""
    from rt_engine.qft.plant import DesignError

    if name not in PRESETS:
        raise DesignError(f"preset: unknown {name!r}; one of {', '.join(PRESETS)}")
    return copy.deepcopy(PRESETS[name])
