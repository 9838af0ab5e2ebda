import { test } from "node:test";
import assert from "node:assert/strict";
import { RingBuffer, decimateMinMax, stride } from "../js/ringbuffer.js";

test("ring keeps the newest rows in order and wraps", () => {
  const rb = new RingBuffer(["t", "y"], 5);
  rb.push([[0, 10], [1, 11], [2, 12]]);
  assert.deepEqual(Array.from(rb.column("t")), [0, 1, 2]);
  rb.push([[3, 13], [4, 14], [5, 15], [6, 16]]);
  assert.equal(rb.length, 5);
  assert.equal(rb.total, 7);
  assert.deepEqual(Array.from(rb.column("t")), [2, 3, 4, 5, 6]);
  assert.deepEqual(Array.from(rb.column("y")), [12, 13, 14, 15, 16]);
});

test("window selects the last seconds by time", () => {
  const rb = new RingBuffer(["t", "y"], 100);
  rb.push(Array.from({ length: 50 }, (_, i) => [i * 0.1, i]));
  const w = rb.window(["t", "y"], 1.0);
  assert.ok(Math.abs(w.t[0] - 3.9) < 1e-9, `first t ${w.t[0]}`);
  assert.equal(w.y[w.y.length - 1], 49);
  const all = rb.window(["t", "y"], Infinity);
  assert.equal(all.t.length, 50);
});

test("bad construction names the argument", () => {
  assert.throws(() => new RingBuffer([], 3), /channels/);
  assert.throws(() => new RingBuffer(["t"], 0), /capacity/);
  const rb = new RingBuffer(["t"], 3);
  assert.throws(() => rb.column("nope"), /unknown name/);
});

test("min/max decimation bounds the points and keeps the peaks", () => {
  const n = 10000;
  const x = Float64Array.from({ length: n }, (_, i) => i);
  const y = Float64Array.from({ length: n }, (_, i) => Math.sin(i / 50));
  y[4321] = 7;
  y[777] = -9;
  const d = decimateMinMax(x, y, 500);
  assert.ok(d.x.length <= 500, `len ${d.x.length}`);
  assert.equal(Math.max(...d.y), 7);
  assert.equal(Math.min(...d.y), -9);
  for (let i = 1; i < d.x.length; i++) assert.ok(d.x[i] > d.x[i - 1]);
  const small = decimateMinMax([1, 2, 3], [4, 5, 6], 10);
  assert.deepEqual(small, { x: [1, 2, 3], y: [4, 5, 6] });
  assert.throws(() => decimateMinMax(x, y, 2), /maxPoints/);
});

test("stride keeps every k-th point", () => {
  const [a, b] = stride([[0, 1, 2, 3, 4, 5, 6], [6, 5, 4, 3, 2, 1, 0]], 3);
  assert.deepEqual(a, [0, 3, 6]);
  assert.deepEqual(b, [6, 3, 0]);
});
