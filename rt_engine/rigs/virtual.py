"""The virtual rig: the MR damper + actuator + compensator simulated in the engine through the
core's single step function (``rt_engine.core.hybrid.Stepper``), so a paced run gives exactly the
numbers of ``qftlab simulate``. Realism settings (LVDT/load-cell noise, A/D, extra delay) are
physics parameters of the run (``SimulationParams.realism``)."""

from __future__ import annotations

import numpy as np

from rt_engine.rigs.base import Rig, RigSetup

__all__ = ["VirtualRig"]


class VirtualRig(Rig):
    """In-engine simulated substructure (not hardware: fast mode allowed, no envelope check)."""

    kind = "virtual"
    hardware = False

    def __init__(self, name: str = "virtual", limits=None):
        super().__init__(name, limits)
        self.stepper = None

    def prepare(self, setup: RigSetup) -> None:
        from rt_engine.core.hybrid import Stepper

        warm = Stepper(setup.params, setup.ag[:3])   # load the compiled kernel before the loop
        warm.step(np.zeros_like(warm.initial_row))
        self.stepper = Stepper(setup.params, setup.ag)

    def initial_row(self, row: np.ndarray) -> None:
        row[:] = self.stepper.initial_row

    def step(self, k: int, row: np.ndarray) -> None:
        self.stepper.step(row)

    def counters(self) -> dict:
        return {"steps": 0 if self.stepper is None else self.stepper.k}
