// QFT designer chart maths, pure (no DOM, no Plotly; unit-tested with `node --test`): the
// forbidden side of a bound as filled polygons, M-circle label positions, the lead/lag element a
// horizontal drag on the Nichols chart adds, frequency marks along L0, a bounded undo history.

export const CLIP_DB = 400; // "unbounded" ends of a bound drawn this far out (off any sensible view)

/**
 * The forbidden |L0| intervals (dB) at one phase: the complement of the allowed ones.
 * `allowed` is [[lo, hi], ...] with null = unbounded (lo null: down to −∞ dB, hi null: to +∞);
 * [] means nothing is allowed (the whole column is forbidden); null (no constraint) forbids nothing.
 */
export function forbiddenIntervals(allowed, clip = CLIP_DB) {
  if (allowed === null || allowed === undefined) return [];
  const ivs = allowed
    .map(([lo, hi]) => [lo === null ? -Infinity : lo, hi === null ? Infinity : hi])
    .sort((a, b) => a[0] - b[0]);
  const out = [];
  let cur = -Infinity;
  for (const [lo, hi] of ivs) {
    if (lo > cur) out.push([Math.max(cur, -clip), Math.min(lo, clip)]);
    cur = Math.max(cur, hi);
  }
  if (cur < Infinity) out.push([Math.max(cur, -clip), clip]);
  return out.filter(([a, b]) => b > a);
}

/**
 * Forbidden regions of a bound over the phase grid as polygons {x, y} (null-separated subpaths,
 * for one Plotly scatter with fill "toself"): consecutive phases with the same number of
 * forbidden intervals of the same kind form one strip per interval (its upper edge forward, lower edge back).
 * Also returns the bound's edges (finite interval ends) as null-separated lines.
 */
export function boundRegions(bound, phases, clip = CLIP_DB) {
  const cols = bound.map((a) => forbiddenIntervals(a, clip));
  const x = [];
  const y = [];
  const ex = [];
  const ey = [];
  let start = 0;
  const flush = (end) => {
    // columns start..end-1 have the same count
    const n = cols[start].length;
    if (end - start < 1 || n === 0) return;
    // a lone column is widened to half a grid step either side, so it is visible
    const idx = [];
    for (let i = start; i < end; i++) idx.push(i);
    const xs = idx.map((i) => phases[i]);
    if (xs.length === 1) {
      const step = phases.length > 1 ? Math.abs(phases[1] - phases[0]) / 2 : 0.5;
      xs.splice(0, 1, phases[start] - step, phases[start] + step);
      idx.push(start);
    }
    for (let k = 0; k < n; k++) {
      const hi = idx.map((i) => cols[i][k][1]);
      const lo = idx.map((i) => cols[i][k][0]);
      for (let j = 0; j < xs.length; j++) { x.push(xs[j]); y.push(hi[j]); }
      for (let j = xs.length - 1; j >= 0; j--) { x.push(xs[j]); y.push(lo[j]); }
      x.push(xs[0], null);
      y.push(hi[0], null);
      for (const edge of [hi, lo]) {
        if (edge.every((v) => Math.abs(v) >= clip)) continue;
        for (let j = 0; j < xs.length; j++) {
          ex.push(Math.abs(edge[j]) >= clip ? null : xs[j]);
          ey.push(Math.abs(edge[j]) >= clip ? null : edge[j]);
        }
        ex.push(null);
        ey.push(null);
      }
    }
  };
  // the run breaks where the count or the kind of an interval (an end clipped or not) changes
  const sig = cols.map((c) => c.map(([a, b]) => `${a <= -clip ? "-" : "a"}${b >= clip ? "+" : "b"}`).join());
  for (let i = 1; i <= cols.length; i++) {
    if (i === cols.length || sig[i] !== sig[start]) {
      flush(i);
      start = i;
    }
  }
  return { x, y, edges: { x: ex, y: ey } };
}

/** Where to write an M-circle's level: at `phase` (−180° for M > 0 dB, the circle's top). */
export function mCircleLabel(levelDb, phase = null) {
  const m = 10 ** (levelDb / 20);
  // on the ray arg L = −180°: L = −r, |T| = r/|1 − r| = m
  const r = m > 1 ? m / (m - 1) : m / (1 + m);
  return { x: phase ?? -180, y: 20 * Math.log10(r), text: `${levelDb} dB` };
}

/**
 * The lead (phaseDeg > 0) or lag (< 0) element centred at `w` rad/s adding `phaseDeg` there with
 * no magnitude change at `w`: zero at −w/√a, pole at −w·√a, gain ×√a, √a = tan((φ + 90°)/2).
 */
export function leadLag(w, phaseDeg) {
  const phi = Math.max(-80, Math.min(80, phaseDeg));
  const ra = Math.tan(((phi + 90) * Math.PI) / 360);
  return { zero: -w / ra, pole: -w * ra, gainFactor: ra, phaseDeg: phi };
}

/** Round a number to `digits` significant digits (for display and for the editor's fields). */
export function round(x, digits = 4) {
  if (!Number.isFinite(x) || x === 0) return x;
  return Number(x.toPrecision(digits));
}

/** 1-2-5 frequency marks (Hz) inside [fLo, fHi]. */
export function frequencyMarks(fLo, fHi) {
  const out = [];
  for (let d = Math.floor(Math.log10(fLo)); d <= Math.ceil(Math.log10(fHi)); d++) {
    for (const m of [1, 2, 5]) {
      const f = m * 10 ** d;
      if (f >= fLo && f <= fHi) out.push(round(f, 3));
    }
  }
  return out;
}

/** Index of the grid value nearest to `v`. */
export function nearestIndex(grid, v) {
  let k = 0;
  for (let i = 1; i < grid.length; i++) if (Math.abs(grid[i] - v) < Math.abs(grid[k] - v)) k = i;
  return k;
}

/** Undo/redo of snapshots (deep-copied through JSON), at most `limit` kept. */
export class History {
  constructor(limit = 100) {
    this.limit = limit;
    this.past = [];
    this.future = [];
  }

  /** Record the state before an edit. */
  push(state) {
    const s = JSON.stringify(state);
    if (this.past.length && this.past[this.past.length - 1] === s) return;
    this.past.push(s);
    if (this.past.length > this.limit) this.past.shift();
    this.future = [];
  }

  undo(current) {
    if (!this.past.length) return null;
    this.future.push(JSON.stringify(current));
    return JSON.parse(this.past.pop());
  }

  redo(current) {
    if (!this.future.length) return null;
    this.past.push(JSON.stringify(current));
    return JSON.parse(this.future.pop());
  }

  get canUndo() { return this.past.length > 0; }

  get canRedo() { return this.future.length > 0; }
}
