"""Exact templates: the boundary of the plant's value set at each design frequency, computed.

Why the boundary is enough. Every spec bounds the modulus of a function of the template point
t = P/P0 that is holomorphic in t except at the one point where the loop is critical
(L0·t = −1): |L/(1+L)|, |1/(1+L)|, |P/(1+L)|, |G/(1+L)| (and, for tracking, max|T| and min|T|).
By the maximum-modulus principle its worst case over the template K is on the boundary ∂K,
unless the critical point lies inside K, where every spec is violated. So a bound computed from
points on ∂K, with the "critical region" {L0 : −1/L0 ∈ K} removed, is the bound of the whole
continuous template (see :class:`CriticalRegion`).

Where the boundary is. With the discrete parameters fixed (each combination is one template;
the template is their union), the interval parameters span a box. A boundary point of the
image of a box under a smooth map to the plane is the image of a point on one of the box's
edges (1-D faces), or of a fold (a point where the map's Jacobian restricted to a face, or in
the interior, has rank < 2). So: every vertex, every edge — sampled adaptively until the
polyline through the samples moves by less than ``tol`` when refined (midpoint test in the
log plane, distances in dB with 1 dB ≡ 6.6° of phase: |Δ ln P|·20/ln 10) and no two neighbours
are more than ``max_spacing`` apart — and the
folds found on the 2-D faces (sign change of the Jacobian determinant on a grid, located by
bisection). A parameter spanning a decade or more is sampled logarithmically.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from rt_engine.core.qft.plant import DesignError, UncertainPlant
from rt_engine.core.qft.template_sampling import (
    Box,
    affine,
    edge_response,
    face_folds,
    interior_fold_warning,
    refine_edges,
    tangency_points,
    thin,
    zero_in_hull,
)

__all__ = ["TemplateOptions", "ExactTemplate", "ValueSet", "parse_template_options", "exact_template"]

_DB = 20.0 / np.log(10.0)
_KEYS = {"method", "tol", "max_spacing", "max_points", "initial"}


@dataclass(frozen=True)
class TemplateOptions:
    """How templates are computed.

    Parameters
    ----------
    method : str
        ``"exact"`` (default: boundary computed as described in the module docstring) or
        ``"grid"`` (the Cartesian grid of ``n`` points per interval, as before).
    tol : float
        Outline tolerance in dB of the log plane (1 dB ≡ 6.6° of phase): refinement stops when every edge's
        midpoints lie within ``tol`` of the chords between their neighbours.
    max_spacing : float
        Largest distance between neighbouring outline points (same unit): the bounds are
        computed from the points, so they must be close enough for the forbidden shapes of
        neighbouring points to overlap.
    max_points : int
        Refinement budget (parameter points over all edges); reaching it is "not converged".
    initial : int
        Points per edge before refinement.
    """

    method: str = "exact"
    tol: float = 0.01
    max_spacing: float = 0.25
    max_points: int = 6000
    initial: int = 9


def parse_template_options(raw) -> TemplateOptions:
    """``"template"`` field of a description: None, ``"exact"``/``"grid"`` or an options object."""
    if raw is None:
        return TemplateOptions()
    if isinstance(raw, str):
        raw = {"method": raw}
    if not isinstance(raw, Mapping):
        raise DesignError("template: expected 'exact', 'grid' or {method, tol, max_spacing, max_points}")
    unknown = set(raw) - _KEYS
    if unknown:
        raise DesignError(f"template.{sorted(unknown)[0]}: unknown field; "
                          f"allowed: {', '.join(sorted(_KEYS))}")
    method = raw.get("method", "exact")
    if method not in ("exact", "grid"):
        raise DesignError(f"template.method: must be 'exact' or 'grid', got {method!r}")
    out = {"method": method}
    for key, lo, hi in (("tol", 1e-4, 10.0), ("max_spacing", 1e-3, 90.0)):
        if key in raw:
            v = raw[key]
            if isinstance(v, bool) or not isinstance(v, int | float) or not lo <= v <= hi:
                raise DesignError(f"template.{key}: must be a number in [{lo:g}, {hi:g}], got {v!r}")
            out[key] = float(v)
    for key, lo, hi in (("max_points", 10, 200000), ("initial", 2, 1000)):
        if key in raw:
            v = raw[key]
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise DesignError(f"template.{key}: must be an integer in [{lo}, {hi}], got {v!r}")
            out[key] = v
    return TemplateOptions(**out)


@dataclass
class ValueSet:
    """The value sets of the plant's numerator and denominator over the parameter boxes.

    For coefficients affine in the interval parameters, q ↦ D(jω, q) + G(jω)·N(jω, q) is affine,
    so its image of a box is the convex hull of the vertices' values (a zonotope) and "0 in the
    value set" — some plant of the box has a closed-loop pole at jω — is decided exactly by a
    hull test. Otherwise each box is cut into cells and each cell's hull is used (conservative).
    Used for the zero-exclusion test of robust stability over the whole continuous box.

    Attributes
    ----------
    num, den : ndarray, shape (n_coef, C, V)
        Coefficients at the V vertices of C cells.
    exact : bool
        True when every coefficient is affine in the interval parameters (one cell per box).
    """

    num: np.ndarray
    den: np.ndarray
    exact: bool

    def zero_excluded(self, omega: np.ndarray, num_g: np.ndarray, den_g: np.ndarray, delay: float = 0.0):
        """Whether 0 stays out of the characteristic value set {den_G·D + e^{−jωτ} num_G·N} on a grid.

        Returns
        -------
        ok : bool
            No grid frequency where 0 is inside a cell's hull.
        omega_bad : float or None
            The first such frequency (rad/s).
        """
        from rt_engine.core.qft.plant import polyval_batch

        s = 1j * np.asarray(omega, dtype=float)
        shape = self.num.shape[1:]
        N = polyval_batch(self.num.reshape(self.num.shape[0], -1), s).reshape(s.size, *shape)
        D = polyval_batch(self.den.reshape(self.den.shape[0], -1), s).reshape(s.size, *shape)
        g_n = np.polyval(num_g, s) * np.exp(-s * delay)
        g_d = np.polyval(den_g, s)
        vals = g_d[:, None, None] * D + g_n[:, None, None] * N
        bad = zero_in_hull(vals).any(axis=1)
        if bad.any():
            return False, float(omega[int(np.argmax(bad))])
        return True, None


@dataclass
class ExactTemplate:
    """An exact template: its parameter points, outline loops, value set, per-frequency subsets.

    Attributes
    ----------
    points : dict
        Parameter name -> values, one entry per template point (the union over design
        frequencies and discrete combinations).
    outlines : list of ndarray of int
        Closed (or, for one interval parameter, open) loops of point indices: the image of the
        boundary of each 2-D face of each box, in order; drawn as the template's outline.
    value_set : ValueSet or None
        For the zero-exclusion test of robust stability.
    fine : list of ndarray of complex
        Per design frequency, the plant halfway between neighbouring points of that frequency's
        subset along every edge (with the subset: a 2× finer boundary, for :meth:`forbidden`).
    subsets : list of ndarray of int
        Per design frequency, the points that frequency needs (an edge refined for another
        frequency's larger template is thinned back to ``tol``/``max_spacing`` at this one).
    P, P0 : ndarray
        The template points and the nominal plant at the design frequencies.
    analysis : ndarray of int
        A coarser sample of the boundary (tolerance 10·tol, spacing 2 dB at every design
        frequency) for the dense-grid validation and the closed-loop pole check.
    report : dict
        ``method``, ``tol``, ``max_spacing``, ``n_points``, ``converged``, ``max_outline_error``,
        ``max_point_spacing``, ``folds``, ``critical_region``, ``warnings``.
    closed : list of bool, optional
        Per outline: True for the boundary loop of a 2-D face (encloses part of the template),
        False for a one-parameter box's edge or a single point (encloses nothing). None: all
        loops of three or more points are taken as closed.
    """

    points: dict
    outlines: list
    value_set: ValueSet | None
    report: dict = field(default_factory=dict)
    subsets: list = field(default_factory=list)
    fine: list | None = None
    P: np.ndarray | None = None
    P0: np.ndarray | None = None
    analysis: np.ndarray | None = None
    closed: list | None = None

    def forbidden(self, f: int, specs, omega: float, P0: complex, L0: np.ndarray) -> np.ndarray:
        """Whether nominal loop values ``L0`` at design frequency ``f`` violate a spec halfway
        between neighbouring boundary points: used to drop the thin spurious allowed gaps a
        finite point set leaves between the forbidden shapes of neighbouring points (the points
        themselves already allow ``L0`` where this is asked)."""
        from rt_engine.core.qft.specs import closed_loop

        L0 = np.atleast_1d(np.asarray(L0, dtype=complex))
        bad = np.zeros(L0.shape, bool)
        if self.fine is None or not L0.size:
            return bad
        G = (L0 / P0)[:, None]
        Pf = self.fine[f][None, :]
        for s in specs:
            w = float(s.weight(np.array([omega]))[0])
            v = closed_loop(s.type, Pf, G)
            if s.type == "tracking":
                wl = float(s.lower(np.array([omega]))[0])
                with np.errstate(all="ignore"):
                    bad |= ~(v.max(axis=1) / v.min(axis=1) <= (w / wl) * (1 + 1e-9))
            else:
                bad |= ~np.all(v <= w * (1 + 1e-9), axis=1)
        return bad

    def critical_cuts(self, f: int, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The critical intervals of |L0| along each phase ray: where −1/L0 lies inside the template.

        In the log plane of t = P/P0 the ray L0 = ℓe^{jψ} maps −1/L0 onto the vertical line
        ∠t = π − ψ at ln|t| = −ln ℓ, so the critical set is the cut of the template's outline
        polygons by that line (even–odd rule), read back as ℓ = 1/|t|.

        Parameters
        ----------
        f : int
            Design frequency index.
        psi : ndarray, shape (Q,)
            Phases (rad).

        Returns
        -------
        c_lo, c_hi : ndarray, shape (Q, J)
            Open critical ℓ-intervals per phase, NaN-padded (J ≥ 1); cached per frequency and
            phase grid (template geometry only: shared by every spec and every call). Do not
            modify them.
        """
        psi = np.atleast_1d(np.asarray(psi, dtype=float))
        cache = self.__dict__.setdefault("_cuts", {})
        key = (f, psi.size, hash(psi.tobytes()))
        if key not in cache:
            if len(cache) > 64:
                cache.clear()
            cache[key] = self._critical_cuts(f, psi)
        return cache[key]

    def _critical_cuts(self, f: int, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q_n = psi.size
        qs, ys, ls = [], [], []
        for li, (x, y) in enumerate(self._loop_coords(f)):
            x0 = x.min()
            theta = np.mod(np.pi - psi - x0, 2 * np.pi) + x0          # the representative ≥ x.min()
            order = np.argsort(theta, kind="stable")
            ts = theta[order]
            xa, xb, ya, yb = x[:-1], x[1:], y[:-1], y[1:]
            lo, hi = np.minimum(xa, xb), np.maximum(xa, xb)
            i0 = np.searchsorted(ts, lo, side="left")                  # phases with lo <= θ < hi
            i1 = np.searchsorted(ts, hi, side="left")
            cnt = i1 - i0
            if not cnt.sum():
                continue
            seg = np.repeat(np.arange(xa.size), cnt)
            pos = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(i0, cnt)
            t = ts[pos]
            with np.errstate(all="ignore"):
                yc = ya[seg] + (yb[seg] - ya[seg]) * (t - xa[seg]) / (xb[seg] - xa[seg])
            qs.append(order[pos])
            ys.append(yc)
            ls.append(np.full(yc.size, li))
        if not qs:
            return np.full((q_n, 1), np.nan), np.full((q_n, 1), np.nan)
        # even–odd within each loop (a face's image), then the union over loops: the faces of a
        # box with three or more parameters overlap, and an even–odd count across overlapping
        # loops would leave out their overlap
        q, y, lp = np.concatenate(qs), np.concatenate(ys), np.concatenate(ls)
        key = q * (lp.max() + 1) + lp
        o = np.lexsort((y, key))
        q, y, key = q[o], y[o], key[o]
        start = np.searchsorted(key, key, side="left")
        rank = np.arange(q.size) - start
        n = np.searchsorted(key, key, side="right") - start
        use = rank < (n - n % 2)                                        # even–odd pairs only
        q, y, rank = q[use], y[use], rank[use]
        if not q.size:
            return np.full((q_n, 1), np.nan), np.full((q_n, 1), np.nan)
        first = rank % 2 == 0
        qp = q[first]                                                   # one row per cut, by q
        j = np.arange(qp.size) - np.searchsorted(qp, qp, side="left")
        c_lo = np.full((q_n, int(j.max()) + 1), np.nan)
        c_hi = c_lo.copy()
        c_hi[qp, j] = np.exp(-y[first])                               # |t| low end -> ℓ high end
        c_lo[qp, j] = np.exp(-y[~first])
        return c_lo, c_hi

    def bound_points(self, f: int, subset: np.ndarray) -> np.ndarray:
        """The points of ``subset`` (indices into the template at frequency f) the bounds need:
        without the edge points that lie strictly inside another face's outline.

        Such a point is interior to the template, and every spec's worst case over the template
        is on its boundary except in the critical region (module docstring), which the bounds
        remove separately (:meth:`critical_cuts`). With three or more interval parameters most
        of the box's edges map inside the template (vibration-model: half of the points). Points
        on no outline (folds) are kept. A point within 1e-9 (log plane) of another outline, or
        of one that winds round t = 0, is kept.
        """
        cache = self.__dict__.setdefault("_bound_points", {})
        key = (f, subset.size, int(subset.sum()))
        if key not in cache:
            from rt_engine.core.qft.template_sampling import strictly_inside_loops

            t = self.P[f][subset] / self.P0[f]
            px, py = np.angle(t), np.log(np.abs(t))
            drop = np.zeros(subset.size, bool)
            on_loop = np.zeros(subset.size, bool)
            for li, (x, y) in zip(self._closed_loop_ids(), self._loop_coords(f), strict=True):
                loop = self.outlines[li]
                member = np.isin(subset, loop)
                on_loop |= member
                drop |= strictly_inside_loops(px, py, x, y, 1e-9) & ~member
            cache[key] = subset[~(drop & on_loop)]
        return cache[key]

    def _closed_loop_ids(self) -> list:
        return [i for i, loop in enumerate(self.outlines)
                if loop.size >= 3 and (self.closed is None or self.closed[i])]

    def critical_at(self, f: int, L0: np.ndarray) -> np.ndarray:
        """Whether nominal loop values ``L0`` at design frequency ``f`` are critical (some plant
        inside the template has L = −1)."""
        L0 = np.atleast_1d(np.asarray(L0, dtype=complex))
        lo, hi = self.critical_cuts(f, np.angle(L0))
        ell = np.abs(L0)[:, None]
        return np.any((ell > lo) & (ell < hi), axis=1)

    def display_outlines(self, f: int, tol: float = 0.05, spacing: float = 1.0) -> list:
        """The outline loops at frequency f as complex P values, thinned for drawing."""
        out = []
        for loop in self.outlines:
            P = self.P[f][loop]
            if P.size > 2:
                P = P[thin(P, tol, spacing)]
            out.append(P)
        return out

    def _loop_coords(self, f: int):
        """Closed outline loops at frequency f in the log plane of t = P/P0: (∠t unwrapped, ln|t|)."""
        cache = self.__dict__.setdefault("_loops", {})
        if f not in cache:
            out = []
            for li in self._closed_loop_ids():
                t = self.P[f][self.outlines[li]] / self.P0[f]
                x = np.unwrap(np.angle(np.append(t, t[0])))
                if abs(x[-1] - x[0]) > np.pi:          # the loop winds round t = 0: no interior test
                    x = np.array([0.0, 0.0, 0.0, 0.0])  # an empty polygon (keeps the loops aligned)
                    out.append((x, np.zeros(4)))
                    continue
                x[-1] = x[0]
                out.append((x, np.log(np.abs(np.append(t, t[0])))))
            cache[f] = out
        return cache[f]


def _value_set(boxes, rng) -> ValueSet | None:
    boxes = [b for b in boxes if b.n >= 1]
    if not boxes:
        return None
    exact = all(affine(b, rng) for b in boxes)
    nums, dens = [], []
    for b in boxes:
        cells = 1 if exact else max(2, int(round(256 ** (1 / b.n))))
        edges = np.linspace(0, 1, cells + 1)
        corners = np.array(list(itertools.product((0, 1), repeat=b.n)))
        for idx in itertools.product(range(cells), repeat=b.n):
            U = edges[np.array(idx)[None, :] + corners]
            num, den = b.plant.coeffs_at(b.values(U))
            nums.append(num)
            dens.append(den)
    # pad to one vertex count (boxes of different dimension: repeat the last vertex)
    v = max(x.shape[1] for x in nums)
    pad = [lambda x: np.concatenate([x, np.repeat(x[:, -1:], v - x.shape[1], axis=1)], axis=1)][0]
    num = np.stack([pad(x) for x in nums], axis=1)
    den = np.stack([pad(x) for x in dens], axis=1)
    return ValueSet(num, den, exact)


def _face_loops(b_i: int, n: int, edge_index: dict) -> list:
    """Point-index loops around each 2-D face of box ``b_i`` (its single edge when n = 1)."""
    if n == 1:
        return [edge_index[(b_i, 0, (0.0,))]]
    loops = []
    for i, j in itertools.combinations(range(n), 2):
        others = [k for k in range(n) if k not in (i, j)]
        for bits in itertools.product((0.0, 1.0), repeat=len(others)):
            def edge(dim, fixed, bits=bits, others=others, i=i, j=j):
                c = np.zeros(n)
                c[others] = bits
                c[j if dim == i else i] = fixed
                return edge_index[(b_i, dim, tuple(c))]
            loops.append(np.concatenate([edge(i, 0.0), edge(j, 1.0)[1:], edge(i, 1.0)[::-1][1:],
                                         edge(j, 0.0)[::-1][1:]]))
    return loops


def exact_template(plant: UncertainPlant, omegas: np.ndarray, opts: TemplateOptions, specs=None,
                   psi_deg=None) -> ExactTemplate:
    """Compute the template boundary points at the design frequencies (see the module docstring).

    Parameters
    ----------
    plant : UncertainPlant
    omegas : ndarray
        Design frequencies (rad/s).
    opts : TemplateOptions
    specs : list of Spec, optional
    psi_deg : ndarray, optional
        With the specs and the bounds' phase grid: the window-tangency points are added
        (:func:`tangency_points`).

    Returns
    -------
    ExactTemplate
    """
    omegas = np.asarray(omegas, dtype=float)
    intervals = [p for p in plant.params if p.kind == "interval"]
    others = [p for p in plant.params if p.kind != "interval"]
    boxes = [Box(plant, intervals, dict(zip([p.name for p in others], combo, strict=True)))
             for combo in itertools.product(*[p.values for p in others])]
    edges, converged, err, spacing = refine_edges(boxes, omegas, opts)
    P0 = plant.nominal_response(omegas)
    n_tangency = 0
    if specs is not None and psi_deg is not None:
        n_tangency = tangency_points(boxes, edges, omegas, specs, np.radians(psi_deg), P0)
    else:
        for e in edges:
            e["keep"] = np.zeros((omegas.size, e["u"].size), bool)
    rng = np.random.default_rng(0)
    warnings = []
    chunks_U, chunks_box = [], []
    outlines, closed = [], []
    offset = 0
    # one box, no interval parameter: its single point
    for b_i, box in enumerate(boxes):
        if box.n == 0:
            chunks_U.append(np.zeros((1, 0)))
            chunks_box.append(np.array([b_i]))
            outlines.append(np.array([offset]))
            closed.append(False)
            offset += 1
    edge_index = {}
    for e in edges:
        U = np.repeat(e["corner"][None, :], e["u"].size, axis=0)
        U[:, e["dim"]] = e["u"]
        chunks_U.append(U)
        chunks_box.append(np.full(e["u"].size, e["box"]))
        edge_index[(e["box"], e["dim"], tuple(e["corner"]))] = offset + np.arange(e["u"].size)
        offset += e["u"].size
    n_fold_faces = 0
    for b_i, box in enumerate(boxes):
        folds, nf = face_folds(box, omegas)
        n_fold_faces += nf
        if folds.shape[0]:
            chunks_U.append(folds)
            chunks_box.append(np.full(folds.shape[0], b_i))
            offset += folds.shape[0]
        if interior_fold_warning(box, omegas):
            warnings.append("a fold may lie inside the parameter box (Jacobian of rank < 2 in the "
                            "interior): the template can extend beyond its faces' images")
    for b_i, box in enumerate(boxes):
        loops = _face_loops(b_i, box.n, edge_index)
        outlines.extend(loops)
        closed.extend([box.n >= 2] * len(loops))
    names = [p.name for p in intervals]
    values = {p.name: [] for p in plant.params}
    for U, bidx in zip(chunks_U, chunks_box, strict=True):
        for b_i in np.unique(bidx):
            sel = bidx == b_i
            vals = boxes[b_i].values(U[sel])
            for k in values:
                values[k].append(vals[k])
    points = {k: np.concatenate(v) for k, v in values.items()} if values else {}
    n_points = offset
    if not converged:
        warnings.append(f"template outline not converged: the refinement budget of {opts.max_points} "
                        f"points was reached (outline error {err:.3g} dB, spacing {spacing:.3g} dB); "
                        "raise template.max_points or tol")
    subsets = []
    always = np.setdiff1d(np.arange(n_points),
                          np.concatenate([edge_index[k] for k in edge_index]) if edge_index else [])
    fine = []
    analysis = [always]
    for f in range(omegas.size):
        idx = [always]
        mids_f = []
        for e in edges:
            ids = edge_index[(e["box"], e["dim"], tuple(e["corner"]))]
            kept = np.union1d(thin(e["P"][f], opts.tol, opts.max_spacing), np.flatnonzero(e["keep"][f]))
            idx.append(ids[kept])
            analysis.append(ids[thin(e["P"][f], 10 * opts.tol, 2.0)])
            uk = e["u"][kept]
            if uk.size > 1:
                mids_f.append(edge_response(boxes, e, 0.5 * (uk[:-1] + uk[1:]), omegas[f:f + 1])[0])
        subsets.append(np.unique(np.concatenate(idx)))
        fine.append(np.concatenate(mids_f) if mids_f else np.zeros(0, complex))
    crit = _value_set(boxes, rng)
    if crit is not None and not crit.exact:
        warnings.append("coefficients are not affine in the interval parameters: robust stability over "
                        "the box (zero exclusion) is tested on cell hulls — conservative")
    report = {
        "method": "exact", "tol": opts.tol, "max_spacing": opts.max_spacing, "n_points": int(n_points),
        "n_points_per_frequency": [int(x.size) for x in subsets],
        "n_boxes": len(boxes), "interval_params": names, "converged": bool(converged),
        "max_outline_error": float(err), "max_point_spacing": float(spacing),
        "faces_with_folds": int(n_fold_faces), "tangency_points": int(n_tangency),
        "value_set": None if crit is None else ("exact (affine coefficients)" if crit.exact
                                                else "conservative (cell hulls)"),
        "warnings": warnings,
    }
    analysis = np.unique(np.concatenate(analysis))
    report["n_points_analysis"] = int(analysis.size)
    return ExactTemplate(points, outlines, crit, report, subsets, fine,
                         plant.response_at(points, omegas), plant.nominal_response(omegas), analysis,
                         closed)
