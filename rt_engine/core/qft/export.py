"""Export a controller as text: a python-control snippet, MATLAB ``zpk``/``tf`` lines, or JSON.

``export_controller(controller, fmt)`` takes the controller as the design result gives it
(``{"gain", "zeros", "poles", "delay"}``, complex roots as ``[re, im]``, or ``{"num", "den"}``);
G = 0 (no feedback) exports as the zero transfer function.
"""

from __future__ import annotations

import json

from rt_engine.core.qft.controller import Zpk
from rt_engine.core.qft.plant import DesignError

__all__ = ["EXPORT_FORMATS", "export_controller"]

EXPORT_FORMATS = ("python", "matlab", "json")


def _num(x: float) -> str:
    return repr(float(x))


def _py_root(r: complex) -> str:
    return _num(r.real) if r.imag == 0 else f"complex({_num(r.real)}, {_num(r.imag)})"


def _m_root(r: complex) -> str:
    if r.imag == 0:
        return _num(r.real)
    return f"{_num(r.real)}{'+' if r.imag >= 0 else '-'}{_num(abs(r.imag))}i"


def export_controller(controller, fmt: str, name: str = "G") -> str:
    """The controller as text in one of :data:`EXPORT_FORMATS`.

    Parameters
    ----------
    controller : dict or Zpk
        Root form ``{"gain", "zeros", "poles", "delay"?}`` or ``{"num", "den"}``.
    fmt : {"python", "matlab", "json"}
        ``python``: a snippet building ``control.TransferFunction`` (and the same as ``control.zpk``);
        ``matlab``: ``zpk`` and ``tf`` lines (``InputDelay`` for a delay); ``json``: gain, zeros,
        poles, delay and the polynomial coefficients.
    name : str
        Variable name in the snippets.

    Returns
    -------
    str

    Raises
    ------
    DesignError
        Unknown format or a bad controller (naming the field).
    """
    if fmt not in EXPORT_FORMATS:
        raise DesignError(f"format: must be one of {', '.join(EXPORT_FORMATS)}, got {fmt!r}")
    if not isinstance(name, str) or not name.isidentifier():
        raise DesignError("name: must be an identifier")
    G = controller if isinstance(controller, Zpk) else Zpk.from_json(controller)
    num, den = G.num_den()
    zero = G.gain == 0
    if fmt == "json":
        def enc(r):
            return [float(x.real) if x.imag == 0 else [float(x.real), float(x.imag)] for x in r]
        return json.dumps({"gain": G.gain, "zeros": [] if zero else enc(G.zeros), "poles": enc(G.poles),
                           "delay": G.delay, "num": [0.0] if zero else num.tolist(), "den": den.tolist()},
                          allow_nan=False) + "\n"
    zs = [] if zero else [complex(z) for z in G.zeros]
    ps = [complex(p) for p in G.poles]
    if fmt == "python":
        lines = ["import control", ""]
        if zero:
            lines.append(f"{name} = control.TransferFunction([0.0], [1.0])   # G = 0: no feedback")
        else:
            lines += ["# G(s) = k * prod(s - z) / prod(s - p), s in rad/s",
                      f"{name} = control.TransferFunction({[float(c) for c in num]!r},",
                      f"                              {[float(c) for c in den]!r})",
                      f"{name}_zpk = control.zpk([{', '.join(_py_root(z) for z in zs)}],",
                      f"                     [{', '.join(_py_root(p) for p in ps)}], {_num(G.gain)})"]
        if G.delay:
            lines.append(f"# input delay {G.delay!r} s: e.g. control.pade({G.delay!r}, 4) in series")
        return "\n".join(lines) + "\n"
    delay = f", 'InputDelay', {_num(G.delay)}" if G.delay else ""
    if zero:
        return f"{name} = tf(0{delay});   % G = 0: no feedback\n"
    z_txt, p_txt = " ".join(_m_root(z) for z in zs), " ".join(_m_root(p) for p in ps)
    n_txt, d_txt = " ".join(_num(c) for c in num), " ".join(_num(c) for c in den)
    return (f"% G(s) = k * prod(s - z) / prod(s - p), s in rad/s\n"
            f"{name} = zpk([{z_txt}], [{p_txt}], {_num(G.gain)}{delay});\n"
            f"{name}_tf = tf([{n_txt}], [{d_txt}]{delay});\n")
