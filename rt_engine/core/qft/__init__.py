"""QFT design toolbox: uncertain plants and templates, closed-form Horowitz–Sidi bounds, loop
analysis, interactive and automatic loop shaping, closed-loop validation.

Pure library (numpy/scipy/control/numba). The one JSON entry point is
:func:`rt_engine.core.qft.design.evaluate_design`.
"""

from rt_engine.core.qft.controller import Zpk
from rt_engine.core.qft.design import evaluate_design, parse_description
from rt_engine.core.qft.plant import DesignError
from rt_engine.core.qft.presets import PRESETS, preset

__all__ = ["evaluate_design", "parse_description", "DesignError", "Zpk", "PRESETS", "preset"]
