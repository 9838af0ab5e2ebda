"""The paper's published results, for side-by-side display: Table 2 (experimental RTHT with the
real damper and actuator, every record scaled by 0.4) and the names of its earthquakes.

One owner for these numbers in Python (the CLI's ``simulate --table``, the backend's reports and
exports); the browser's copy is ``frontend/js/paper.js``.
"""

from __future__ import annotations

import re

__all__ = ["J_KEYS", "J_UNITS", "J_MEANING", "TRACKING_KEYS", "PAPER_TABLE2", "EARTHQUAKE_NAMES",
           "earthquake_of", "paper_values"]

J_KEYS = ("J1", "J2", "J3", "J4", "J5", "J6")
J_UNITS = {"J1": "-", "J2": "-", "J3": "cm", "J4": "m/s^2", "J5": "-", "J6": "N"}
J_MEANING = {"J1": "normalised peak floor acceleration", "J2": "normalised RMS floor acceleration",
             "J3": "1st-floor peak relative displacement", "J4": "1st-floor peak absolute acceleration",
             "J5": "peak control force / building weight", "J6": "RMS damper force"}
TRACKING_KEYS = ("tracking_delay_ms", "tracking_rms_pct", "tracking_peak_pct")

# J3 in cm, J4 in m/s^2, J6 in N.
PAPER_TABLE2: dict[tuple[str, str], dict[str, float]] = {
    ("elcentro", "clipped-qft"): dict(zip(J_KEYS, (0.67, 0.40, 3.36, 3.77, 0.12, 259.64), strict=True)),
    ("elcentro", "model-qft"): dict(zip(J_KEYS, (0.62, 0.30, 2.31, 3.92, 0.11, 346.05), strict=True)),
    ("lomaprieta", "clipped-qft"): dict(zip(J_KEYS, (0.92, 0.47, 3.38, 5.25, 0.11, 178.04), strict=True)),
    ("lomaprieta", "model-qft"): dict(zip(J_KEYS, (0.92, 0.41, 3.64, 5.47, 0.11, 283.86), strict=True)),
    ("northridge", "clipped-qft"): dict(zip(J_KEYS, (0.73, 0.52, 6.27, 5.94, 0.11, 202.37), strict=True)),
    ("northridge", "model-qft"): dict(zip(J_KEYS, (0.64, 0.42, 4.76, 5.06, 0.11, 302.42), strict=True)),
}
EARTHQUAKE_NAMES = {"elcentro": "El Centro", "lomaprieta": "Loma Prieta", "northridge": "Northridge"}


def earthquake_of(record: str | None) -> str | None:
    """Which Table 2 earthquake a record name belongs to (built-in names and file names), or None
    (the same rules as the browser's ``earthquakeOf``)."""
    r = str(record or "").lower()
    if re.search(r"elcentro|elc|impvall|ielc", r):
        return "elcentro"
    if re.search(r"loma|lomap", r):
        return "lomaprieta"
    if re.search(r"northr|sylmar", r):
        return "northridge"
    return None


def paper_values(record: str | None, controller: str | None) -> dict[str, float] | None:
    """The paper's J1..J6 for a record and controller, or None."""
    eq = earthquake_of(record)
    return PAPER_TABLE2.get((eq, controller)) if eq else None
