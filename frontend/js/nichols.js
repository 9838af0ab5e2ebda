// Nichols-plane maths in the browser: controller frequency responses, the M-circle / N-contour
// grid and phase unwrapping. Pure (no DOM, no Plotly); unit-tested with `node --test`.

/** Normalise a root given as a number, [re, im] or {re, im} to [re, im]. */
export function toRoot(r, field = "root") {
  if (typeof r === "number") return [r, 0];
  if (Array.isArray(r) && r.length === 2) return [Number(r[0]), Number(r[1])];
  if (r && typeof r === "object" && "re" in r) return [Number(r.re), Number(r.im || 0)];
  throw new RangeError(`${field}: expected a number or [re, im], got ${JSON.stringify(r)}`);
}

/** Complex value of gain * prod(s - z) / prod(s - p) at s = j*w for every w (rad/s). */
export function evalZPK(gain, zeros, poles, w) {
  const zs = zeros.map((z) => toRoot(z, "zeros"));
  const ps = poles.map((p) => toRoot(p, "poles"));
  const re = new Float64Array(w.length);
  const im = new Float64Array(w.length);
  for (let k = 0; k < w.length; k++) {
    let a = gain;
    let b = 0;
    for (const [zr, zi] of zs) {
      const cr = -zr;
      const ci = w[k] - zi;
      const nr = a * cr - b * ci;
      b = a * ci + b * cr;
      a = nr;
    }
    for (const [pr, pi] of ps) {
      const cr = -pr;
      const ci = w[k] - pi;
      const d = cr * cr + ci * ci;
      const nr = (a * cr + b * ci) / d;
      b = (b * cr - a * ci) / d;
      a = nr;
    }
    re[k] = a;
    im[k] = b;
  }
  return { re, im };
}

/** Unwrap a phase sequence in degrees so consecutive values differ by less than 180. */
export function unwrapDeg(ph) {
  const out = Float64Array.from(ph);
  for (let i = 1; i < out.length; i++) {
    let d = out[i] - out[i - 1];
    while (d > 180) {
      out[i] -= 360;
      d -= 360;
    }
    while (d < -180) {
      out[i] += 360;
      d += 360;
    }
  }
  return out;
}

/** Nichols coordinates {phase (deg, unwrapped), mag (dB)} of complex samples. */
export function toNichols(re, im) {
  const n = re.length;
  const ph = new Float64Array(n);
  const mag = new Float64Array(n);
  for (let i = 0; i < n; i++) {
    ph[i] = (Math.atan2(im[i], re[i]) * 180) / Math.PI;
    mag[i] = 10 * Math.log10(re[i] * re[i] + im[i] * im[i]);
  }
  return { phase: unwrapDeg(ph), mag };
}

/** Shift an unwrapped phase curve by a multiple of 360 so its first point is in (-360, 0]. */
export function shiftInto(phase) {
  if (!phase.length) return phase;
  const k = Math.ceil(phase[0] / 360);
  return phase.map((p) => p - 360 * k);
}

export function logspace(a, b, n) {
  const out = new Float64Array(n);
  for (let i = 0; i < n; i++) out[i] = 10 ** (a + ((b - a) * i) / (n - 1));
  return out;
}

// L = T / (1 - T): the open loop whose closed loop is T.
function openFromClosed(tr, ti) {
  const dr = 1 - tr;
  const di = -ti;
  const d = dr * dr + di * di;
  return [(tr * dr + ti * di) / d, (ti * dr - tr * di) / d];
}

function pushPoint(xs, ys, re, im, lo, magMin, magMax) {
  let ph = (Math.atan2(im, re) * 180) / Math.PI;
  if (ph > 0) ph -= 360; // into (-360, 0]
  ph += lo + 360; // into the requested window (lo, lo+360]
  const db = 10 * Math.log10(re * re + im * im);
  if (!Number.isFinite(db) || db < magMin || db > magMax) {
    if (xs.length && xs[xs.length - 1] !== null) {
      xs.push(null);
      ys.push(null);
    }
    return;
  }
  if (xs.length && xs[xs.length - 1] !== null && Math.abs(ph - xs[xs.length - 1]) > 180) {
    xs.push(null);
    ys.push(null);
  }
  xs.push(ph);
  ys.push(db);
}

/**
 * Constant closed-loop magnitude contours |L/(1+L)| = M (dB) on the Nichols plane, as
 * [{level, x: phase deg, y: dB}] with null breaks, phase in (lo, lo+360].
 */
export function mCircles(levelsDb = [6, 3, 1, 0.5, 0.25, 0, -1, -3, -6, -12, -20], opts = {}) {
  const { lo = -360, magMin = -40, magMax = 40, n = 721 } = opts;
  return levelsDb.map((lev) => {
    const m = 10 ** (lev / 20);
    const xs = [];
    const ys = [];
    for (let i = 0; i < n; i++) {
      const th = -Math.PI + (2 * Math.PI * (i + 0.5)) / n;
      const [lr, li] = openFromClosed(m * Math.cos(th), m * Math.sin(th));
      pushPoint(xs, ys, lr, li, lo, magMin, magMax);
    }
    return { level: lev, x: xs, y: ys };
  });
}

/** Constant closed-loop phase contours arg(L/(1+L)) = N (deg), same output shape. */
export function nContours(levelsDeg = [-1, -5, -10, -20, -30, -60, -90, -120, -150, -180], opts = {}) {
  const { lo = -360, magMin = -40, magMax = 40, n = 400 } = opts;
  return levelsDeg.map((lev) => {
    const phi = (lev * Math.PI) / 180;
    const xs = [];
    const ys = [];
    for (let i = 0; i < n; i++) {
      const r = 10 ** (-3 + (6 * i) / (n - 1));
      const [lr, li] = openFromClosed(r * Math.cos(phi), r * Math.sin(phi));
      pushPoint(xs, ys, lr, li, lo, magMin, magMax);
    }
    return { level: lev, x: xs, y: ys };
  });
}

/** |L/(1+L)| in dB for one open-loop point given in Nichols coordinates (deg, dB). */
export function closedLoopDb(phaseDeg, magDb) {
  const r = 10 ** (magDb / 20);
  const a = (phaseDeg * Math.PI) / 180;
  const lr = r * Math.cos(a);
  const li = r * Math.sin(a);
  const d = Math.hypot(1 + lr, li);
  return 20 * Math.log10(r / d);
}

// ---- controller editor model: a list of elements that maps to/from {gain, zeros, poles} ----

/** Group roots into editor elements: real roots and complex pairs (wn rad/s, zeta). */
export function rootsToElements(roots, kind) {
  const els = [];
  const used = new Set();
  const rs = roots.map((r) => toRoot(r, kind === "zero" ? "zeros" : "poles"));
  rs.forEach(([re, im], i) => {
    if (used.has(i)) return;
    if (Math.abs(im) < 1e-12 * Math.max(1, Math.abs(re))) {
      els.push({ kind, type: "real", value: re });
      used.add(i);
      return;
    }
    // find its conjugate
    const j = rs.findIndex(([r2, i2], k) => k !== i && !used.has(k) && Math.abs(r2 - re) < 1e-9 * Math.max(1, Math.abs(re)) + 1e-12 && Math.abs(i2 + im) < 1e-9 * Math.max(1, Math.abs(im)));
    used.add(i);
    if (j >= 0) used.add(j);
    const wn = Math.hypot(re, im);
    els.push({ kind, type: "pair", wn, zeta: -re / wn });
  });
  return els;
}

/** Roots [re, im] of one editor element. */
export function elementRoots(el) {
  if (el.type === "real") return [[Number(el.value), 0]];
  const wn = Number(el.wn);
  const z = Number(el.zeta);
  if (Math.abs(z) >= 1) {
    const s = wn * Math.sqrt(z * z - 1);
    return [[-z * wn + s, 0], [-z * wn - s, 0]];
  }
  const wd = wn * Math.sqrt(1 - z * z);
  return [[-z * wn, wd], [-z * wn, -wd]];
}

/** {gain, zeros, poles} (roots as [re, im]) from a gain and editor elements. */
export function elementsToTF(gain, elements) {
  const zeros = [];
  const poles = [];
  for (const el of elements) (el.kind === "zero" ? zeros : poles).push(...elementRoots(el));
  return { gain: Number(gain), zeros, poles };
}

/** Validate a controller: finite numbers, proper (zeros <= poles). Returns an error string or null. */
export function checkTF(tf) {
  if (!Number.isFinite(tf.gain) || tf.gain === 0) return "gain: must be a finite non-zero number";
  for (const [name, rs] of [["zeros", tf.zeros], ["poles", tf.poles]]) {
    for (const [re, im] of rs) if (!Number.isFinite(re) || !Number.isFinite(im)) return `${name}: every root must be a finite number`;
  }
  if (tf.zeros.length > tf.poles.length) return `zeros: ${tf.zeros.length} zeros but ${tf.poles.length} poles — the controller must be proper`;
  return null;
}
