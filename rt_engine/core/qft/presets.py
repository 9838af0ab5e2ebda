"""QFT design presets, as design descriptions.

``paper-clipped`` and ``paper-model`` are the paper's two designs as MODEL.md "QFT design presets"
pins them (numbers from :mod:`rt_engine.core.control.paper`). ``vibration-clipped`` and
``vibration-model`` encode what the paper set out to do — reduce the first floor's response at the
building's modes within the damper's force capacity, robustly — for the two laws; every choice
and its reason is in docs/qft.md "The vibration presets".
"""

from __future__ import annotations

import copy

from rt_engine.core.control import paper

__all__ = ["PRESETS", "NOTES", "LAW_OF", "preset", "W_EFFORT", "DESIGN_GROUND_ACC", "DAMPER_FORCE_CAPACITY_N"]


def _roots(r):
    return [float(x.real) if complex(x).imag == 0 else [float(complex(x).real), float(complex(x).imag)]
            for x in r]


_SPECS = [{"type": "stability", "weight": paper.W1, "name": "W1 robust stability"},
          {"type": "input_disturbance", "weight": paper.W3, "name": "W3 input disturbance"}]

# ---- the vibration presets' choices (docs/qft.md "The vibration presets") ----
M1_FULL = paper.M1_SCALED * paper.SC          # 20253 kg, floor 1 at full scale
C11_FULL = paper.C11_SCALED * paper.SC        # 7242 N s/m
K11_FULL = paper.K11_SCALED * paper.SC        # 9.932e6 N/m
DAMPER_FORCE_CAPACITY_N = 1390.0              # Fig. 5: ±1390 N at 5 V ("≈ 1.4 kN")
DESIGN_GROUND_ACC = 3.308                     # m/s²: the largest PGA of the three records at scale 0.4
REDUCTION = 0.5                               # |P/(1+L)| ≤ 0.5·|P| at the modes (−6 dB)
W_STABILITY = 1.5                             # |T| ≤ 1.5: PM ≥ 39°, GM ≥ 4.4 dB
DAMPING_SPREAD = 0.5                          # building damping ±50 %
STIFFNESS_SPREAD = 0.1                        # building stiffness ±10 %
Z0_EFFECTIVE = (0.5 * paper.Z0, paper.Z0)     # the model law's effective z0 (sign compensated)
# control effort per unit input disturbance |G P/(1+L)| = |T| ≤ F_cap·S_F/(M·a_design)
W_EFFORT = DAMPER_FORCE_CAPACITY_N * paper.S_F / (M1_FULL * DESIGN_GROUND_ACC)
VIBRATION_FREQS_HZ = [*paper.DESIGN_FREQS_HZ[:2], 3.52, paper.DESIGN_FREQS_HZ[2]]   # + floor 1's own mode
_R = paper.S_F / paper.S_L


def _vibration_specs():
    return [
        {"type": "stability", "weight": W_STABILITY, "name": "W1 robust stability"},
        {"type": "relative_disturbance", "name": "reduction at the modes",
         "weight": {"table": [[0.3, 2.0], [1.0, REDUCTION], [4.8, REDUCTION], [16.0, 2.0]]}},
        {"type": "input_effort", "weight": round(W_EFFORT, 4), "name": "damper force capacity"},
    ]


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
    "vibration-clipped": {
        "name": "vibration-clipped",
        "plant": {"num": ["1"], "den": ["m1", "c11", "k11"]},
        "params": {
            "m1": paper.M1_SCALED,
            "c11": {"interval": [paper.C11_SCALED * (1 - DAMPING_SPREAD),
                                 paper.C11_SCALED * (1 + DAMPING_SPREAD)]},
            "k11": {"interval": [paper.K11_SCALED * (1 - STIFFNESS_SPREAD),
                                 paper.K11_SCALED * (1 + STIFFNESS_SPREAD)]},
        },
        "nominal": {"c11": paper.C11_SCALED, "k11": paper.K11_SCALED},
        "frequencies_hz": VIBRATION_FREQS_HZ,
        "specs": _vibration_specs(),
        # a generic start (lag–lead with |L0(0)| ≈ 1): its structure (3 real poles, 2 real zeros)
        # is what the automatic loop shaper searches over; it designs the numbers
        "controller": {"gain": 1e4, "zeros": [-10.0, -1.0], "poles": [-100.0, -1000.0, -0.1]},
    },
    "vibration-model": {
        "name": "vibration-model",
        "plant": {"num": ["S_F*z0"], "den": ["M1", "c", "k"]},
        "params": {
            "M1": M1_FULL, "S_F": paper.S_F,
            # floor 1 at full scale with the damper's passive part (0–5 V): C11 + c0·S_F/S_L, K11 + k0·S_F/S_L
            "c": {"interval": [C11_FULL * (1 - DAMPING_SPREAD) + paper.A1_RANGE[0] * _R,
                               C11_FULL * (1 + DAMPING_SPREAD) + paper.A1_RANGE[1] * _R]},
            "k": {"interval": [K11_FULL * (1 - STIFFNESS_SPREAD) + paper.A2_RANGE[0] * _R,
                               K11_FULL * (1 + STIFFNESS_SPREAD) + paper.A2_RANGE[1] * _R]},
            "z0": {"interval": list(Z0_EFFECTIVE)},
        },
        "nominal": {"c": C11_FULL + 0.5 * sum(paper.A1_RANGE) * _R,
                    "k": K11_FULL + 0.5 * sum(paper.A2_RANGE) * _R, "z0": paper.Z0},
        "frequencies_hz": VIBRATION_FREQS_HZ,
        "specs": _vibration_specs(),
        "controller": {"gain": 1e7, "zeros": [-10.0, -1.0], "poles": [-100.0, -1000.0, -0.1]},
    },
}

# the control law a preset's controller is for (the simulator's controller names)
LAW_OF = {"paper-clipped": "clipped-qft", "paper-model": "model-qft",
          "vibration-clipped": "clipped-qft", "vibration-model": "model-qft"}

NOTES = {
    # what a preset is; the result adds what is computed (why G = 0 passes, why a loop is unstable)
    "paper-clipped": [
        "The paper's Eq 37 plant and specs (W1 = 2 on |L/(1+L)|, W3 = 0.03 on |P/(1+L)|) with Eq 39. "
        "The clipped law in the simulator is nonlinear and only dissipative: a linear loop that is "
        "unstable here does not make the simulated building unstable.",
    ],
    "paper-model": [
        "The paper's Eq 48 plant and specs with Eq 50. Eq 48 as printed mixes scales: m1, c11, k11 are "
        "the building's values / SC, the damper's a1·S_F/S_L and a2·S_F/S_L are full scale "
        "(vibration-model uses a consistent full-scale plant).",
    ],
    "vibration-clipped": [
        "Reduce the first floor's response to ground motion by 6 dB (|P/(1+L)| ≤ 0.5·|P|) at the "
        "building's modes 1.09/3.17/4.74 Hz and floor 1's own 3.52 Hz, with |T| ≤ 1.5 (robust "
        "stability) and within the damper's force capacity (1390 N at damper scale, S_F = 60) for a "
        f"ground acceleration of {DESIGN_GROUND_ACC} m/s² (|G P/(1+L)| ≤ {W_EFFORT:.3f}); building "
        "damping ±50 %, stiffness ±10 %. For the clipped law: G acts on the Eq 37 plant (scaled by "
        "SC = 175.1).",
    ],
    "vibration-model": [
        "The same goals for the model-based law, on a consistent full-scale plant: floor 1 (M = 20253 kg) "
        "with the damper's passive damping and stiffness for 0–5 V added, input U_D (N per unit z) "
        "through S_F·z0 with z0 ∈ [0.555, 1.11]: the law divides by z0·sgn(ẋ1r), so the sign cancels; "
        "what stays uncertain is |z| just after each reversal and the voltage clip.",
    ],
}


def preset(name: str) -> dict:
    """A deep copy of a preset description (one of :data:`PRESETS`)."""
    from rt_engine.core.qft.plant import DesignError

    if name not in PRESETS:
        raise DesignError(f"preset: unknown {name!r}; one of {', '.join(PRESETS)}")
    return copy.deepcopy(PRESETS[name])
