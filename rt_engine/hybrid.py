"""The ONE step function of the coupled system (structure + MR damper + actuator + compensator +
controller), numba-compiled, used by the batch simulator and by the engine's paced loop.

State vector ``x`` (21 continuous states, fixed-step RK4)::

    0:6  building [x1 x2 x3 v1 v2 v3] (relative)   6 z (Bouc-Wen)   7 u_f (Eq 11)   8 w (G_t V)
    9:12 G_ff,V0   12:15 G_ff,Vmax   15:18 G_xu,V0   18:21 G_xu,Vmax

followed in the same float64 array by the held voltage, the held load-cell error, two delay
rings and the discrete controller state. A step k -> k+1: RK4 over [t_k, t_k+Ts] with the
voltage held and the ground acceleration linearly interpolated at the half step; then the
sample at t_{k+1}: measurements (load cell with the voltage held over the step just ended,
LVDT, building state; noise and A/D applied), one controller update, the law, and the row
written in ``rt_engine.channels`` order. A row is "what the loop sees at t_k and commands for
[t_k, t_k+Ts]".

For external rigs the same derivative code is split: :class:`PartitionedStepper` (building +
controller, measured force held) and :class:`Substructure` (compensator + actuator + damper).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rt_engine.channels import CHANNEL_INDEX, N_CHANNELS
from rt_engine.control.laws import (
    LAW_CLIPPED,
    LAW_CODES,
    LAW_MODEL,
    LAW_PASSIVE,
    clipped_voltage,
    model_voltage,
)
from rt_engine.model.actuator import state_space_blocks
from rt_engine.model.damper import bw_force, bw_zdot, filter_udot
from rt_engine.params import SimulationParams

__all__ = ["Stepper", "PartitionedStepper", "Substructure", "StepperError", "N_X", "run_steps"]

N_X = 21
# float parameter vector P
(P_SL, P_SF, P_VPASS, P_SC, P_FB, P_COUP, P_C12, P_K12, P_VMAX, P_Z0, P_TAUT, P_WGAIN, P_DT,
 P_LVN, P_LCN, P_LVR, P_LCR, P_DD, P_AA, P_AB, N_P) = range(21)
# int parameter vector IP
IP_LAW, IP_ATT, IP_BITS, IP_DELAY, IP_SEED, N_IP = range(6)
# extra state slots after x
S_V, S_FE = N_X, N_X + 1

(C_T, C_AG, C_X1, C_X2, C_X3, C_V1, C_V2, C_V3, C_A1, C_A2, C_A3, C_XPD, C_XPC, C_XP, C_VP, C_VC, C_UF,
 C_FDES, C_FD, C_F, C_Z) = (CHANNEL_INDEX[n] for n in (
    "t", "ag", "x1", "x2", "x3", "v1", "v2", "v3", "a1", "a2", "a3", "xp_des", "xp_cmd", "xp", "vp",
    "v_cmd", "u_f", "f_des", "f_d", "F", "z"))


class StepperError(ValueError):
    """Bad input to a stepper (ground motion, state, stepping past the end)."""


# ---------------------------------------------------------------------------------------------
# derivative code (shared by all three interfaces)
@njit(cache=True)
def _chain(x, d, V, P, bw, bA, bB, bC, bD, dx):
    """Rig derivatives into dx[6:21]; returns (f_d, u, x_p, v_p)."""
    w = x[8]
    y0 = bD[0] * d
    ym = bD[1] * d
    for i in range(3):
        y0 += bC[0, i] * x[9 + i]
        ym += bC[1, i] * x[12 + i]
    u = y0 + (ym - y0) * w
    for b in range(4):
        o = 9 + 3 * b
        inp = d if b < 2 else u
        for i in range(3):
            acc = bB[b, i] * inp
            for j in range(3):
                acc += bA[b, i, j] * x[o + j]
            dx[o + i] = acc
    xa = 0.0
    xm = 0.0
    xad = 0.0
    xmd = 0.0
    for i in range(3):
        xa += bC[2, i] * x[15 + i]
        xm += bC[3, i] * x[18 + i]
        xad += bC[2, i] * dx[15 + i]
        xmd += bC[3, i] * dx[18 + i]
    wd = (P[P_WGAIN] * V - w) / P[P_TAUT]
    xp = xa + (xm - xa) * w
    vp = xad + (xmd - xad) * w + (xm - xa) * wd
    dx[6] = bw_zdot(vp, x[6], bw)
    dx[7] = filter_udot(x[7], V, bw)
    dx[8] = wd
    return bw_force(xp, vp, x[6], x[7], bw), u, xp, vp


@njit(cache=True)
def _building(x, F, ag, Ab, Bb, Eb, dx):
    # A = [[0, I], [-M^-1 K, -M^-1 C]] (Building.state_space): the top half is x' = v.
    for i in range(3):
        dx[i] = x[3 + i]
    for i in range(3, 6):
        acc = Bb[i] * F + Eb[i] * ag
        for j in range(6):
            acc += Ab[i, j] * x[j]
        dx[i] = acc


@njit(cache=True)
def _coupled(x, ag, V, d, fe, P, IP, bw, Ab, Bb, Eb, bA, bB, bC, bD, dx):
    if IP[IP_ATT]:
        fd = _chain(x, d, V, P, bw, bA, bB, bC, bD, dx)[0]
        F = P[P_SF] * (fd + fe)
    else:
        for i in range(6, N_X):
            dx[i] = 0.0
        F = 0.0
    _building(x, F, ag, Ab, Bb, Eb, dx)


# ---------------------------------------------------------------------------------------------
# measurement imperfections: counter-based noise (depends on (seed, k, channel) only)
@njit(cache=True)
def _mix(z):
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def _normal(seed, k, ch):
    gold = np.uint64(0x9E3779B97F4A7C15)
    s = _mix(np.uint64(seed) * gold + _mix(np.uint64(k) * np.uint64(8) + np.uint64(ch) + gold))
    s2 = _mix(s + gold)
    u1 = (float(s >> np.uint64(11)) + 0.5) * 1.1102230246251565e-16
    u2 = float(s2 >> np.uint64(11)) * 1.1102230246251565e-16
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True)
def _quantise(v, rng, bits):
    if bits <= 0:
        return v
    q = 2.0 * rng / 2.0 ** bits
    m = round(v / q) * q
    return min(max(m, -rng), rng)


@njit(cache=True)
def _measure(xp, fd, k, P, IP):
    xm = xp
    fm = fd
    if P[P_LVN] > 0.0:
        xm += P[P_LVN] * _normal(IP[IP_SEED], k, 1)
    if P[P_LCN] > 0.0:
        fm += P[P_LCN] * _normal(IP[IP_SEED], k, 0)
    return _quantise(xm, P[P_LVR], IP[IP_BITS]), _quantise(fm, P[P_LCR], IP[IP_BITS])


# ---------------------------------------------------------------------------------------------
@njit(cache=True)
def _law(S, k, f_meas, P, IP, Ad, Bd, Cd, work):
    """One controller update and the law; returns (v_cmd, f_des)."""
    law = IP[IP_LAW]
    if law == LAW_PASSIVE:
        return P[P_VPASS], 0.0
    if law != LAW_CLIPPED and law != LAW_MODEL:
        return 0.0, 0.0
    nc = Bd.shape[0]
    o = S.shape[0] - nc
    e = S[0]
    y = P[P_DD] * e
    for i in range(nc):
        y += Cd[i] * S[o + i]
    tmp = work
    for i in range(nc):
        acc = Bd[i] * e
        for j in range(nc):
            acc += Ad[i, j] * S[o + j]
        tmp[i] = acc
    for i in range(nc):
        S[o + i] = tmp[i]
    if law == LAW_CLIPPED:
        return clipped_voltage(y, S[1], S[4], f_meas, P[P_SC], P[P_FB], P[P_COUP], P[P_C12], P[P_K12],
                               P[P_SF], P[P_VMAX])
    return model_voltage(y, S[3], S[1], S[4], P[P_FB], P[P_COUP], P[P_C12], P[P_K12], P[P_SF], P[P_Z0],
                         P[P_AA], P[P_AB], P[P_VMAX])


@njit(cache=True)
def _ring(S, k, D):
    """Offsets of the two delay rings (length D+2 each) in S."""
    L = D + 2
    return S_FE + 1, S_FE + 1 + L, L


@njit(cache=True)
def _delayed(S, k, D, which):
    if k < 0:
        return 0.0
    o_d, o_v, L = _ring(S, k, D)
    return S[(o_d if which == 0 else o_v) + k % L]


@njit(cache=True)
def _stage_d(x, S, k, D, theta, P):
    if D == 0:
        return x[0] / P[P_SL]
    a = _delayed(S, k - D, D, 0)
    b = _delayed(S, k - D + 1, D, 0)
    return a + theta * (b - a)


@njit(cache=True)
def _sample(S, K, ag, P, IP, bw, Ab, Bb, Eb, bA, bB, bC, bD, Ad, Bd, Cd, row, dx, lw):
    """Measure at t_k, command for [t_k, t_k+Ts], write the row (coupled system)."""
    k = K[0]
    D = IP[IP_DELAY]
    x = S  # the first N_X entries of S are the continuous state
    d = _stage_d(x, S, k, D, 0.0, P)
    V_prev = S[S_V]
    att = IP[IP_ATT]
    if att:
        fd, u, xp, vp = _chain(x, d, V_prev, P, bw, bA, bB, bC, bD, dx)
    else:
        fd, u, xp, vp = 0.0, 0.0, 0.0, 0.0
    xp_m, f_m = _measure(xp, fd, k, P, IP)
    if not att:
        xp_m, f_m = 0.0, 0.0
    F = P[P_SF] * f_m
    _building(x, F, ag[k], Ab, Bb, Eb, dx)
    v_cmd, f_des = _law(S, k, f_m, P, IP, Ad, Bd, Cd, lw)
    if D > 0:
        o_d, o_v, L = _ring(S, k, D)
        S[o_d + k % L] = x[0] / P[P_SL]
        S[o_v + k % L] = v_cmd
        S[S_V] = _delayed(S, k - D, D, 1)
    else:
        S[S_V] = v_cmd
    S[S_FE] = f_m - fd
    row[C_T] = k * P[P_DT]
    row[C_AG] = ag[k]
    for i in range(6):
        row[C_X1 + i] = x[i]
    for i in range(3):
        row[C_A1 + i] = dx[3 + i] + ag[k]
    row[C_XPD] = x[0] / P[P_SL]
    row[C_XPC] = u
    row[C_XP] = xp_m
    row[C_VP] = vp
    row[C_VC] = v_cmd
    row[C_UF] = x[7]
    row[C_FDES] = f_des
    row[C_FD] = f_m
    row[C_F] = F
    row[C_Z] = x[6]


@njit(cache=True)
def step_kernel(S, K, ag, P, IP, bw, Ab, Bb, Eb, bA, bB, bC, bD, Ad, Bd, Cd, row, work):
    """Advance the coupled system one step (RK4) and write the sample row at the new time.

    ``work`` is scratch of shape (7, max(N_X, controller order)).
    """
    k = K[0]
    h = P[P_DT]
    D = IP[IP_DELAY]
    V = S[S_V]
    fe = S[S_FE]
    a0 = ag[k]
    a1 = ag[k + 1]
    am = 0.5 * (a0 + a1)
    x = S  # the first N_X entries of S are the continuous state
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    _coupled(x, a0, V, _stage_d(x, S, k, D, 0.0, P), fe, P, IP, bw, Ab, Bb, Eb, bA, bB, bC, bD, k1)
    for i in range(N_X):
        xs[i] = x[i] + 0.5 * h * k1[i]
    _coupled(xs, am, V, _stage_d(xs, S, k, D, 0.5, P), fe, P, IP, bw, Ab, Bb, Eb, bA, bB, bC, bD, k2)
    for i in range(N_X):
        xs[i] = x[i] + 0.5 * h * k2[i]
    _coupled(xs, am, V, _stage_d(xs, S, k, D, 0.5, P), fe, P, IP, bw, Ab, Bb, Eb, bA, bB, bC, bD, k3)
    for i in range(N_X):
        xs[i] = x[i] + h * k3[i]
    _coupled(xs, a1, V, _stage_d(xs, S, k, D, 1.0, P), fe, P, IP, bw, Ab, Bb, Eb, bA, bB, bC, bD, k4)
    for i in range(N_X):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    K[0] = k + 1
    _sample(S, K, ag, P, IP, bw, Ab, Bb, Eb, bA, bB, bC, bD, Ad, Bd, Cd, row, work[5], work[6])


@njit(cache=True)
def run_steps(S, K, n, ag, P, IP, bw, Ab, Bb, Eb, bA, bB, bC, bD, Ad, Bd, Cd, out, work):
    """``n`` calls of :func:`step_kernel`, row i into ``out[i]`` (the batch simulator's loop)."""
    for i in range(n):
        step_kernel(S, K, ag, P, IP, bw, Ab, Bb, Eb, bA, bB, bC, bD, Ad, Bd, Cd, out[i], work)


# ---------------------------------------------------------------------------------------------
# split interface for external rigs
@njit(cache=True)
def _part_sample(S, K, ag, P, IP, Ab, Bb, Eb, Ad, Bd, Cd, f_m, xp_m, extra, row, dx, lw):
    k = K[0]
    x = S  # the first N_X entries of S are the continuous state
    F = P[P_SF] * f_m
    _building(x, F, ag[k], Ab, Bb, Eb, dx)
    v_cmd, f_des = _law(S, k, f_m, P, IP, Ad, Bd, Cd, lw)
    S[S_V] = v_cmd
    S[S_FE] = f_m
    row[C_T] = k * P[P_DT]
    row[C_AG] = ag[k]
    for i in range(6):
        row[C_X1 + i] = x[i]
    for i in range(3):
        row[C_A1 + i] = dx[3 + i] + ag[k]
    row[C_XPD] = x[0] / P[P_SL]
    row[C_XPC] = extra[0]
    row[C_XP] = xp_m
    row[C_VP] = extra[1]
    row[C_VC] = v_cmd
    row[C_UF] = extra[2]
    row[C_FDES] = f_des
    row[C_FD] = f_m
    row[C_F] = F
    row[C_Z] = extra[3]


@njit(cache=True)
def part_advance(S, K, ag, P, IP, Ab, Bb, Eb, Ad, Bd, Cd, f_m, xp_m, extra, row, work):
    """Building-only RK4 over one step with F = S_F f_m held; then the sample at the new time."""
    k = K[0]
    h = P[P_DT]
    F = P[P_SF] * f_m
    a0 = ag[k]
    a1 = ag[k + 1]
    am = 0.5 * (a0 + a1)
    x = S  # the first N_X entries of S are the continuous state
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    _building(x, F, a0, Ab, Bb, Eb, k1)
    for i in range(6):
        xs[i] = x[i] + 0.5 * h * k1[i]
    _building(xs, F, am, Ab, Bb, Eb, k2)
    for i in range(6):
        xs[i] = x[i] + 0.5 * h * k2[i]
    _building(xs, F, am, Ab, Bb, Eb, k3)
    for i in range(6):
        xs[i] = x[i] + h * k3[i]
    _building(xs, F, a1, Ab, Bb, Eb, k4)
    for i in range(6):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    K[0] = k + 1
    _part_sample(S, K, ag, P, IP, Ab, Bb, Eb, Ad, Bd, Cd, f_m, xp_m, extra, row, work[5], work[6])


@njit(cache=True)
def _rig_deriv(x, d, V, P, bw, bA, bB, bC, bD, dx):
    return _chain(x, d, V, P, bw, bA, bB, bC, bD, dx)


@njit(cache=True)
def sub_step(S, K, P, IP, bw, bA, bB, bC, bD, d_cmd, v_cmd, out, work):
    """Rig physics over one step with the (delayed) commands held; measured outputs into ``out``:
    ``[xp_cmd, xp, vp, f_d, u_f, z]``."""
    k = K[0]
    h = P[P_DT]
    D = IP[IP_DELAY]
    if D > 0:
        o_d, o_v, L = _ring(S, k, D)
        S[o_d + k % L] = d_cmd
        S[o_v + k % L] = v_cmd
        d = _delayed(S, k - D, D, 0)
        V = _delayed(S, k - D, D, 1)
    else:
        d = d_cmd
        V = v_cmd
    x = S  # the first N_X entries of S are the continuous state
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    _rig_deriv(x, d, V, P, bw, bA, bB, bC, bD, k1)
    for i in range(6, N_X):
        xs[i] = x[i] + 0.5 * h * k1[i]
    _rig_deriv(xs, d, V, P, bw, bA, bB, bC, bD, k2)
    for i in range(6, N_X):
        xs[i] = x[i] + 0.5 * h * k2[i]
    _rig_deriv(xs, d, V, P, bw, bA, bB, bC, bD, k3)
    for i in range(6, N_X):
        xs[i] = x[i] + h * k3[i]
    _rig_deriv(xs, d, V, P, bw, bA, bB, bC, bD, k4)
    for i in range(6, N_X):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    K[0] = k + 1
    fd, u, xp, vp = _rig_deriv(x, d, V, P, bw, bA, bB, bC, bD, work[5])
    xp_m, f_m = _measure(xp, fd, k + 1, P, IP)
    out[0] = u
    out[1] = xp_m
    out[2] = vp
    out[3] = f_m
    out[4] = x[7]
    out[5] = x[6]


# ---------------------------------------------------------------------------------------------
# Python side: flat arrays from the parameters, and the three stepper objects
class _Model:
    """The flat float64 arrays the kernels take, built once from SimulationParams."""

    def __init__(self, params: SimulationParams):
        if not isinstance(params, SimulationParams):
            raise StepperError(f"params: must be SimulationParams, got {type(params).__name__}")
        self.params = params
        b = params.building()
        self.Ab, self.Bb, self.Eb = (np.ascontiguousarray(a) for a in b.state_space())
        blocks = state_space_blocks(params.actuator)
        self.bA, self.bB, self.bC, self.bD = (np.ascontiguousarray(a) for a in blocks)
        self.bw = params.damper.as_array()
        ctrl = params.effective_controller()
        if ctrl is None:
            self.Ad, self.Bd, self.Cd, dd = np.zeros((0, 0)), np.zeros(0), np.zeros(0), 0.0
        else:
            dc = ctrl.discretise(params.dt, params.discretisation)
            self.Ad, self.Bd, self.Cd, dd = (np.ascontiguousarray(dc.Ad), np.ascontiguousarray(dc.Bd),
                                             np.ascontiguousarray(dc.Cd), dc.Dd)
        law, r = params.law, params.realism
        P = np.zeros(N_P)
        P[P_SL], P[P_SF], P[P_VPASS], P[P_SC] = params.s_l, params.s_f, params.passive_voltage(), law.sc
        P[P_FB], P[P_COUP], P[P_C12], P[P_K12] = law.feedback_sign, float(law.coupling), law.c12, law.k12
        P[P_VMAX], P[P_Z0], P[P_TAUT] = law.vmax, law.z0, params.actuator.tau_t
        P[P_WGAIN], P[P_DT], P[P_DD] = 1.0 / params.actuator.vmax, params.dt, dd
        P[P_LVN], P[P_LCN] = r.lvdt_noise_m, r.loadcell_noise_n
        P[P_LVR], P[P_LCR] = r.lvdt_range_m, r.loadcell_range_n
        P[P_AA], P[P_AB] = params.damper.alpha_a, params.damper.alpha_b
        self.P = P
        IP = np.zeros(N_IP, dtype=np.int64)
        IP[IP_LAW] = LAW_CODES[params.controller]
        IP[IP_ATT] = int(params.controller != "uncontrolled")
        IP[IP_BITS] = r.adc_bits or 0
        IP[IP_DELAY] = r.extra_delay_steps
        IP[IP_SEED] = r.seed
        self.IP = IP
        self.n_state = N_X + 2 + 2 * (r.extra_delay_steps + 2) + self.Bd.shape[0]


def _work(m: _Model) -> np.ndarray:
    """Scratch: 4 RK4 stages, a stage state, a derivative and the controller update."""
    return np.zeros((7, max(N_X, m.Bd.shape[0])))


def _check_ag(ag) -> np.ndarray:
    try:
        a = np.ascontiguousarray(ag, dtype=np.float64)
    except (TypeError, ValueError):
        raise StepperError("ag: must be a 1-D array of numbers (m/s^2 at the loop step)") from None
    if a.ndim != 1 or a.size < 2:
        raise StepperError(f"ag: must be a 1-D array with at least 2 samples, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise StepperError(f"ag: sample {int(np.argmin(np.isfinite(a)))} is NaN or infinite")
    return a


def _row_buffer(row_out) -> np.ndarray:
    if not (isinstance(row_out, np.ndarray) and row_out.dtype == np.float64
            and row_out.shape == (N_CHANNELS,)):
        raise StepperError(f"row_out: must be a float64 array of shape ({N_CHANNELS},)")
    return row_out


class Stepper:
    """The coupled system advanced one loop step at a time.

    Parameters
    ----------
    params : SimulationParams
    ag : array_like
        Ground acceleration at the loop step (m/s^2), ``n_steps + 1`` samples.

    Notes
    -----
    ``initial_row`` is the sample at t = 0; each :meth:`step` advances one Ts and writes the
    sample at the new time. ``run(out)`` calls the same kernel in a compiled loop.
    """

    def __init__(self, params: SimulationParams, ag):
        self._m = _Model(params)
        self.params = params
        self.ag = _check_ag(ag)
        self.n_steps = self.ag.size - 1
        self.S = np.zeros(self._m.n_state)
        self.K = np.zeros(1, dtype=np.int64)
        self._work = _work(self._m)
        self.initial_row = np.zeros(N_CHANNELS)
        m = self._m
        _sample(self.S, self.K, self.ag, m.P, m.IP, m.bw, m.Ab, m.Bb, m.Eb, m.bA, m.bB, m.bC, m.bD,
                m.Ad, m.Bd, m.Cd, self.initial_row, self._work[5], self._work[6])

    @property
    def k(self) -> int:
        """Index of the current sample (steps taken)."""
        return int(self.K[0])

    @property
    def state(self) -> tuple[np.ndarray, int]:
        """A copy of the full state (float vector, step index); restore with :meth:`set_state`."""
        return self.S.copy(), int(self.K[0])

    def set_state(self, state: tuple[np.ndarray, int]) -> None:
        """Restore a state taken from :attr:`state`."""
        S, k = state
        if np.shape(S) != self.S.shape or not 0 <= int(k) <= self.n_steps:
            raise StepperError("state: does not belong to this stepper")
        self.S[:] = S
        self.K[0] = int(k)

    def _remaining(self, n: int) -> None:
        if self.K[0] + n > self.n_steps:
            raise StepperError(f"step: the record ends at step {self.n_steps}")

    def step(self, row_out: np.ndarray) -> None:
        """Advance one step and write the sample row (``rt_engine.channels`` order) into ``row_out``."""
        self._remaining(1)
        m = self._m
        step_kernel(self.S, self.K, self.ag, m.P, m.IP, m.bw, m.Ab, m.Bb, m.Eb, m.bA, m.bB, m.bC, m.bD,
                    m.Ad, m.Bd, m.Cd, _row_buffer(row_out), self._work)

    def run(self, out: np.ndarray) -> None:
        """Advance ``len(out)`` steps in the compiled loop, row i into ``out[i]``."""
        if not (isinstance(out, np.ndarray) and out.dtype == np.float64 and out.ndim == 2
                and out.shape[1] == N_CHANNELS and out.flags.c_contiguous):
            raise StepperError(f"out: must be a C-contiguous float64 array (n, {N_CHANNELS})")
        self._remaining(out.shape[0])
        m = self._m
        run_steps(self.S, self.K, out.shape[0], self.ag, m.P, m.IP, m.bw, m.Ab, m.Bb, m.Eb, m.bA, m.bB, m.bC,
                  m.bD, m.Ad, m.Bd, m.Cd, out, self._work)


class PartitionedStepper:
    """Structure + controller side of a hybrid test with an external rig.

    Per step: ``xp_des, v_cmd = ps.command()``; send them to the rig; with its measurements at
    the end of the step call ``ps.advance(xp_meas, f_meas, row_out)``, which integrates the
    building over the step with ``F = S_F f_meas`` held and computes the next command.

    Parameters
    ----------
    params : SimulationParams
        Realism settings are not applied here (the rig's measurements are what they are).
    ag : array_like
        Ground acceleration at the loop step (m/s^2).
    """

    def __init__(self, params: SimulationParams, ag):
        self._m = _Model(params)
        self.params = params
        self.ag = _check_ag(ag)
        self.n_steps = self.ag.size - 1
        self.S = np.zeros(self._m.n_state)
        self.K = np.zeros(1, dtype=np.int64)
        self._work = _work(self._m)
        self._extra = np.zeros(4)
        self.initial_row = np.zeros(N_CHANNELS)
        m = self._m
        _part_sample(self.S, self.K, self.ag, m.P, m.IP, m.Ab, m.Bb, m.Eb, m.Ad, m.Bd, m.Cd, 0.0, 0.0,
                     self._extra, self.initial_row, self._work[5], self._work[6])

    @property
    def k(self) -> int:
        """Index of the current sample."""
        return int(self.K[0])

    def command(self) -> tuple[float, float]:
        """(desired piston displacement m, damper voltage V) for the coming step."""
        return float(self.S[0] / self._m.P[P_SL]), float(self.S[S_V])

    def advance(self, xp_meas: float, f_meas: float, row_out: np.ndarray,
                rig: tuple[float, float, float, float] | None = None) -> None:
        """Integrate the building over one step with the measured force held; write the row.

        Parameters
        ----------
        xp_meas : float
            Measured piston displacement (m) at the end of the step.
        f_meas : float
            Measured damper force (N, damper scale) at the end of the step.
        row_out : ndarray, shape (N_CHANNELS,)
        rig : tuple, optional
            ``(xp_cmd, vp, u_f, z)`` reported by the rig for the row (0 if unknown).
        """
        for name, v in (("xp_meas", xp_meas), ("f_meas", f_meas)):
            if not math.isfinite(v):
                raise StepperError(f"{name}: must be finite, got {v!r}")
        if self.K[0] + 1 > self.n_steps:
            raise StepperError(f"advance: the record ends at step {self.n_steps}")
        self._extra[:] = rig if rig is not None else 0.0
        m = self._m
        part_advance(self.S, self.K, self.ag, m.P, m.IP, m.Ab, m.Bb, m.Eb, m.Ad, m.Bd, m.Cd, float(f_meas),
                     float(xp_meas), self._extra, _row_buffer(row_out), self._work)

    def advance_structure(self, f_meas: float, xp_meas: float, row_out: np.ndarray) -> None:
        """docs/contracts.md spelling of :meth:`advance` (force first)."""
        self.advance(xp_meas, f_meas, row_out)


class Substructure:
    """The physical substructure (compensator + actuator + MR damper + voltage filter) alone.

    Used by the rig emulator and the engine's virtual rig. Realism settings (noise, A/D,
    transport delay of the commands) are applied here.

    Parameters
    ----------
    params : SimulationParams
    """

    def __init__(self, params: SimulationParams):
        self._m = _Model(params)
        self.params = params
        self.S = np.zeros(self._m.n_state)
        self.K = np.zeros(1, dtype=np.int64)
        self._work = _work(self._m)
        self._out = np.zeros(6)

    @property
    def k(self) -> int:
        """Steps taken."""
        return int(self.K[0])

    def reset(self) -> None:
        """Back to rest (all states zero)."""
        self.S[:] = 0.0
        self.K[0] = 0

    def step(self, xp_des: float, v_cmd: float) -> tuple[float, float, float, float, float, float]:
        """Run the rig over one Ts with the commands held.

        Parameters
        ----------
        xp_des : float
            Desired piston displacement (m).
        v_cmd : float
            Damper voltage (V), clipped to [0, law.vmax].

        Returns
        -------
        tuple
            ``(xp_cmd, xp, vp, f_d, u_f, z)`` at the end of the step: compensator output (m),
            measured piston displacement (m), velocity (m/s), measured force (N), filtered
            voltage (V) and Bouc-Wen z.
        """
        for name, v in (("xp_des", xp_des), ("v_cmd", v_cmd)):
            if not math.isfinite(v):
                raise StepperError(f"{name}: must be finite, got {v!r}")
        v = min(max(float(v_cmd), 0.0), self.params.law.vmax)
        m = self._m
        sub_step(self.S, self.K, m.P, m.IP, m.bw, m.bA, m.bB, m.bC, m.bD, float(xp_des), v, self._out,
                 self._work)
        o = self._out
        return float(o[0]), float(o[1]), float(o[2]), float(o[3]), float(o[4]), float(o[5])
