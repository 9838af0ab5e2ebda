"""The fast step kernel (flat parameter vector, inlined derivative, no reference counting) against
the generic block-matrix form it replaced, kept here in plain Python as the reference: same
equations, same operation order, so the rows must agree bit for bit (MODEL.md "Integration and
sampling": one state vector, RK4, voltage computed at the start of the step and held)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rt_engine.core import hybrid as H
from rt_engine.core.channels import CHANNEL_INDEX as CI
from rt_engine.core.channels import N_CHANNELS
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
from rt_engine.core.params import Realism, SimulationParams

DT = 5e-4
REALISM = Realism(lvdt_noise_m=2e-6, loadcell_noise_n=3.0, adc_bits=16, extra_delay_steps=2, seed=7)


def synthetic_ag(seconds, dt=DT, amp=1.5):
    """A ground-acceleration burst near the first mode (1.09 Hz) plus a 3.2 Hz part, m/s^2."""
    t = np.arange(int(round(seconds / dt)) + 1) * dt
    env = np.sin(np.pi * t / t[-1]) ** 2
    return amp * env * (np.sin(2 * np.pi * 1.09 * t) + 0.4 * np.sin(2 * np.pi * 3.2 * t + 0.3))


def run_batch(params, ag):
    st = H.Stepper(params, ag)
    out = np.empty((st.n_steps + 1, N_CHANNELS))
    out[0] = st.initial_row
    st.run(out[1:])
    return out


class Reference:
    """The original generic kernel: 2-D/3-D block matrices looped over their dimensions."""

    def __init__(self, p: SimulationParams, ag):
        self.p, self.ag = p, np.asarray(ag, dtype=float)
        self.Ab, self.Bb, self.Eb = p.building().state_space()
        self.bA, self.bB, self.bC, self.bD = state_space_blocks(p.actuator)
        self.bw = p.damper.as_array()
        ctrl = p.effective_controller()
        if ctrl is None:
            self.Ad, self.Bd, self.Cd, self.Dd = np.zeros((0, 0)), np.zeros(0), np.zeros(0), 0.0
        else:
            dc = ctrl.discretise(p.dt, p.discretisation)
            self.Ad, self.Bd, self.Cd, self.Dd = dc.Ad, dc.Bd, dc.Cd, dc.Dd
        self.law, self.att = LAW_CODES[p.controller], p.controller != "uncontrolled"
        r = p.realism
        self.D, self.bits, self.L = r.extra_delay_steps, r.adc_bits or 0, r.extra_delay_steps + 2
        self.nc = self.Bd.shape[0]
        self.x = [0.0] * H.N_X
        self.V, self.fe, self.k = 0.0, 0.0, 0
        self.ring_d, self.ring_v = [0.0] * self.L, [0.0] * self.L
        self.xc = [0.0] * self.nc
        self.initial_row = self.sample()

    def chain(self, x, d, V, dx):
        bA, bB, bC, bD, w = self.bA, self.bB, self.bC, self.bD, x[8]
        y0, ym = bD[0] * d, bD[1] * d
        for i in range(3):
            y0 += bC[0, i] * x[9 + i]
            ym += bC[1, i] * x[12 + i]
        u = y0 + (ym - y0) * w
        for b in range(4):
            o, inp = 9 + 3 * b, (d if b < 2 else u)
            for i in range(3):
                acc = bB[b, i] * inp
                for j in range(3):
                    acc += bA[b, i, j] * x[o + j]
                dx[o + i] = acc
        xa = xm = xad = xmd = 0.0
        for i in range(3):
            xa += bC[2, i] * x[15 + i]
            xm += bC[3, i] * x[18 + i]
            xad += bC[2, i] * dx[15 + i]
            xmd += bC[3, i] * dx[18 + i]
        wd = (1.0 / self.p.actuator.vmax * V - w) / self.p.actuator.tau_t
        xp = xa + (xm - xa) * w
        vp = xad + (xmd - xad) * w + (xm - xa) * wd
        dx[6], dx[7], dx[8] = bw_zdot(vp, x[6], self.bw), filter_udot(x[7], V, self.bw), wd
        return bw_force(xp, vp, x[6], x[7], self.bw), u, xp, vp

    def building(self, x, F, ag, dx):
        for i in range(3):
            dx[i] = x[3 + i]
        for i in range(3, 6):
            acc = self.Bb[i] * F + self.Eb[i] * ag
            for j in range(6):
                acc += self.Ab[i, j] * x[j]
            dx[i] = acc

    def coupled(self, x, ag, d, dx):
        if self.att:
            F = self.p.s_f * (self.chain(x, d, self.V, dx)[0] + self.fe)
        else:
            dx[6:] = [0.0] * (H.N_X - 6)
            F = 0.0
        self.building(x, F, ag, dx)

    def delayed(self, k, ring):
        return 0.0 if k < 0 else ring[k % self.L]

    def stage_d(self, x, theta):
        if self.D == 0:
            return x[0] / self.p.s_l
        a, b = self.delayed(self.k - self.D, self.ring_d), self.delayed(self.k - self.D + 1, self.ring_d)
        return a + theta * (b - a)

    def measure(self, xp, fd):
        r, xm, fm = self.p.realism, xp, fd
        if r.lvdt_noise_m > 0.0:
            xm += r.lvdt_noise_m * H._normal(r.seed, self.k, 1)
        if r.loadcell_noise_n > 0.0:
            fm += r.loadcell_noise_n * H._normal(r.seed, self.k, 0)
        return H._quantise(xm, r.lvdt_range_m, self.bits), H._quantise(fm, r.loadcell_range_n, self.bits)

    def control(self, f_m):
        if self.law == LAW_PASSIVE:
            return self.p.passive_voltage(), 0.0
        if self.law not in (LAW_CLIPPED, LAW_MODEL):
            return 0.0, 0.0
        e, x, lw = self.x[0], self.x, self.p.law
        y = self.Dd * e
        for i in range(self.nc):
            y += self.Cd[i] * self.xc[i]
        new = []
        for i in range(self.nc):
            acc = self.Bd[i] * e
            for j in range(self.nc):
                acc += self.Ad[i, j] * self.xc[j]
            new.append(acc)
        self.xc = new
        if self.law == LAW_CLIPPED:
            return clipped_voltage(y, x[1], x[4], f_m, lw.sc, float(lw.feedback_sign), float(lw.coupling),
                                   lw.c12, lw.k12, self.p.s_f, lw.vmax)
        return model_voltage(y, x[3], x[1], x[4], float(lw.feedback_sign), float(lw.coupling), lw.c12, lw.k12,
                             self.p.s_f, lw.z0, self.p.damper.alpha_a, self.p.damper.alpha_b, lw.vmax)

    def sample(self):
        x, k, dx = self.x, self.k, [0.0] * H.N_X
        d = self.stage_d(x, 0.0)
        fd, u, xp, vp = self.chain(x, d, self.V, dx) if self.att else (0.0, 0.0, 0.0, 0.0)
        xp_m, f_m = self.measure(xp, fd) if self.att else (0.0, 0.0)
        F = self.p.s_f * f_m
        self.building(x, F, self.ag[k], dx)
        v_cmd, f_des = self.control(f_m)
        if self.D > 0:
            self.ring_d[k % self.L], self.ring_v[k % self.L] = x[0] / self.p.s_l, v_cmd
            self.V = self.delayed(k - self.D, self.ring_v)
        else:
            self.V = v_cmd
        self.fe = f_m - fd
        return np.array([k * self.p.dt, self.ag[k], *x[:6], *(dx[3 + i] + self.ag[k] for i in range(3)),
                         x[0] / self.p.s_l, u, xp_m, vp, v_cmd, x[7], f_des, f_m, F, x[6]])

    def step(self):
        h, k, x = self.p.dt, self.k, self.x
        a0, a1 = self.ag[k], self.ag[k + 1]
        am = 0.5 * (a0 + a1)
        ks = [[0.0] * H.N_X for _ in range(4)]
        self.coupled(x, a0, self.stage_d(x, 0.0), ks[0])
        xs = [x[i] + 0.5 * h * ks[0][i] for i in range(H.N_X)]
        self.coupled(xs, am, self.stage_d(xs, 0.5), ks[1])
        xs = [x[i] + 0.5 * h * ks[1][i] for i in range(H.N_X)]
        self.coupled(xs, am, self.stage_d(xs, 0.5), ks[2])
        xs = [x[i] + h * ks[2][i] for i in range(H.N_X)]
        self.coupled(xs, a1, self.stage_d(xs, 1.0), ks[3])
        for i in range(H.N_X):
            x[i] += h / 6.0 * (ks[0][i] + 2.0 * ks[1][i] + 2.0 * ks[2][i] + ks[3][i])
        self.k = k + 1
        return self.sample()


CASES = [("uncontrolled", Realism()), ("passive-off", Realism()), ("passive-on", Realism()),
         ("clipped-qft", Realism()), ("model-qft", Realism()),
         ("clipped-qft", REALISM), ("model-qft", REALISM)]


@pytest.mark.parametrize("controller, realism", CASES,
                         ids=[f"{c}{'-realism' if r.active else ''}" for c, r in CASES])
def test_fast_kernel_equals_generic_reference_bit_for_bit(controller, realism):
    p = SimulationParams(controller=controller, realism=realism)
    ag = synthetic_ag(0.6)
    ref = Reference(p, ag)
    want = np.vstack([ref.initial_row] + [ref.step() for _ in range(ag.size - 1)])
    got = run_batch(p, ag)
    assert got.shape == (ag.size, N_CHANNELS)
    if controller != "uncontrolled":
        assert np.abs(got[:, CI["f_d"]]).max() > 10.0           # the damper is in the loop
    np.testing.assert_array_equal(got, want)


def test_reference_is_the_full_model():
    """Guard for the reference itself: the rows it produces are finite and the voltage switches."""
    p = SimulationParams(controller="clipped-qft")
    ag = synthetic_ag(0.6)
    ref = Reference(p, ag)
    rows = np.vstack([ref.step() for _ in range(ag.size - 1)])
    assert np.all(np.isfinite(rows))
    assert set(np.unique(rows[:, CI["v_cmd"]])) == {0.0, p.law.vmax}
    assert math.isclose(rows[-1, 0], (ag.size - 1) * p.dt)
