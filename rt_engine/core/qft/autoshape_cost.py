"""The automatic loop shaper's cost, evaluated for a whole population of controllers at once.

A candidate is the vector x = (log10 Bode gain, log10 |p| of each real pole, log10 |z| of each
real zero, (log10 ωn, ζ) of each complex pole pair, then zero pair); every pole and zero is stable
and minimum phase. The cost of a candidate is

    1000 · (Σ log10(worst / limit)⁺ over specs × design frequencies × dense grid + instability)
    + log10(HF gain)

with the spec values taken over each design frequency's template points and the dense grid's
analysis plants, the instability penalty from the closed-loop poles of a sample of the template,
and the HF gain sup |G(jω)| for ω ≥ ω_hf (docs/qft.md "Automatic loop shaping").
"""

from __future__ import annotations

import numba
import numpy as np

from rt_engine.core.qft.controller import Zpk

__all__ = ["decode", "PopulationCost", "worst_over_plants", "KIND"]

KIND = {"stability": "T", "noise": "T", "tracking": "T", "input_effort": "T", "sensitivity": "S",
         "relative_disturbance": "S", "input_disturbance": "PS", "control_effort": "GS"}


def _roots(X: np.ndarray, st: dict):
    """Poles, zeros (S, n) complex and root-form gains (S,) of candidates X (D, S), Bode gain > 0."""
    S = X.shape[1]
    k = 1
    poles, zeros = [], []
    for _ in range(st["n_real_poles"]):
        poles.append(-(10 ** X[k]) + 0j)
        k += 1
    for _ in range(st["n_real_zeros"]):
        zeros.append(-(10 ** X[k]) + 0j)
        k += 1
    for target, n in ((poles, st["n_complex_poles"]), (zeros, st["n_complex_zeros"])):
        for _ in range(n):
            wn, zeta = 10 ** X[k], X[k + 1]
            k += 2
            re, im = -zeta * wn, wn * np.sqrt(np.maximum(1 - zeta * zeta, 0.0))
            target.extend([re + 1j * im, re - 1j * im])
    P = np.stack(poles, axis=1) if poles else np.zeros((S, 0), complex)
    Z = np.stack(zeros, axis=1) if zeros else np.zeros((S, 0), complex)
    gain = 10 ** X[0] * np.prod(-P, axis=1).real / np.prod(-Z, axis=1).real
    return P, Z, gain


def decode(x: np.ndarray, st: dict, sign: float) -> Zpk:
    """The controller of one candidate vector x (the root-form gain carries ``sign``)."""
    P, Z, gain = _roots(np.asarray(x, float)[:, None], st)
    return Zpk(float(sign * gain[0]), Z[0], P[0])


def _response(P, Z, gain, omega):
    """G(jω) for S candidates: (S, W)."""
    s = 1j * np.asarray(omega, float)[None, :, None]
    with np.errstate(all="ignore"):
        num = np.prod(s - Z[:, None, :], axis=2) if Z.shape[1] else 1.0
        den = np.prod(s - P[:, None, :], axis=2) if P.shape[1] else 1.0
        return gain[:, None] * num / den


def _poly_batch(R: np.ndarray) -> np.ndarray:
    """Monic polynomials with the roots in each row of R (S, n): real coefficients (S, n + 1)."""
    c = np.ones((R.shape[0], 1), complex)
    for j in range(R.shape[1]):
        c = np.concatenate([c, np.zeros((R.shape[0], 1))], axis=1) - \
            np.concatenate([np.zeros((R.shape[0], 1)), c * R[:, j:j + 1]], axis=1)
    return c.real


@numba.njit(cache=True)
def worst_over_plants(P, G):
    """Per candidate and frequency, over the plants: max|T|, min|T|, max|S|, max|P S| (T = L/(1+L),
    S = 1/(1+L), L = P·G). P: (W, N), G: (S, W) → four (S, W) arrays (max|G S| = |G|·max|S|)."""
    n_s, n_w = G.shape
    n_p = P.shape[1]
    t_max = np.zeros((n_s, n_w))
    t_min = np.full((n_s, n_w), np.inf)
    s_max = np.zeros((n_s, n_w))
    ps_max = np.zeros((n_s, n_w))
    for i in range(n_s):
        for w in range(n_w):
            g = G[i, w]
            for k in range(n_p):
                p = P[w, k]
                lr = p.real * g.real - p.imag * g.imag
                li = p.real * g.imag + p.imag * g.real
                d = np.sqrt((1.0 + lr) ** 2 + li * li)
                inv = 1.0 / d if d > 0 else np.inf
                t = np.sqrt(lr * lr + li * li) * inv
                if t > t_max[i, w]:
                    t_max[i, w] = t
                if t < t_min[i, w]:
                    t_min[i, w] = t
                if inv > s_max[i, w]:
                    s_max[i, w] = inv
                ps = abs(p) * inv
                if ps > ps_max[i, w]:
                    ps_max[i, w] = ps
    return t_max, t_min, s_max, ps_max


class PopulationCost:
    """The cost of many candidate controllers at once (``cost(X)`` with X of shape (D, S)).

    Parameters
    ----------
    ev : Evaluator
    st : dict
        Controller structure (counts of real/complex poles and zeros).
    sign : float
        Sign of the root-form gain.
    dense_step : int
        Use every ``dense_step``-th dense-grid frequency and analysis plant (a coarse cost for the
        global search; 1 for the full one).
    margin_db : float
        Aim this many dB inside every spec limit (the global search works on a coarser cost than
        the final re-check: a margin keeps its optimum feasible there).
    use_bounds : bool
        At the design frequencies, measure the violation as the dB distance of L0 from the allowed
        set of the combined bound at the nearest grid phase (cheap: one look-up per frequency)
        instead of evaluating every template point.
    n_stab : int
        Number of analysis plants in the stability penalty.
    """

    def __init__(self, ev, st: dict, sign: float, dense_step: int = 1, n_stab: int = 40,
                 use_bounds: bool = False, margin_db: float = 0.0):
        self.st, self.sign = st, sign
        self.margin = 10 ** (margin_db / 20)           # aim this far inside every limit
        self.use_bounds = use_bounds
        if use_bounds:
            self.phase_grid = ev.phase_deg
            lo, hi = [], []
            for b in ev.bounds:
                a_lo, a_hi = b["combined"]
                with np.errstate(divide="ignore", invalid="ignore"):
                    lo.append(np.where(np.isnan(a_lo), np.nan, 20 * np.log10(a_lo)))
                    hi.append(np.where(np.isnan(a_hi), np.nan, 20 * np.log10(a_hi)))
            k = max(x.shape[1] for x in lo)
            pad = [lambda x: np.pad(x, ((0, 0), (0, k - x.shape[1])), constant_values=np.nan)][0]
            self.b_lo = np.stack([pad(x) for x in lo])                      # (F, Q, K) dB, -inf = 0
            self.b_hi = np.stack([pad(x) for x in hi])
            self.P0 = ev.P0
        F = ev.omegas.size
        self.omegas = ev.omegas
        self.P_flat = np.concatenate([ev.P[f][ev.subsets[f]] for f in range(F)])
        self.f_idx = np.concatenate([np.full(ev.subsets[f].size, f) for f in range(F)])
        self.starts = np.concatenate([[0], np.cumsum([ev.subsets[f].size for f in range(F)])[:-1]])
        w_sub = np.arange(0, ev.dense.size, dense_step)
        p_sub = np.arange(0, ev.Pd.shape[1], dense_step)
        self.dense = ev.dense[w_sub]
        self.Pd = ev.Pd[np.ix_(w_sub, p_sub)]
        self.specs = ev.specs
        self.W_des = [(s.weight(ev.omegas), s.lower(ev.omegas) if s.lower is not None else None)
                      for s in ev.specs]
        self.W_d = [(w[w_sub], None if wl is None else wl[w_sub]) for w, wl in ev.Wd]
        pick = np.unique(np.linspace(0, ev.num_p.shape[1] - 1, min(n_stab, ev.num_p.shape[1])).astype(int))
        self.num_p, self.den_p = ev.num_p[:, pick], ev.den_p[:, pick]
        self.wmin = float(ev.omegas.min())
        self.omega_hf = 10 * float(ev.omegas.max())
        self.hf_grid = self.omega_hf * np.logspace(0, 4, 41)
        self.n_evals = 0

    @staticmethod
    def _values(kind, absL, absD, absP, absG):
        with np.errstate(all="ignore"):
            if kind == "T":
                return absL / absD
            if kind == "S":
                return 1.0 / absD
            if kind == "PS":
                return absP / absD
            return absG / absD

    def _penalty(self, ratio, axis):
        with np.errstate(all="ignore"):
            r = np.where(np.isfinite(ratio), ratio * self.margin, 1e6)
            return np.sum(np.maximum(np.log10(r), 0.0), axis=axis)

    def _bounds_penalty(self, G_des):
        """Σ_f dB distance /20 of L0 from the combined bound's allowed set (nearest grid phase)."""
        L0 = G_des * self.P0[None, :]                                        # (S, F)
        ph = np.degrees(np.angle(L0))
        ph = np.where(ph > 0, ph - 360.0, ph)
        with np.errstate(divide="ignore"):
            mag = 20 * np.log10(np.abs(L0))
        step = abs(self.phase_grid[1] - self.phase_grid[0])
        q = np.clip(np.rint(-ph / step).astype(int), 0, self.phase_grid.size - 1)
        f = np.arange(self.P0.size)[None, :]
        lo, hi = self.b_lo[f, q], self.b_hi[f, q]                            # (S, F, K)
        m = mag[:, :, None]
        with np.errstate(invalid="ignore"):
            d = np.where(m < lo, lo - m, np.where(m > hi, m - hi, 0.0))
        d = np.where(np.isnan(lo), np.inf, d)
        # inside the allowed set: a negative distance to its nearest edge; aim margin_db inside it
        inside = np.where((m >= lo) & (m <= hi), np.minimum(m - lo, hi - m), -np.inf).max(axis=2)
        dist = np.where(inside > -np.inf, np.maximum(20 * np.log10(self.margin) - inside, 0.0), d.min(axis=2)
                        + 20 * np.log10(self.margin))
        dist = np.where(np.isfinite(dist), dist, 60.0)                       # no allowed set: 60 dB
        return dist.sum(axis=1) / 20.0

    def violation(self, P, Z, gain):
        """Spec violations (S,) at the design frequencies and on the dense grid."""
        G_des = self.sign * _response(P, Z, gain, self.omegas)              # (S, F)
        if self.use_bounds:
            return self._bounds_penalty(G_des) + self._dense_violation(P, Z, gain)
        G_fl = G_des[:, self.f_idx]                                          # (S, M)
        L = self.P_flat[None, :] * G_fl
        absL, absD, absG, absP = np.abs(L), np.abs(1.0 + L), np.abs(G_fl), np.abs(self.P_flat)[None, :]
        total = self._dense_violation(P, Z, gain)
        cache = {}
        for s, (w, wl) in zip(self.specs, self.W_des, strict=True):
            k = KIND[s.type]
            if k not in cache:
                cache[k] = self._values(k, absL, absD, absP, absG)
            v = cache[k]
            if s.type == "tracking":
                hi = np.maximum.reduceat(v, self.starts, axis=1)
                lo = np.minimum.reduceat(v, self.starts, axis=1)
                total += self._penalty((hi / lo) / (w / wl)[None], 1)
            else:
                total += self._penalty(np.maximum.reduceat(v, self.starts, axis=1) / w[None], 1)
        return total

    def _dense_violation(self, P, Z, gain):
        Gd = self.sign * _response(P, Z, gain, self.dense)                  # (S, W)
        t_max, t_min, s_max, ps_max = worst_over_plants(self.Pd, np.ascontiguousarray(Gd))
        worst = {"T": t_max, "S": s_max, "PS": ps_max, "GS": np.abs(Gd) * s_max}
        total = np.zeros(gain.size)
        for s, (wd, wld) in zip(self.specs, self.W_d, strict=True):
            if s.type == "tracking":
                total += self._penalty((t_max / t_min) / (wd / wld)[None], 1)
            else:
                total += self._penalty(worst[KIND[s.type]] / wd[None], 1)
        return total

    def instability(self, P, Z, gain):
        """0 if every sampled closed loop is stable, else 1 + (largest pole real part)/ω_min."""
        den_g = _poly_batch(P)                                               # (S, np + 1)
        num_g = (self.sign * gain)[:, None] * _poly_batch(Z)                 # (S, nz + 1)
        S, N = gain.size, self.num_p.shape[1]
        n_char = max(den_g.shape[1] + self.den_p.shape[0], num_g.shape[1] + self.num_p.shape[0]) - 1
        char = np.zeros((S, N, n_char))
        for a, B in ((den_g, self.den_p), (num_g, self.num_p)):
            prod = np.zeros((S, N, a.shape[1] + B.shape[0] - 1))
            for i in range(a.shape[1]):
                prod[:, :, i:i + B.shape[0]] += a[:, i, None, None] * B.T[None]
            char[:, :, n_char - prod.shape[2]:] += prod
        n = n_char - 1
        if n <= 0:
            return np.zeros(S)
        lead = char[:, :, 0]
        comp = np.zeros((S, N, n, n))
        with np.errstate(all="ignore"):
            comp[:, :, 0, :] = -char[:, :, 1:] / lead[:, :, None]
        comp[:, :, np.arange(1, n), np.arange(n - 1)] = 1.0
        comp = np.nan_to_num(comp, nan=0.0, posinf=1e300, neginf=-1e300)
        m = np.linalg.eigvals(comp).real.max(axis=(1, 2))
        return np.where(m < -1e-6 * self.wmin, 0.0, 1.0 + m / self.wmin)

    def hf_gain(self, P, Z, gain):
        """sup |G(jω)| for ω ≥ ω_hf (41-point log grid to 10⁴·ω_hf, and ω → ∞)."""
        g = np.abs(_response(P, Z, gain, self.hf_grid)).max(axis=1)
        if Z.shape[1] == P.shape[1]:
            g = np.maximum(g, np.abs(gain))
        return g

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, float)
        single = X.ndim == 1
        X = X[:, None] if single else X
        self.n_evals += X.shape[1]
        P, Z, gain = _roots(X, self.st)
        pen = self.violation(P, Z, gain) + self.instability(P, Z, gain)
        out = 1000.0 * pen + np.log10(np.maximum(self.hf_gain(P, Z, gain), 1e-300))
        return float(out[0]) if single else out
