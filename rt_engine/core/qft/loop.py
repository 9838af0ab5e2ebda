"""Loop analysis: L0 on a dense grid, margins to the bounds, robust stability, worst cases.

:class:`Evaluator` precomputes everything that does not depend on the controller (templates,
bounds, plant responses on the dense and Nyquist grids, weights) so that re-evaluating after a
loop-shaping edit only touches the controller.
"""

from __future__ import annotations

import numpy as np

from rt_engine.core.qft.bounds import allowed_all_at, compute_bounds, margin_db
from rt_engine.core.qft.controller import Zpk
from rt_engine.core.qft.plant import DesignError, nichols
from rt_engine.core.qft.specs import closed_loop

__all__ = ["Evaluator", "closed_loop_poles", "nyquist_unstable_count", "pade"]


def pade(delay: float, order: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Padé approximation of e^{−s·delay}: (num, den) coefficients, highest power first."""
    if delay == 0:
        return np.array([1.0]), np.array([1.0])
    from math import factorial

    n = order
    c = [factorial(2 * n - k) * factorial(n) / (factorial(2 * n) * factorial(k) * factorial(n - k))
         for k in range(n + 1)]
    num = np.array([c[k] * (-delay) ** k for k in range(n + 1)])[::-1]
    den = np.array([c[k] * delay**k for k in range(n + 1)])[::-1]
    return num, den


def _polymul_batch(a: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Product of one polynomial a (na,) with many B (nb, N): result (na+nb-1, N)."""
    out = np.zeros((a.size + B.shape[0] - 1, B.shape[1]))
    for i, ai in enumerate(a):
        out[i:i + B.shape[0]] += ai * B
    return out


def _polyadd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    n = max(A.shape[0], B.shape[0])
    out = np.zeros((n, A.shape[1]))
    out[n - A.shape[0]:] += A
    out[n - B.shape[0]:] += B
    return out


def _roots_batch(C: np.ndarray) -> np.ndarray:
    """Roots of many polynomials (columns of C, highest power first) via companion eigenvalues."""
    n = C.shape[0] - 1
    if n <= 0:
        return np.zeros((C.shape[1], 0), dtype=complex)
    lead = C[0]
    if np.any(lead == 0):
        return np.array([_pad(np.roots(C[:, i]), n) for i in range(C.shape[1])])
    comp = np.zeros((C.shape[1], n, n))
    comp[:, 0, :] = -(C[1:] / lead).T
    comp[:, np.arange(1, n), np.arange(n - 1)] = 1.0
    return np.linalg.eigvals(comp)


def _pad(r, n):
    out = np.full(n, -np.inf + 0j)
    out[:r.size] = r
    return out


def closed_loop_poles(num_g, den_g, num_p: np.ndarray, den_p: np.ndarray) -> np.ndarray:
    """Closed-loop poles of 1 + G·P for every plant: roots of den_G·den_P + num_G·num_P.

    Returns
    -------
    ndarray, shape (N, order)
    """
    char = _polyadd(_polymul_batch(den_g, den_p), _polymul_batch(num_g, num_p))
    return _roots_batch(char)


def nyquist_unstable_count(L: np.ndarray, omega: np.ndarray, p_ol: np.ndarray, n_integrators: int):
    """Closed-loop RHP poles from the frequency response (argument principle on the jω axis).

    Parameters
    ----------
    L : ndarray, shape (W, N)
        Loop responses on an increasing grid from near 0 to where |L| ≪ 1.
    omega : ndarray, shape (W,)
    p_ol : ndarray of int, shape (N,)
        Open-loop RHP poles of each loop.
    n_integrators : int
        Open-loop poles at s = 0 (indented to the right: contribute −k·180° to ∠(1+L)).

    Returns
    -------
    z : ndarray of int, shape (N,)
        Closed-loop RHP pole counts.
    conclusive : ndarray of bool
        False where the grid was too coarse (a phase step of 1+L over 120°).
    """
    ph = np.angle(1.0 + L)
    d = np.diff(ph, axis=0)
    d = (d + np.pi) % (2 * np.pi) - np.pi
    conclusive = np.all(np.abs(d) < np.radians(120), axis=0) & np.all(np.isfinite(L), axis=0)
    total = 2.0 * d.sum(axis=0) - n_integrators * np.pi
    # the end points: the arg at ω→0+ (after indentation) and at ∞ are taken from the grid ends
    z = p_ol - np.rint(total / (2 * np.pi)).astype(int)
    return z, conclusive


def _with_mode_bands(dense: np.ndarray, plant) -> np.ndarray:
    """The dense grid plus 41 points across each lightly damped (ζ < 0.2) mode of the nominal
    plant inside the grid's range, so that resonance peaks are not stepped over."""
    roots = np.roots(plant.den_nominal[:, 0]) if plant.den_nominal.shape[0] > 1 else np.zeros(0)
    extra = []
    for r in roots:
        wn = abs(r)
        if wn > 0 and r.imag > 0 and -r.real / wn < 0.2:
            zeta = -r.real / wn
            band = wn * (1 + max(zeta, 1e-4) * np.linspace(-4, 4, 41))
            extra.append(band[(band >= dense.min()) & (band <= dense.max())])
    return np.unique(np.concatenate([dense, *extra])) if extra else dense


class Evaluator:
    """Everything about a design that does not depend on the controller.

    Parameters
    ----------
    plant : UncertainPlant or FrdPlant
    omegas : ndarray
        Design frequencies (rad/s).
    specs : list of Spec
    phase_deg : ndarray
        Nominal-loop phase grid for the bounds.
    dense : ndarray
        Dense frequency grid (rad/s) for L0 and the validation curves.
    method : str
        Bounds method (``"numba"`` or ``"numpy"``).
    template : ExactTemplate, optional
        An exact template (boundary points of the parameter box, the critical region); the
        plant's points must be the template's. None: the plant's grid points are the template.
    """

    def __init__(self, plant, omegas, specs, phase_deg, dense, method="numba", template=None):
        self.plant, self.specs, self.template = plant, specs, template
        self.omegas = np.asarray(omegas, float)
        self.phase_deg = np.asarray(phase_deg, float)
        self.P = plant.response(self.omegas)
        self.P0 = plant.nominal_response(self.omegas)
        if self.P.shape[1] == 0:
            raise DesignError("template: empty (no plant points)")
        if np.any(~np.isfinite(self.P)) or np.any(self.P == 0) or np.any(~np.isfinite(self.P0)) \
                or np.any(self.P0 == 0):
            raise DesignError("frequencies_hz: the plant is zero or infinite at a design frequency")
        self.subsets = template.subsets if template is not None else \
            [np.arange(self.P.shape[1])] * self.omegas.size
        self.bounds = compute_bounds(specs, self.omegas, self.P, self.P0, self.phase_deg, method=method,
                                     template=template, subsets=self.subsets)
        self.polys = plant.has_polynomials
        self.dense = _with_mode_bands(np.asarray(dense, float), plant) if self.polys else self.omegas
        # the plants of the dense-grid validation and the stability checks: with an exact template a
        # coarser sampling of its boundary (robust stability over the whole box is decided by the
        # zero-exclusion test on the value set, not by this sample)
        self.analysis = template.analysis if template is not None else np.arange(self.P.shape[1])
        self.Pd = plant.response(self.dense)[:, self.analysis] if template is None else \
            plant.response_at({k: v[self.analysis] for k, v in plant.grid().items()}, self.dense)
        self.P0d = plant.nominal_response(self.dense)
        self.Wd = [(s.weight(self.dense), s.lower(self.dense) if s.lower is not None else None)
                   for s in specs]
        if self.polys:
            self.num_p, self.den_p = plant.num_coeffs[:, self.analysis], plant.den_coeffs[:, self.analysis]
            den_roots = _roots_batch(self.den_p)
            self.p_ol_plant = np.sum(den_roots.real > 0, axis=1)
            self.int_plant = np.sum(np.abs(den_roots) < 1e-12, axis=1)
            mags = np.abs(np.concatenate([den_roots.ravel(), _roots_batch(self.num_p).ravel()]))
            mags = mags[np.isfinite(mags) & (mags > 0)]
            lo = min(self.omegas.min(), mags.min() if mags.size else self.omegas.min())
            hi = max(self.omegas.max(), mags.max() if mags.size else self.omegas.max())
            grid = [np.logspace(np.log10(lo) - 4, np.log10(hi) + 4, 1500)]
            for r in den_roots[0]:           # resolve lightly damped plant modes
                if np.isfinite(r) and abs(r) > 0:
                    grid.append(abs(r) + abs(r.real) * np.linspace(-30, 30, 121))
            g = np.unique(np.concatenate(grid))
            self.nyq = g[g > 0]
            self.Pn = self.Pd if np.array_equal(self.nyq, self.dense) else \
                plant.response_at({k: v[self.analysis] for k, v in plant.grid().items()}, self.nyq)

    # ------------------------------------------------------------------ per controller
    def margins(self, G: Zpk):
        """Nominal loop at each design frequency and its margin (dB) to the combined and per-spec bounds."""
        L0 = G.response(self.omegas) * self.P0
        ph, mag = nichols(L0)
        out = []
        for f, omega in enumerate(self.omegas):
            Pf = self.P[f][self.subsets[f]]
            (a_lo, a_hi), per_b = allowed_all_at(self.specs, omega, Pf, self.P0[f], ph[f], self.template, f)
            m = margin_db(mag[f], a_lo, a_hi)
            per = [margin_db(mag[f], lo_s, hi_s) for lo_s, hi_s in per_b]
            out.append({"phase_deg": float(ph[f]), "mag_db": float(mag[f]), "margin_db": m, "per_spec": per})
        return out

    def stability(self, G: Zpk):
        """Closed-loop pole check and Nyquist count for the nominal and every template plant."""
        if not self.polys:
            return {"checked": False, "reason": "FRD plant: no polynomials", "robust": None, "nominal": None}
        num_g, den_g = G.num_den()
        if G.delay:
            pn, pd = pade(G.delay)
            num_g, den_g = np.convolve(num_g, pn), np.convolve(den_g, pd)
        poles = closed_loop_poles(num_g, den_g, self.num_p, self.den_p)
        max_re = np.max(poles.real, axis=1) if poles.shape[1] else np.full(poles.shape[0], -np.inf)
        stable = max_re < 0
        nom_poles = closed_loop_poles(num_g, den_g, self.plant.num_nominal, self.plant.den_nominal)
        nom_re = float(np.max(nom_poles.real)) if nom_poles.shape[1] else -np.inf
        # Nyquist second check on the frequency response
        g_poles = G.poles
        p_ol = self.p_ol_plant + int(np.sum(g_poles.real > 0))
        n_int = self.int_plant + int(np.sum(np.abs(g_poles) < 1e-12))
        if np.any((np.abs(g_poles.real) < 1e-12) & (np.abs(g_poles) >= 1e-12)):
            nyq_ok = np.zeros(stable.shape, bool)
            nyq_z = np.full(stable.shape, -1)
        else:
            L = G.response(self.nyq)[:, None] * self.Pn
            nyq_z = np.empty(stable.shape, int)
            nyq_ok = np.empty(stable.shape, bool)
            for k in np.unique(n_int):
                sel = n_int == k
                z, ok = nyquist_unstable_count(L[:, sel], self.nyq, p_ol[sel], int(k))
                nyq_z[sel], nyq_ok[sel] = z, ok
        agree = ~nyq_ok | ((nyq_z == 0) == stable)
        zx = {}
        vs = self.template.value_set if self.template is not None else None
        if vs is not None:
            ok, w_bad = vs.zero_excluded(np.concatenate([[0.0], self.nyq]), num_g, den_g)
            zx = {"zero_exclusion": {"ok": ok, "omega_hz": None if w_bad is None else w_bad / (2 * np.pi),
                                     "exact": vs.exact},
                  "robust_over_box": bool(nom_re < 0 and ok)}
        return {
            "checked": True,
            "nominal": bool(nom_re < 0),
            "nominal_max_real_pole": nom_re,
            # the nominal closed loop's poles [re, im] (the designer draws them when unstable)
            "nominal_poles": [[round(float(p.real), 6), round(float(p.imag), 6)]
                              for p in (nom_poles[0] if nom_poles.shape[1] else []) if np.isfinite(p)],
            # every sampled plant stable, and (exact template) no plant of the box with a pole on jω
            "robust": bool(np.all(stable) and zx.get("zero_exclusion", {}).get("ok", True)),
            "n_unstable_plants": int(np.sum(~stable)),
            "unstable_plants": self.analysis[np.flatnonzero(~stable)].tolist(),
            "n_plants_checked": int(stable.size),
            "max_real_pole": max_re.tolist(),
            "nyquist_unstable_poles": nyq_z.tolist(),
            "nyquist_conclusive": bool(np.all(nyq_ok)),
            "checks_agree": bool(np.all(agree)),
            "delay_pade_order": 4 if G.delay else 0,
            **zx,
        }

    def validation(self, G: Zpk, F: Zpk | None = None):
        """Worst case over the template of each spec's closed-loop function on the dense grid."""
        from rt_engine.core.qft.autoshape_cost import KIND, worst_over_plants

        Gd = G.response(self.dense)[:, None]
        # max over the plants of |T|, |S|, |P·S| in one compiled pass (|G·S| = |G|·max|S|)
        t_max, _, s_max, ps_max = (x[0] for x in worst_over_plants(self.Pd, np.ascontiguousarray(Gd.T)))
        worst_of = {"T": t_max, "S": s_max, "PS": ps_max, "GS": np.abs(Gd[:, 0]) * s_max}
        out = []
        for s, (w, wl) in zip(self.specs, self.Wd, strict=True):
            if s.type == "tracking":
                v = closed_loop(s.type, self.Pd, Gd)
                if F is not None:
                    fv = np.abs(F.response(self.dense))[:, None] * v
                    worst_hi, worst_lo = fv.max(axis=1), fv.min(axis=1)
                    m = np.minimum(20 * np.log10(w / worst_hi), 20 * np.log10(worst_lo / wl))
                    out.append({"spec": s.name, "type": s.type, "worst_db": _db(worst_hi).tolist(),
                                "worst_low_db": _db(worst_lo).tolist(), "bound_db": _db(w).tolist(),
                                "bound_low_db": _db(wl).tolist(), "margin_db": float(np.min(m)),
                                "ok": bool(np.min(m) >= -1e-9), "with_prefilter": True})
                    continue
                with np.errstate(all="ignore"):
                    spread = v.max(axis=1) / v.min(axis=1)
                m = 20 * np.log10((w / wl) / spread)
                out.append({"spec": s.name, "type": s.type, "worst_db": _db(spread).tolist(),
                            "bound_db": _db(w / wl).tolist(), "margin_db": float(np.min(m)),
                            "ok": bool(np.min(m) >= -1e-9), "with_prefilter": False})
                continue
            worst = worst_of[KIND[s.type]]
            with np.errstate(divide="ignore"):
                m = 20 * np.log10(w / worst)
            k = int(np.argmin(m))
            out.append({"spec": s.name, "type": s.type, "worst_db": _db(worst).tolist(),
                        "bound_db": _db(w).tolist(), "margin_db": float(m[k]),
                        "worst_at_hz": float(self.dense[k] / (2 * np.pi)), "ok": bool(m[k] >= -1e-9)})
        return out

    def recheck(self, G: Zpk):
        """Bounds-free check: every spec at every design frequency for every template point.

        With an exact template the points are the template's boundary (where each spec's worst
        case is, by the maximum-modulus principle); a nominal loop in the critical region (some
        plant inside the template has L = −1 there) makes every spec infinite at that frequency.
        ``worst_point`` is the index of the template point with the worst value.
        """
        Gw = G.response(self.omegas)[:, None]
        crit = np.zeros(self.omegas.size, bool)
        if self.template is not None:
            L0 = Gw[:, 0] * self.P0
            crit = np.array([bool(self.template.critical_at(f, L0[f:f + 1])[0])
                             for f in range(self.omegas.size)])
        rows = []
        for s in self.specs:
            v = closed_loop(s.type, self.P, Gw)
            w = s.weight(self.omegas)
            for f in range(self.omegas.size):
                if s.type == "tracking":
                    with np.errstate(all="ignore"):
                        val = float(v[f].max() / v[f].min())
                    val = np.inf if np.isnan(val) else val
                    lim = float(w[f] / s.lower(self.omegas)[f])
                    k = int(np.argmax(v[f]))
                else:
                    k = int(np.argmax(np.nan_to_num(v[f], nan=np.inf)))
                    val, lim = float(v[f][k]), float(w[f])
                if crit[f]:
                    val = np.inf
                rows.append({"spec": s.name, "f_hz": float(self.omegas[f] / (2 * np.pi)), "worst": val,
                             "limit": lim, "ok": bool(val <= lim * (1 + 1e-9)), "worst_point": k,
                             "critical": bool(crit[f])})
        return rows

    def loop_curve(self, G: Zpk):
        """L0 on the dense grid: frequency (Hz), unwrapped phase (deg), magnitude (dB)."""
        L0 = G.response(self.dense) * self.P0d
        ph = np.degrees(np.unwrap(np.angle(L0)))
        if ph.size:   # place the curve so its design-frequency points sit in (−360, 0]
            ph -= 360.0 * np.ceil(ph[0] / 360.0) if ph[0] > 0 else 0.0
        return {"f_hz": (self.dense / (2 * np.pi)).tolist(), "phase_deg": ph.tolist(),
                "mag_db": _db(L0).tolist()}


def _db(x):
    with np.errstate(divide="ignore"):
        return 20 * np.log10(np.abs(np.asarray(x)))
