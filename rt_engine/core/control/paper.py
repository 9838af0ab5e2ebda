"""The paper's numbers that several parts share: the QFT controllers (Eq 39, Eq 50) and the
QFT design plants' parameters (Eq 37, Eq 48) with the scaling pinned in MODEL.md.

Single source of truth: the simulator, the control laws and the QFT presets all read these.
Zeros and poles are in rad/s (s-plane); complex pairs are listed once each as conjugates.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "EQ39_GAIN", "EQ39_ZEROS", "EQ39_POLES",
    "EQ50_GAIN", "EQ50_ZEROS", "EQ50_POLES",
    "SC", "M1_SCALED", "C11_SCALED", "K11_SCALED", "C12", "K12",
    "A1_RANGE", "A2_RANGE", "Z0", "S_L", "S_F", "DESIGN_FREQS_HZ", "W1", "W3",
]


def _quad_roots(b: float, c: float) -> list[complex]:
    """Roots of s^2 + b s + c."""
    return [complex(r) for r in np.roots([1.0, b, c])]


# Eq 39: G(s) = 7802.83 (s+499.12)(s+14.72)(s+0.5129) / ((s+6.63)(s+5.324)(s+5.314))
EQ39_GAIN = 7802.83
EQ39_ZEROS = [-499.12, -14.72, -0.5129]
EQ39_POLES = [-6.63, -5.324, -5.314]

# Eq 50: G(s) = 67.35 (s^2+5.13s+59.19)(s^2+0.46s+212.80) / ((s^2+7.69s+59.19)(s^2+11.86s+212.80))
EQ50_GAIN = 67.35
EQ50_ZEROS = _quad_roots(5.13, 59.19) + _quad_roots(0.46, 212.80)
EQ50_POLES = _quad_roots(7.69, 59.19) + _quad_roots(11.86, 212.80)

# Scaling (MODEL.md "Clipped QFT"): Eq 37's c11, k11 are the full-scale values / SC.
SC = 175.1
M1_SCALED = 20253.0 / SC          # 115.66 kg
C11_SCALED = 41.36                # N s/m, +-5 %
K11_SCALED = 56720.0              # N/m, +-5 %
C12 = 2070.0                      # N s/m (full scale, coupling to floor 2)
K12 = 5.661e6                     # N/m
S_L = 7.25                        # first-floor drift / piston displacement
S_F = 60.0                        # structure force / damper force

# Eq 48 uncertainty (MODEL.md "QFT design presets")
A1_RANGE = (754.41, 4315.06)
A2_RANGE = (1137.57, 8355.07)
Z0 = 1.11

DESIGN_FREQS_HZ = (1.09, 3.17, 4.74)
W1 = 2.0      # robust stability |L/(1+L)| <= W1
W3 = 0.03     # input disturbance rejection |P/(1+L)| <= W3
