"""The one interface every rig driver implements, and plugin discovery.

A rig is the physical substructure (MR damper on its actuator) or a stand-in for it. Drivers are
found through the ``qftlab.rigs`` entry-point group, so a lab adds e.g. an NI-DAQmx driver in its
own package without forking::

    [project.entry-points."qftlab.rigs"]
    daq = "mylab.rigs:DaqRig"

On the command line a rig is named ``KIND``, ``NAME=KIND`` or ``NAME=KIND:ARG`` (e.g.
``net1=network:127.0.0.1:9100``); ``ARG`` is passed to the driver's ``from_arg``.
"""

from __future__ import annotations

import importlib.metadata
import re
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from rt_engine.core.safety import Limits

__all__ = ["Rig", "RigSetup", "RigTrip", "RigError", "rig_classes", "make_rig", "parse_rig_list"]

ENTRY_POINT_GROUP = "qftlab.rigs"
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")


class RigError(ValueError):
    """A rig that cannot be made or set up (bad argument, unknown kind, unreachable...)."""


class RigTrip(Exception):
    """Raised by `Rig.step` when the rig trips the run (``code`` as in `rt_engine.core.safety.Trip`).
    ``row_written``: the step's row was written before the trip and is kept as a sample."""

    def __init__(self, code: str, reason: str, row_written: bool = False):
        super().__init__(reason)
        self.code = code
        self.reason = reason
        self.row_written = row_written


@dataclass
class RigSetup:
    """What a rig gets before a run: the physics parameters, the ground acceleration at the loop
    step (one value per sample row, ``len(ag) == n_steps + 1``), and the effective limits."""

    params: Any            # rt_engine.core.params.SimulationParams
    ag: np.ndarray
    n_steps: int
    limits: Limits


class Rig(ABC):
    """A rig driver. Life cycle per run: ``prepare`` -> ``initial_row`` -> ``step`` x n ->
    ``safe_stop`` (only on a trip) -> ``finish``; ``close`` when the engine exits.

    ``step`` runs in the paced loop thread: it must not allocate large objects, log, or block
    longer than the step allows. It writes the full sample row (``rt_engine.core.channels`` order).
    """

    kind: ClassVar[str] = "?"
    hardware: ClassVar[bool] = False   # hardware rigs run realtime only and get the envelope check

    def __init__(self, name: str, limits: Limits | None = None):
        self.name = name
        self.limits = limits or Limits()
        self.rtt_ns = -1   # round trip of the last step (ns), -1 when not applicable
        # time.monotonic_ns when the rig confirmed its safe state in the last safe_stop (a rig that
        # answers, e.g. the network rig's first acknowledged HOLD); None: safe once safe_stop returns
        self.safe_ns: int | None = None

    @classmethod
    def from_arg(cls, name: str, arg: str | None) -> Rig:
        """Make the rig from its command-line argument (the part after ``KIND:``)."""
        if arg:
            raise RigError(f"rig {name}: kind {cls.kind!r} takes no argument, got {arg!r}")
        return cls(name)

    def describe(self) -> dict:
        """What the engine advertises to the backend (contract section 3)."""
        return {"name": self.name, "kind": self.kind, "hardware": self.hardware,
                "limits": self.limits.to_dict()}

    @abstractmethod
    def prepare(self, setup: RigSetup) -> None:
        """Arm the rig for a run (build the physics, open the session)."""

    @abstractmethod
    def initial_row(self, row: np.ndarray) -> None:
        """Write sample row 0 (the state at t = 0)."""

    @abstractmethod
    def step(self, k: int, row: np.ndarray) -> None:
        """Advance one loop step to sample ``k`` (1-based) and write its row; raise `RigTrip`."""

    def resume_after_loop(self, last_row: np.ndarray, next_step: int) -> None:  # noqa: B027
        """The loop ran in another process, which died after publishing ``last_row`` (``next_step``
        may already have been sent to the rig): bring this copy of the driver in line so that
        the rig takes the ``safe_stop`` and ``finish`` that follow. Default: nothing to do."""

    def safe_stop(self, estop: bool = False) -> None:  # noqa: B027 - optional hook
        """Voltage 0 and actuator hold (``estop``: the trip was an e-stop). Must not raise."""

    def finish(self) -> None:  # noqa: B027 - optional hook
        """End the run's session (after completion or after ``safe_stop``)."""

    def counters(self) -> dict:
        """Per-run diagnostic counters stored with the telemetry."""
        return {}

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release the rig's resources."""


def rig_classes() -> dict[str, type[Rig]]:
    """The installed rig drivers: entry-point name -> class."""
    out = {}
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        out[ep.name] = ep
    return out


def make_rig(text: str) -> Rig:
    """Make one rig from ``KIND``, ``NAME=KIND`` or ``NAME=KIND:ARG``.

    Raises
    ------
    RigError
        Unknown kind, bad name, or a bad driver argument.
    """
    name, sep, rest = text.partition("=")
    if not sep:
        rest = name
    kind, _, arg = rest.partition(":")
    if not sep:
        name = kind
    if not _NAME_RE.match(name):
        raise RigError(f"rig {text!r}: bad name {name!r} (letters, digits, _ and -, starting with a letter)")
    eps = rig_classes()
    if kind not in eps:
        raise RigError(f"rig {text!r}: unknown kind {kind!r} (installed: {', '.join(sorted(eps)) or 'none'})")
    try:
        cls = eps[kind].load()
    except Exception as exc:  # a broken plugin must say so, not crash the engine
        raise RigError(f"rig kind {kind!r}: driver failed to load: {exc}") from exc
    return cls.from_arg(name, arg or None)


def parse_rig_list(text: str) -> list[Rig]:
    """Make the rigs of a comma-separated list (see `make_rig`); names must be unique."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise RigError("--rig: no rig given")
    rigs = [make_rig(t) for t in items]
    names = [r.name for r in rigs]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise RigError(f"--rig: duplicate rig name(s) {', '.join(sorted(dup))}")
    return rigs
