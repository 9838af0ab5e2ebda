"""QFT design toolbox: uncertain plants and templates, closed-form Horowitz–Sidi bounds, loop
analysis, interactive and automatic loop shaping, closed-loop validation.

Pure library (numpy/scipy/control/numba). The one JSON entry point is
:func:`rt_engine.qft.design.evaluate_design`.
"""

from rt_engine.qft.controller import Zpk
from rt_engine.qft.design import evaluate_design, parse_description
from rt_engine.qft.plant import DesignError
from rt_engine.qft.presets import PRESETS, preset

__all__ = ["evaluate_design", "parse_description", "DesignError", "Zpk", "PRESETS", "preset"]
