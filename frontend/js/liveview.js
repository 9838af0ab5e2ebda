// Live plotting helpers: decide axis ranges ourselves (so Plotly never autoranges during a run),
// decimate ring-buffer rows to about two points per pixel column, and stroke them on a canvas
// laid over the Plotly plot area. Plotly then only redraws its axes when a range changes (a few
// times per window), which is what makes >= 20 fps possible with software rendering.
// Pure except strokeTraces (takes a 2D context); unit-tested with node.

/**
 * Start of the time axis for a sliding window of W seconds ending at tEnd, advancing in steps of
 * W/4 so the axis (ticks) changes only every W/4 s: the window always shows the last >= 3W/4 s.
 */
export function windowStart(tEnd, W) {
  if (!(W > 0) || !Number.isFinite(W)) return 0;
  const step = W / 4;
  return Math.max(0, step * Math.ceil((tEnd - W) / step - 1e-9));
}

/**
 * Keep the current [lo, hi] range if it contains the data extent and is not much too wide;
 * otherwise return a new range with head room (25 % of the span each side) so that growing
 * signals cause few relayouts. Returns the same array object when unchanged.
 */
export function fitRange(cur, lo, hi, { pad = 0.25, maxSlack = 4 } = {}) {
  if (!Number.isFinite(lo) || !Number.isFinite(hi)) return cur || [-1, 1];
  let span = hi - lo;
  if (span <= 0) span = Math.max(Math.abs(hi) * 0.2, 1e-9);
  if (cur && cur[0] <= lo && cur[1] >= hi && cur[1] - cur[0] <= maxSlack * span + 1e-300) return cur;
  return [lo - pad * span, hi + pad * span];
}

/**
 * Min/max decimation of time-series rows [from, to) of a RingBuffer into buckets of k rows,
 * aligned to the global row number so buckets do not shimmer as rows arrive.
 * @returns {{x: Float64Array[], y: Float64Array[], n: number[], lo: number[], hi: number[]}}
 *   per y channel: the points (x, y) in time order, their count, and the y extent.
 */
export function decimateRows(buf, xc, ycs, from, to, maxBuckets) {
  const m = Math.max(0, to - from);
  const k = Math.max(1, Math.ceil(m / Math.max(1, maxBuckets)));
  const cap = 2 * Math.ceil(m / k) + 4;
  const out = { x: [], y: [], n: [], lo: [], hi: [], k };
  const g0 = buf.first;
  for (const yc of ycs) {
    const xs = new Float64Array(cap);
    const ys = new Float64Array(cap);
    let n = 0;
    let lo = Infinity;
    let hi = -Infinity;
    if (k === 1) {
      for (let i = from; i < to; i++) {
        const v = buf.get(yc, i);
        xs[n] = buf.get(xc, i);
        ys[n++] = v;
        if (v < lo) lo = v;
        if (v > hi) hi = v;
      }
    } else {
      let i = from;
      while (i < to) {
        const end = Math.min(to, i + k - ((g0 + i) % k)); // next bucket boundary
        let iMin = i;
        let iMax = i;
        let vMin = buf.get(yc, i);
        let vMax = vMin;
        for (let j = i + 1; j < end; j++) {
          const v = buf.get(yc, j);
          if (v < vMin) { vMin = v; iMin = j; }
          if (v > vMax) { vMax = v; iMax = j; }
        }
        const a = Math.min(iMin, iMax);
        const b = Math.max(iMin, iMax);
        xs[n] = buf.get(xc, a);
        ys[n++] = buf.get(yc, a);
        if (b !== a) {
          xs[n] = buf.get(xc, b);
          ys[n++] = buf.get(yc, b);
        }
        if (vMin < lo) lo = vMin;
        if (vMax > hi) hi = vMax;
        i = end;
      }
    }
    out.x.push(xs);
    out.y.push(ys);
    out.n.push(n);
    out.lo.push(lo);
    out.hi.push(hi);
  }
  return out;
}

/** Every k-th row (k aligned to the global row number) of an x-y pair, at most ~maxPoints. */
export function strideRows(buf, xc, yc, from, to, maxPoints) {
  const m = Math.max(0, to - from);
  const k = Math.max(1, Math.ceil(m / Math.max(1, maxPoints)));
  const g0 = buf.first;
  let i = from + ((k - ((g0 + from) % k)) % k);
  const cap = Math.ceil(m / k) + 2;
  const xs = new Float64Array(cap);
  const ys = new Float64Array(cap);
  let n = 0;
  const ext = [Infinity, -Infinity, Infinity, -Infinity];
  const add = (j) => {
    const x = buf.get(xc, j);
    const y = buf.get(yc, j);
    xs[n] = x;
    ys[n++] = y;
    if (x < ext[0]) ext[0] = x;
    if (x > ext[1]) ext[1] = x;
    if (y < ext[2]) ext[2] = y;
    if (y > ext[3]) ext[3] = y;
  };
  for (; i < to; i += k) add(i);
  if (to > from && (n === 0 || (to - 1 - from) % k !== 0)) add(to - 1); // always end at the newest row
  return { x: xs, y: ys, n, xlo: ext[0], xhi: ext[1], ylo: ext[2], yhi: ext[3], k };
}

/**
 * Stroke traces on a 2D context covering the plot area (w x h CSS pixels).
 * Each trace: {x, y, n, fx, fy (display factors), xr, yr (ranges in display units), color, width, dash}.
 * Non-finite values break the line. Returns the number of points drawn.
 */
export function strokeTraces(ctx, w, h, traces) {
  let drawn = 0;
  for (const t of traces) {
    const sx = w / (t.xr[1] - t.xr[0]);
    const sy = h / (t.yr[1] - t.yr[0]);
    const ox = t.xr[0];
    const oy = t.yr[1];
    ctx.beginPath();
    ctx.strokeStyle = t.color;
    ctx.lineWidth = t.width || 1.2;
    if (t.dash) ctx.setLineDash(t.dash);
    else ctx.setLineDash([]);
    let pen = false;
    for (let i = 0; i < t.n; i++) {
      const px = (t.x[i] * t.fx - ox) * sx;
      const py = (oy - t.y[i] * t.fy) * sy;
      if (!Number.isFinite(px) || !Number.isFinite(py)) {
        pen = false;
        continue;
      }
      if (pen) ctx.lineTo(px, py);
      else ctx.moveTo(px, py);
      pen = true;
      drawn++;
    }
    ctx.stroke();
  }
  return drawn;
}
