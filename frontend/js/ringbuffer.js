// Columnar sample storage for live plots: a fixed-capacity ring per channel (sliding window)
// plus min/max decimation for drawing long histories with a bounded number of points.
// Pure: no DOM, no Plotly (unit-tested with `node --test frontend/tests/`).

export class RingBuffer {
  /**
   * @param {string[]} channels channel names, in row order
   * @param {number} capacity rows kept (the oldest are overwritten)
   */
  constructor(channels, capacity) {
    if (!Array.isArray(channels) || channels.length === 0) throw new RangeError("channels: need at least one name");
    if (!Number.isInteger(capacity) || capacity < 1) throw new RangeError("capacity: must be a positive integer");
    this.channels = channels.slice();
    this.index = Object.fromEntries(channels.map((c, i) => [c, i]));
    this.capacity = capacity;
    this.cols = channels.map(() => new Float64Array(capacity));
    this.head = 0; // next write position
    this.length = 0; // rows held
    this.total = 0; // rows ever pushed
    this.lastRow = -1; // stream row index of the newest row (from message start + i*decimation)
    this.version = 0; // bumped on every change, lets a renderer skip unchanged frames
  }

  /** Append rows (arrays in this.channels order). Returns the number appended. */
  push(rows) {
    const n = rows.length;
    const nc = this.cols.length;
    for (let r = 0; r < n; r++) {
      const row = rows[r];
      for (let c = 0; c < nc; c++) this.cols[c][this.head] = row[c];
      this.head = (this.head + 1) % this.capacity;
    }
    this.length = Math.min(this.capacity, this.length + n);
    this.total += n;
    if (n) this.version++;
    return n;
  }

  clear() {
    this.head = 0;
    this.length = 0;
    this.total = 0;
    this.lastRow = -1;
    this.version++;
  }

  /** Channel values oldest→newest as a new Float64Array. */
  column(name) {
    const c = this.index[name];
    if (c === undefined) throw new RangeError(`channel: unknown name ${JSON.stringify(name)}`);
    const out = new Float64Array(this.length);
    const col = this.cols[c];
    const start = (this.head - this.length + this.capacity) % this.capacity;
    for (let i = 0; i < this.length; i++) out[i] = col[(start + i) % this.capacity];
    return out;
  }

  /** Value of channel index `c` at logical row `i` (0 = oldest held row); no copy. */
  get(c, i) {
    return this.cols[c][(this.head - this.length + this.capacity + i) % this.capacity];
  }

  /** Global row number (0 = first row ever pushed) of logical row 0. */
  get first() {
    return this.total - this.length;
  }

  /** Logical index of the first held row whose channel `name` is >= v (channel non-decreasing). */
  lowerBound(name, v) {
    const c = this.index[name];
    if (c === undefined) throw new RangeError(`channel: unknown name ${JSON.stringify(name)}`);
    let lo = 0;
    let hi = this.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (this.get(c, mid) < v) lo = mid + 1;
      else hi = mid;
    }
    return lo;
  }

  /** Columns restricted to rows whose time (channel `tName`) is >= tMin. */
  window(names, seconds, tName = "t") {
    const t = this.column(tName);
    const tEnd = t.length ? t[t.length - 1] : 0;
    let lo = 0;
    if (Number.isFinite(seconds)) {
      const tMin = tEnd - seconds;
      // binary search: t is non-decreasing
      let hi = t.length;
      while (lo < hi) {
        const mid = (lo + hi) >> 1;
        if (t[mid] < tMin) lo = mid + 1;
        else hi = mid;
      }
    }
    const out = {};
    for (const n of names) out[n] = n === tName ? t.subarray(lo) : this.column(n).subarray(lo);
    return out;
  }
}

/**
 * Min/max decimation: at most `maxPoints` points (x, y) keeping each bucket's extremes, so peaks
 * stay visible. Returns {x, y} plain arrays. x must be non-decreasing.
 */
export function decimateMinMax(x, y, maxPoints) {
  const n = Math.min(x.length, y.length);
  if (!(maxPoints >= 4)) throw new RangeError("maxPoints: must be >= 4");
  if (n <= maxPoints) return { x: Array.from(x.slice(0, n)), y: Array.from(y.slice(0, n)) };
  const buckets = Math.floor(maxPoints / 2);
  const size = n / buckets;
  const ox = [];
  const oy = [];
  for (let b = 0; b < buckets; b++) {
    const s = Math.floor(b * size);
    const e = Math.min(n, Math.floor((b + 1) * size));
    let iMin = s;
    let iMax = s;
    for (let i = s + 1; i < e; i++) {
      if (y[i] < y[iMin]) iMin = i;
      if (y[i] > y[iMax]) iMax = i;
    }
    const [a, c] = iMin <= iMax ? [iMin, iMax] : [iMax, iMin];
    ox.push(x[a]);
    oy.push(y[a]);
    if (c !== a) {
      ox.push(x[c]);
      oy.push(y[c]);
    }
  }
  return { x: ox, y: oy };
}

/** Keep every k-th point so that at most maxPoints remain (for x-y plots such as hysteresis). */
export function stride(arrays, maxPoints) {
  const n = arrays[0].length;
  const k = Math.max(1, Math.ceil(n / maxPoints));
  return arrays.map((a) => {
    const out = [];
    for (let i = 0; i < n; i += k) out.push(a[i]);
    return out;
  });
}
