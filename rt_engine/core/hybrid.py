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
written in ``rt_engine.core.channels`` order. A row is "what the loop sees at t_k and commands for
[t_k, t_k+Ts]".

For external rigs the same derivative code is split: :class:`PartitionedStepper` (building +
controller, measured force held) and :class:`Substructure` (compensator + actuator + damper).

Speed (docs/model.md, "Measured"): every model constant lives in ONE flat float64 vector ``Q`` at
fixed offsets (``O_*``), the RK4 stages and scratch in ONE flat work vector ``W`` (no array
views, no allocation in a step), the kernels run without reference counting (``_FAST``) and the
whole step (``_advance`` with the derivatives, the sample, the measurement and the law) is inlined
into the two loops that run it (``inline="always"``): as out-of-line calls each passed its eight
arrays as ~56 exploded arguments (inlining them and the sample computing only what it reads of
the rig, ``_chain_out``, gave x0.67-0.78 ns/step; README "Measured figures"). The arithmetic is
that of the generic block-matrix form, operation for operation and in the same order: the
results are bit-identical to it (``tests/core/test_hybrid_speed_equivalence.py`` keeps that form
as a reference; ``tests/core/test_kernel_golden.py`` checks the rows against main's before this).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rt_engine.core.channels import CHANNEL_INDEX, N_CHANNELS
from rt_engine.core.control.laws import (
    LAW_CLIPPED,
    LAW_CODES,
    LAW_MODEL,
    LAW_PASSIVE,
    clipped_voltage,
    model_voltage,
)
from rt_engine.core.model.actuator import state_space_blocks
from rt_engine.core.model.damper import bw_force, bw_zdot, filter_udot
from rt_engine.core.params import SimulationParams

__all__ = ["Stepper", "PartitionedStepper", "Substructure", "StepperError", "N_X", "run_steps"]

N_X = 21
# float parameter vector Q: the scalar parameters first ...
(P_SL, P_SF, P_VPASS, P_SC, P_FB, P_COUP, P_C12, P_K12, P_VMAX, P_Z0, P_TAUT, P_WGAIN, P_DT,
 P_LVN, P_LCN, P_LVR, P_LCR, P_DD, P_AA, P_AB, N_P) = range(21)
# ... then the model matrices, flattened row-major at fixed offsets:
O_AB = N_P            # building A rows 3..5 (3 x 6); rows 0..2 are [0 I] (x' = v)
O_BB = O_AB + 18      # building B rows 3..5
O_EB = O_BB + 3       # building E rows 3..5
O_KA = O_EB + 3       # the four 3rd-order blocks (BLOCK_NAMES order): A (4 x 3 x 3)
O_KB = O_KA + 36      # B (4 x 3)
O_KC = O_KB + 12      # C (4 x 3)
O_KD = O_KC + 12      # D (4)
O_CTRL = O_KD + 4     # controller: Ad (nc x nc), Bd (nc), Cd (nc)
# int parameter vector IP
IP_LAW, IP_ATT, IP_BITS, IP_DELAY, IP_SEED, IP_NC, N_IP = range(7)
# extra state slots after x
S_V, S_FE = N_X, N_X + 1
# work vector W: RK4 stage derivatives k1..k4, the stage state, a derivative, the controller update
W_K, W_XS, W_DX, W_LW = 0, 4 * N_X, 5 * N_X, 6 * N_X

(C_T, C_AG, C_X1, C_X2, C_X3, C_V1, C_V2, C_V3, C_A1, C_A2, C_A3, C_XPD, C_XPC, C_XP, C_VP, C_VC, C_UF,
 C_FDES, C_FD, C_F, C_Z) = (CHANNEL_INDEX[n] for n in (
    "t", "ag", "x1", "x2", "x3", "v1", "v2", "v3", "a1", "a2", "a3", "xp_des", "xp_cmd", "xp", "vp",
    "v_cmd", "u_f", "f_des", "f_d", "F", "z"))


# Every kernel: cached; compiled without the NRT, i.e. without reference counting of array
# arguments (with it, each step made ~60 out-of-line atomic incref/decref calls, several times the
# cost of the arithmetic; nothing here allocates, so nothing needs it); numpy's error model (no
# zero-division branches: every divisor is a validated parameter). No fastmath: IEEE arithmetic
# in source order, so the paced and the compiled loop agree bit for bit.
_FAST = {"cache": True, "error_model": "numpy", "_nrt": False}


class StepperError(ValueError):
    """Bad input to a stepper (ground motion, state, stepping past the end)."""


# ---------------------------------------------------------------------------------------------
# derivative code (shared by all three interfaces). A state lives in x[xo:xo+N_X] (x is S, or W
# for a stage state), a derivative goes to dx[do:do+N_X].
@njit(inline="always", **_FAST)
def _chain(x, xo, d, V, Q, bw, dx, do):
    """Rig derivatives into dx[do+6:do+21]; returns (f_d, u, x_p, v_p)."""
    w = x[xo + 8]
    y0 = Q[O_KD] * d
    ym = Q[O_KD + 1] * d
    for i in range(3):
        y0 += Q[O_KC + i] * x[xo + 9 + i]
        ym += Q[O_KC + 3 + i] * x[xo + 12 + i]
    u = y0 + (ym - y0) * w
    for b in range(4):
        o = 9 + 3 * b
        inp = d if b < 2 else u
        for i in range(3):
            acc = Q[O_KB + 3 * b + i] * inp
            for j in range(3):
                acc += Q[O_KA + 9 * b + 3 * i + j] * x[xo + o + j]
            dx[do + o + i] = acc
    xa = 0.0
    xm = 0.0
    xad = 0.0
    xmd = 0.0
    for i in range(3):
        xa += Q[O_KC + 6 + i] * x[xo + 15 + i]
        xm += Q[O_KC + 9 + i] * x[xo + 18 + i]
        xad += Q[O_KC + 6 + i] * dx[do + 15 + i]
        xmd += Q[O_KC + 9 + i] * dx[do + 18 + i]
    wd = (Q[P_WGAIN] * V - w) / Q[P_TAUT]
    xp = xa + (xm - xa) * w
    vp = xad + (xmd - xad) * w + (xm - xa) * wd
    z = x[xo + 6]
    uf = x[xo + 7]
    dx[do + 6] = bw_zdot(vp, z, bw)
    dx[do + 7] = filter_udot(uf, V, bw)
    dx[do + 8] = wd
    return bw_force(xp, vp, z, uf, bw), u, xp, vp

@njit(inline="always", **_FAST)
def _chain_out(x, xo, d, V, Q, bw):
    """What the sample needs of :func:`_chain` -- (f_d, u, x_p, v_p) -- with the same operations
    in the same order, without the derivatives nothing reads (blocks 0-1, z', u_f')."""
    w = x[xo + 8]
    y0 = Q[O_KD] * d
    ym = Q[O_KD + 1] * d
    for i in range(3):
        y0 += Q[O_KC + i] * x[xo + 9 + i]
        ym += Q[O_KC + 3 + i] * x[xo + 12 + i]
    u = y0 + (ym - y0) * w
    xa = 0.0
    xm = 0.0
    xad = 0.0
    xmd = 0.0
    for i in range(3):
        da = Q[O_KB + 6 + i] * u
        dm = Q[O_KB + 9 + i] * u
        for j in range(3):
            da += Q[O_KA + 18 + 3 * i + j] * x[xo + 15 + j]
            dm += Q[O_KA + 27 + 3 * i + j] * x[xo + 18 + j]
        xa += Q[O_KC + 6 + i] * x[xo + 15 + i]
        xm += Q[O_KC + 9 + i] * x[xo + 18 + i]
        xad += Q[O_KC + 6 + i] * da
        xmd += Q[O_KC + 9 + i] * dm
    wd = (Q[P_WGAIN] * V - w) / Q[P_TAUT]
    xp = xa + (xm - xa) * w
    vp = xad + (xmd - xad) * w + (xm - xa) * wd
    return bw_force(xp, vp, x[xo + 6], x[xo + 7], bw), u, xp, vp


@njit(inline="always", **_FAST)
def _building(x, xo, F, ag, Q, dx, do):
    # A = [[0, I], [-M^-1 K, -M^-1 C]] (Building.state_space): the top half is x' = v.
    for i in range(3):
        dx[do + i] = x[xo + 3 + i]
    for i in range(3):
        acc = Q[O_BB + i] * F + Q[O_EB + i] * ag
        for j in range(6):
            acc += Q[O_AB + 6 * i + j] * x[xo + j]
        dx[do + 3 + i] = acc


@njit(inline="always", **_FAST)
def _coupled(x, xo, ag, V, d, fe, Q, att, bw, dx, do):
    if att:
        fd = _chain(x, xo, d, V, Q, bw, dx, do)[0]
        F = Q[P_SF] * (fd + fe)
    else:
        for i in range(6, N_X):
            dx[do + i] = 0.0
        F = 0.0
    _building(x, xo, F, ag, Q, dx, do)


# ---------------------------------------------------------------------------------------------
# measurement imperfections: counter-based noise (depends on (seed, k, channel) only)
@njit(**_FAST)
def _mix(z):
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(**_FAST)
def _normal(seed, k, ch):
    gold = np.uint64(0x9E3779B97F4A7C15)
    s = _mix(np.uint64(seed) * gold + _mix(np.uint64(k) * np.uint64(8) + np.uint64(ch) + gold))
    s2 = _mix(s + gold)
    u1 = (float(s >> np.uint64(11)) + 0.5) * 1.1102230246251565e-16
    u2 = float(s2 >> np.uint64(11)) * 1.1102230246251565e-16
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(inline="always", **_FAST)
def _quantise(v, rng, bits):
    if bits <= 0:
        return v
    q = 2.0 * rng / 2.0 ** bits
    m = round(v / q) * q
    return min(max(m, -rng), rng)


@njit(inline="always", **_FAST)
def _measure(xp, fd, k, Q, IP):
    xm = xp
    fm = fd
    if Q[P_LVN] > 0.0:
        xm += Q[P_LVN] * _normal(IP[IP_SEED], k, 1)
    if Q[P_LCN] > 0.0:
        fm += Q[P_LCN] * _normal(IP[IP_SEED], k, 0)
    return _quantise(xm, Q[P_LVR], IP[IP_BITS]), _quantise(fm, Q[P_LCR], IP[IP_BITS])


# ---------------------------------------------------------------------------------------------
@njit(inline="always", **_FAST)
def _law(S, f_meas, Q, IP, W):
    """One controller update and the law; returns (v_cmd, f_des)."""
    law = IP[IP_LAW]
    if law == LAW_PASSIVE:
        return Q[P_VPASS], 0.0
    if law != LAW_CLIPPED and law != LAW_MODEL:
        return 0.0, 0.0
    nc = IP[IP_NC]
    o = S.shape[0] - nc
    oa = O_CTRL
    ob = O_CTRL + nc * nc
    oc = ob + nc
    e = S[0]
    y = Q[P_DD] * e
    for i in range(nc):
        y += Q[oc + i] * S[o + i]
    for i in range(nc):
        acc = Q[ob + i] * e
        for j in range(nc):
            acc += Q[oa + nc * i + j] * S[o + j]
        W[W_LW + i] = acc
    for i in range(nc):
        S[o + i] = W[W_LW + i]
    if law == LAW_CLIPPED:
        return clipped_voltage(y, S[1], S[4], f_meas, Q[P_SC], Q[P_FB], Q[P_COUP], Q[P_C12], Q[P_K12],
                               Q[P_SF], Q[P_VMAX])
    return model_voltage(y, S[3], S[1], S[4], Q[P_FB], Q[P_COUP], Q[P_C12], Q[P_K12], Q[P_SF], Q[P_Z0],
                         Q[P_AA], Q[P_AB], Q[P_VMAX])


@njit(inline="always", **_FAST)
def _ring(D):
    """Offsets of the two delay rings (length D+2 each) in S."""
    L = D + 2
    return S_FE + 1, S_FE + 1 + L, L


@njit(inline="always", **_FAST)
def _delayed(S, k, D, which):
    if k < 0:
        return 0.0
    o_d, o_v, L = _ring(D)
    return S[(o_d if which == 0 else o_v) + k % L]


@njit(inline="always", **_FAST)
def _stage_d(x, xo, S, k, D, theta, Q):
    if D == 0:
        return x[xo] / Q[P_SL]
    a = _delayed(S, k - D, D, 0)
    b = _delayed(S, k - D + 1, D, 0)
    return a + theta * (b - a)


@njit(inline="always", **_FAST)
def _sample(S, k, ag, Q, IP, bw, row, W):
    """Measure at t_k, command for [t_k, t_k+Ts], write the row (coupled system)."""
    D = IP[IP_DELAY]
    x = S  # the first N_X entries of S are the continuous state
    d = _stage_d(x, 0, S, k, D, 0.0, Q)
    V_prev = S[S_V]
    att = IP[IP_ATT]
    if att:
        fd, u, xp, vp = _chain_out(x, 0, d, V_prev, Q, bw)
    else:
        fd, u, xp, vp = 0.0, 0.0, 0.0, 0.0
    xp_m, f_m = _measure(xp, fd, k, Q, IP)
    if not att:
        xp_m, f_m = 0.0, 0.0
    F = Q[P_SF] * f_m
    agk = ag[k]
    _building(x, 0, F, agk, Q, W, W_DX)
    v_cmd, f_des = _law(S, f_m, Q, IP, W)
    if D > 0:
        o_d, o_v, L = _ring(D)
        S[o_d + k % L] = x[0] / Q[P_SL]
        S[o_v + k % L] = v_cmd
        S[S_V] = _delayed(S, k - D, D, 1)
    else:
        S[S_V] = v_cmd
    S[S_FE] = f_m - fd
    row[C_T] = k * Q[P_DT]
    row[C_AG] = agk
    for i in range(6):
        row[C_X1 + i] = x[i]
    for i in range(3):
        row[C_A1 + i] = W[W_DX + 3 + i] + agk
    row[C_XPD] = x[0] / Q[P_SL]
    row[C_XPC] = u
    row[C_XP] = xp_m
    row[C_VP] = vp
    row[C_VC] = v_cmd
    row[C_UF] = x[7]
    row[C_FDES] = f_des
    row[C_FD] = f_m
    row[C_F] = F
    row[C_Z] = x[6]


@njit(inline="always", **_FAST)
def _advance(S, k, ag, Q, IP, bw, row, W):
    """RK4 from t_k to t_k+Ts with the voltage held, then the sample row at k+1."""
    h = Q[P_DT]
    D = IP[IP_DELAY]
    att = IP[IP_ATT]
    V = S[S_V]
    fe = S[S_FE]
    a0 = ag[k]
    a1 = ag[k + 1]
    am = 0.5 * (a0 + a1)
    hh = 0.5 * h
    for s in range(4):              # stage s: state x_k + c_s h k_s into W[W_XS:], k_{s+1} into W[ko:]
        ko = W_K + N_X * s
        if s == 0:
            for i in range(N_X):
                W[W_XS + i] = S[i]
            agm, theta = a0, 0.0
        else:
            c = h if s == 3 else hh
            po = ko - N_X
            for i in range(N_X):
                W[W_XS + i] = S[i] + c * W[po + i]
            agm, theta = (a1, 1.0) if s == 3 else (am, 0.5)
        _coupled(W, W_XS, agm, V, _stage_d(W, W_XS, S, k, D, theta, Q), fe, Q, att, bw, W, ko)
    h6 = h / 6.0
    for i in range(N_X):
        S[i] += h6 * (W[W_K + i] + 2.0 * W[W_K + N_X + i] + 2.0 * W[W_K + 2 * N_X + i] + W[W_K + 3 * N_X + i])
    _sample(S, k + 1, ag, Q, IP, bw, row, W)


@njit(**_FAST)
def step_kernel(S, K, ag, Q, IP, bw, row, W):
    """Advance the coupled system one step (RK4) and write the sample row at the new time."""
    k = K[0]
    _advance(S, k, ag, Q, IP, bw, row, W)
    K[0] = k + 1


@njit(nogil=True, **_FAST)   # a whole run: other threads (the backend's event loop) go on meanwhile
def run_steps(S, K, n, ag, Q, IP, bw, out, W):
    """``n`` steps of :func:`step_kernel`'s body, row i into ``out[i]`` (the batch simulator's loop)."""
    k = K[0]
    for i in range(n):
        _advance(S, k + i, ag, Q, IP, bw, out[i], W)
    K[0] = k + n


# ---------------------------------------------------------------------------------------------
# split interface for external rigs
@njit(**_FAST)
def _part_sample(S, k, ag, Q, IP, f_m, xp_m, extra, row, W):
    x = S  # the first N_X entries of S are the continuous state
    F = Q[P_SF] * f_m
    agk = ag[k]
    _building(x, 0, F, agk, Q, W, W_DX)
    v_cmd, f_des = _law(S, f_m, Q, IP, W)
    S[S_V] = v_cmd
    S[S_FE] = f_m
    row[C_T] = k * Q[P_DT]
    row[C_AG] = agk
    for i in range(6):
        row[C_X1 + i] = x[i]
    for i in range(3):
        row[C_A1 + i] = W[W_DX + 3 + i] + agk
    row[C_XPD] = x[0] / Q[P_SL]
    row[C_XPC] = extra[0]
    row[C_XP] = xp_m
    row[C_VP] = extra[1]
    row[C_VC] = v_cmd
    row[C_UF] = extra[2]
    row[C_FDES] = f_des
    row[C_FD] = f_m
    row[C_F] = F
    row[C_Z] = extra[3]


@njit(**_FAST)
def part_advance(S, K, ag, Q, IP, f_m, xp_m, extra, row, W):
    """Building-only RK4 over one step with F = S_F f_m held; then the sample at the new time."""
    k = K[0]
    h = Q[P_DT]
    F = Q[P_SF] * f_m
    a0 = ag[k]
    a1 = ag[k + 1]
    am = 0.5 * (a0 + a1)
    hh = 0.5 * h
    for s in range(4):
        ko = W_K + N_X * s
        if s == 0:
            for i in range(6):
                W[W_XS + i] = S[i]
            agm = a0
        else:
            c = h if s == 3 else hh
            po = ko - N_X
            for i in range(6):
                W[W_XS + i] = S[i] + c * W[po + i]
            agm = a1 if s == 3 else am
        _building(W, W_XS, F, agm, Q, W, ko)
    h6 = h / 6.0
    for i in range(6):
        S[i] += h6 * (W[W_K + i] + 2.0 * W[W_K + N_X + i] + 2.0 * W[W_K + 2 * N_X + i] + W[W_K + 3 * N_X + i])
    K[0] = k + 1
    _part_sample(S, k + 1, ag, Q, IP, f_m, xp_m, extra, row, W)


@njit(**_FAST)
def sub_step(S, K, Q, IP, bw, d_cmd, v_cmd, out, W):
    """Rig physics over one step with the (delayed) commands held; measured outputs into ``out``:
    ``[xp_cmd, xp, vp, f_d, u_f, z]``."""
    k = K[0]
    h = Q[P_DT]
    D = IP[IP_DELAY]
    if D > 0:
        o_d, o_v, L = _ring(D)
        S[o_d + k % L] = d_cmd
        S[o_v + k % L] = v_cmd
        d = _delayed(S, k - D, D, 0)
        V = _delayed(S, k - D, D, 1)
    else:
        d = d_cmd
        V = v_cmd
    hh = 0.5 * h
    for s in range(4):
        ko = W_K + N_X * s
        if s == 0:
            for i in range(6, N_X):
                W[W_XS + i] = S[i]
        else:
            c = h if s == 3 else hh
            po = ko - N_X
            for i in range(6, N_X):
                W[W_XS + i] = S[i] + c * W[po + i]
        _chain(W, W_XS, d, V, Q, bw, W, ko)
    h6 = h / 6.0
    for i in range(6, N_X):
        S[i] += h6 * (W[W_K + i] + 2.0 * W[W_K + N_X + i] + 2.0 * W[W_K + 2 * N_X + i] + W[W_K + 3 * N_X + i])
    K[0] = k + 1
    fd, u, xp, vp = _chain(S, 0, d, V, Q, bw, W, W_DX)
    xp_m, f_m = _measure(xp, fd, k + 1, Q, IP)
    out[0] = u
    out[1] = xp_m
    out[2] = vp
    out[3] = f_m
    out[4] = S[7]
    out[5] = S[6]


# ---------------------------------------------------------------------------------------------
# Python side: the flat arrays from the parameters, and the three stepper objects
class _Model:
    """The flat arrays the kernels take (``Q``, ``IP``, ``bw``), built once from SimulationParams."""

    def __init__(self, params: SimulationParams):
        if not isinstance(params, SimulationParams):
            raise StepperError(f"params: must be SimulationParams, got {type(params).__name__}")
        self.params = params
        b = params.building()
        Ab, Bb, Eb = b.state_space()
        bA, bB, bC, bD = state_space_blocks(params.actuator)
        self.bw = np.ascontiguousarray(params.damper.as_array(), dtype=np.float64)
        ctrl = params.effective_controller()
        if ctrl is None:
            Ad, Bd, Cd, dd = np.zeros((0, 0)), np.zeros(0), np.zeros(0), 0.0
        else:
            dc = ctrl.discretise(params.dt, params.discretisation)
            Ad, Bd, Cd, dd = dc.Ad, dc.Bd, dc.Cd, dc.Dd
        nc = int(np.shape(Bd)[0])
        law, r = params.law, params.realism
        Q = np.zeros(O_CTRL + nc * nc + 2 * nc)
        Q[P_SL], Q[P_SF], Q[P_VPASS], Q[P_SC] = params.s_l, params.s_f, params.passive_voltage(), law.sc
        Q[P_FB], Q[P_COUP], Q[P_C12], Q[P_K12] = law.feedback_sign, float(law.coupling), law.c12, law.k12
        Q[P_VMAX], Q[P_Z0], Q[P_TAUT] = law.vmax, law.z0, params.actuator.tau_t
        Q[P_WGAIN], Q[P_DT], Q[P_DD] = 1.0 / params.actuator.vmax, params.dt, dd
        Q[P_LVN], Q[P_LCN] = r.lvdt_noise_m, r.loadcell_noise_n
        Q[P_LVR], Q[P_LCR] = r.lvdt_range_m, r.loadcell_range_n
        Q[P_AA], Q[P_AB] = params.damper.alpha_a, params.damper.alpha_b
        Q[O_AB:O_BB] = np.asarray(Ab)[3:6, :].ravel()
        Q[O_BB:O_EB] = np.asarray(Bb).ravel()[3:6]
        Q[O_EB:O_KA] = np.asarray(Eb).ravel()[3:6]
        Q[O_KA:O_KB] = np.asarray(bA).ravel()
        Q[O_KB:O_KC] = np.asarray(bB).ravel()
        Q[O_KC:O_KD] = np.asarray(bC).ravel()
        Q[O_KD:O_CTRL] = np.asarray(bD).ravel()
        Q[O_CTRL:O_CTRL + nc * nc] = np.asarray(Ad).ravel()
        Q[O_CTRL + nc * nc:O_CTRL + nc * nc + nc] = Bd
        Q[O_CTRL + nc * nc + nc:] = Cd
        self.Q = Q
        IP = np.zeros(N_IP, dtype=np.int64)
        IP[IP_LAW] = LAW_CODES[params.controller]
        IP[IP_ATT] = int(params.controller != "uncontrolled")
        IP[IP_BITS] = r.adc_bits or 0
        IP[IP_DELAY] = r.extra_delay_steps
        IP[IP_SEED] = r.seed
        IP[IP_NC] = nc
        self.IP = IP
        self.n_state = N_X + 2 + 2 * (r.extra_delay_steps + 2) + nc


def _work(m: _Model) -> np.ndarray:
    """Scratch: 4 RK4 stages, a stage state, a derivative and the controller update."""
    return np.zeros(W_LW + max(1, int(m.IP[IP_NC])))


_NO_ROWS = np.zeros((0, N_CHANNELS))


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


class _RecordStepper:
    """What both steppers of a record share: the model, the state vector, the step index."""

    def _setup(self, params: SimulationParams, ag) -> None:
        self._m = _Model(params)
        self.params = params
        self.ag = _check_ag(ag)
        self.n_steps = self.ag.size - 1
        self.S = np.zeros(self._m.n_state)
        self.K = np.zeros(1, dtype=np.int64)
        self._work = _work(self._m)
        self.initial_row = np.zeros(N_CHANNELS)

    @property
    def k(self) -> int:
        """Index of the current sample (steps taken)."""
        return int(self.K[0])


class Stepper(_RecordStepper):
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
        self._setup(params, ag)
        m = self._m
        _sample(self.S, 0, self.ag, m.Q, m.IP, m.bw, self.initial_row, self._work)
        # zero steps: loads the compiled loop now (numba cache) rather than inside the first run()
        run_steps(self.S, self.K, 0, self.ag, m.Q, m.IP, m.bw, _NO_ROWS, self._work)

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
        """Advance one step and write the sample row (``rt_engine.core.channels`` order) into ``row_out``."""
        self._remaining(1)
        m = self._m
        step_kernel(self.S, self.K, self.ag, m.Q, m.IP, m.bw, _row_buffer(row_out), self._work)

    def run(self, out: np.ndarray) -> None:
        """Advance ``len(out)`` steps in the compiled loop, row i into ``out[i]``."""
        if not (isinstance(out, np.ndarray) and out.dtype == np.float64 and out.ndim == 2
                and out.shape[1] == N_CHANNELS and out.flags.c_contiguous):
            raise StepperError(f"out: must be a C-contiguous float64 array (n, {N_CHANNELS})")
        self._remaining(out.shape[0])
        m = self._m
        run_steps(self.S, self.K, out.shape[0], self.ag, m.Q, m.IP, m.bw, out, self._work)


class PartitionedStepper(_RecordStepper):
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
        self._setup(params, ag)
        self._extra = np.zeros(4)
        m = self._m
        _part_sample(self.S, 0, self.ag, m.Q, m.IP, 0.0, 0.0, self._extra, self.initial_row, self._work)

    def command(self) -> tuple[float, float]:
        """(desired piston displacement m, damper voltage V) for the coming step."""
        return float(self.S[0] / self._m.Q[P_SL]), float(self.S[S_V])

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
        part_advance(self.S, self.K, self.ag, m.Q, m.IP, float(f_meas), float(xp_meas), self._extra,
                     _row_buffer(row_out), self._work)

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
        sub_step(self.S, self.K, m.Q, m.IP, m.bw, float(xp_des), v, self._out, self._work)
        o = self._out
        return float(o[0]), float(o[1]), float(o[2]), float(o[3]), float(o[4]), float(o[5])
