import { test } from "node:test";
import assert from "node:assert/strict";
import { RingBuffer } from "../js/ringbuffer.js";
import { decimateRows, fitRange, strideRows, windowStart } from "../js/liveview.js";

test("window start advances in quarter-window steps and keeps the newest row inside", () => {
  assert.equal(windowStart(3, 10), 0);
  for (let t = 0; t < 60; t += 0.37) {
    const p = windowStart(t, 10);
    assert.ok(p <= t && t <= p + 10 + 1e-9, `t ${t} in [${p}, ${p + 10}]`);
    assert.ok(t - p >= 7.5 - 1e-9 || p === 0, `at least 3/4 of the window of history at t ${t}`);
    assert.ok(Math.abs(p / 2.5 - Math.round(p / 2.5)) < 1e-9);
  }
  assert.equal(windowStart(5, Infinity), 0);
});

test("fitRange keeps a containing range and grows with head room", () => {
  const cur = [-2, 2];
  assert.equal(fitRange(cur, -1, 1.5), cur);
  const g = fitRange(cur, -1, 3);
  assert.ok(g[0] < -1 && g[1] > 3);
  const shrink = fitRange([-100, 100], -1, 1); // far too wide: refit
  assert.ok(shrink[1] - shrink[0] < 10);
  const flat = fitRange(null, 0, 0);
  assert.ok(flat[0] < 0 && flat[1] > 0);
  assert.deepEqual(fitRange(null, Infinity, -Infinity), [-1, 1]);
});

test("ring buffer get/lowerBound/first index logical rows after wrapping", () => {
  const rb = new RingBuffer(["t", "y"], 5);
  rb.push(Array.from({ length: 8 }, (_, i) => [i * 0.5, i]));
  assert.equal(rb.first, 3);
  assert.equal(rb.get(1, 0), 3);
  assert.equal(rb.get(1, 4), 7);
  assert.equal(rb.lowerBound("t", 2.6), 3); // t = 1.5, 2, 2.5, 3, 3.5
  assert.equal(rb.lowerBound("t", 99), 5);
});

test("decimateRows keeps the extremes of every bucket and is stable as rows arrive", () => {
  const rb = new RingBuffer(["t", "y"], 10000);
  rb.push(Array.from({ length: 5000 }, (_, i) => [i / 200, Math.sin(i / 30) + (i === 2345 ? 5 : 0)]));
  const d = decimateRows(rb, 0, [1], 0, rb.length, 500);
  assert.ok(d.n[0] <= 2 * 500 + 4, `points ${d.n[0]}`);
  assert.equal(d.hi[0], Math.max(...rb.column("y")));
  assert.ok(Array.from(d.y[0].subarray(0, d.n[0])).includes(d.hi[0]), "the spike is drawn");
  // x stays in time order
  for (let i = 1; i < d.n[0]; i++) assert.ok(d.x[0][i] >= d.x[0][i - 1]);
  // small windows are drawn point by point
  const all = decimateRows(rb, 0, [1], 4900, 5000, 500);
  assert.equal(all.n[0], 100);
});

test("strideRows ends at the newest row and bounds the points", () => {
  const rb = new RingBuffer(["t", "x", "f"], 20000);
  rb.push(Array.from({ length: 9001 }, (_, i) => [i, Math.cos(i / 50), Math.sin(i / 50)]));
  const s = strideRows(rb, 1, 2, 0, rb.length, 2000);
  assert.ok(s.n <= 2002, `points ${s.n}`);
  assert.equal(s.x[s.n - 1], rb.get(1, rb.length - 1));
  assert.ok(s.xlo >= -1 && s.xhi <= 1 && s.ylo < -0.99 && s.yhi > 0.99);
});
