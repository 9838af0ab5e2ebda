"""The signals recorded at every loop step: one fixed channel order shared by the simulator,
the engine's sample stream, the backend's storage, the CSV export and the browser.

A sample row is a float64 vector of ``len(CHANNELS)`` values in this order.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Channel", "CHANNELS", "CHANNEL_NAMES", "CHANNEL_INDEX", "N_CHANNELS", "csv_header"]


@dataclass(frozen=True)
class Channel:
    name: str
    unit: str
    description: str


CHANNELS: tuple[Channel, ...] = (
    Channel("t", "s", "time since the start of the record"),
    Channel("ag", "m/s^2", "ground acceleration (scaled record)"),
    Channel("x1", "m", "floor 1 displacement relative to the ground (x1r)"),
    Channel("x2", "m", "floor 2 displacement relative to the ground"),
    Channel("x3", "m", "floor 3 displacement relative to the ground"),
    Channel("v1", "m/s", "floor 1 velocity relative to the ground"),
    Channel("v2", "m/s", "floor 2 velocity relative to the ground"),
    Channel("v3", "m/s", "floor 3 velocity relative to the ground"),
    Channel("a1", "m/s^2", "floor 1 absolute acceleration"),
    Channel("a2", "m/s^2", "floor 2 absolute acceleration"),
    Channel("a3", "m/s^2", "floor 3 absolute acceleration"),
    Channel("xp_des", "m", "desired piston displacement d = x1/S_L"),
    Channel("xp_cmd", "m", "commanded piston displacement (compensator output u)"),
    Channel("xp", "m", "measured piston displacement (LVDT)"),
    Channel("vp", "m/s", "piston velocity"),
    Channel("v_cmd", "V", "commanded damper voltage"),
    Channel("u_f", "V", "filtered damper voltage u (Eq 11)"),
    Channel("f_des", "N", "desired damper force (damper scale) from the control law"),
    Channel("f_d", "N", "measured damper force (load cell, damper scale)"),
    Channel("F", "N", "force on the structure F = S_F*f_d"),
    Channel("z", "1", "Bouc-Wen evolutionary variable z"),
)

CHANNEL_NAMES: tuple[str, ...] = tuple(c.name for c in CHANNELS)
CHANNEL_INDEX: dict[str, int] = {c.name: i for i, c in enumerate(CHANNELS)}
N_CHANNELS = len(CHANNELS)


def csv_header(names: tuple[str, ...] | list[str] = CHANNEL_NAMES) -> str:
    """CSV header naming channel and unit, e.g. ``t [s],ag [m/s^2],...``."""
    return ",".join(f"{n} [{CHANNELS[CHANNEL_INDEX[n]].unit}]" for n in names)
