import { test } from "node:test";
import assert from "node:assert/strict";
import {
  evalZPK, toNichols, unwrapDeg, mCircles, nContours, closedLoopDb,
  rootsToElements, elementsToTF, checkTF,
} from "../js/nichols.js";

const close = (a, b, tol, msg) => assert.ok(Math.abs(a - b) <= tol, `${msg}: ${a} vs ${b}`);

test("evalZPK matches a hand-computed first-order response", () => {
  // G = 2 (s + 1) / (s + 10) at w = 10: 2 (1 + 10j) / (10 + 10j)
  const { re, im } = evalZPK(2, [-1], [-10], [10]);
  const nr = 2 * (1 * 10 + 10 * 10) / 200;
  const ni = 2 * (10 * 10 - 1 * 10) / 200;
  close(re[0], nr, 1e-12, "re");
  close(im[0], ni, 1e-12, "im");
});

test("complex pair roots give a real-coefficient response (conjugate symmetric)", () => {
  const tf = elementsToTF(1, [{ kind: "pole", type: "pair", wn: 5, zeta: 0.2 }]);
  const pos = evalZPK(tf.gain, tf.zeros, tf.poles, [3]);
  const neg = evalZPK(tf.gain, tf.zeros, tf.poles, [-3]);
  close(pos.re[0], neg.re[0], 1e-12, "re");
  close(pos.im[0], -neg.im[0], 1e-12, "im");
  // DC gain of 1/(s^2 + 2 z wn s + wn^2) is 1/wn^2
  const dc = evalZPK(tf.gain, tf.zeros, tf.poles, [0]);
  close(dc.re[0], 1 / 25, 1e-12, "dc");
});

test("integrator lag phase is -90 and unwrap removes jumps", () => {
  const { re, im } = evalZPK(1, [], [[0, 0], [-1e-9, 0], [-1e-9, 0]], [1, 2]);
  const nic = toNichols(re, im);
  close(nic.phase[0], -270 + 360 * Math.round((nic.phase[0] + 270) / 360), 1e-6, "phase");
  assert.deepEqual(Array.from(unwrapDeg([170, -170, -150])), [170, 190, 210]);
});

test("M circles satisfy |L/(1+L)| = M at every point", () => {
  for (const c of mCircles([6, 0, -6])) {
    let count = 0;
    c.x.forEach((ph, i) => {
      if (ph === null) return;
      count++;
      close(closedLoopDb(ph, c.y[i]), c.level, 1e-6, `M=${c.level}`);
      assert.ok(ph > -360 - 1e-9 && ph <= 0 + 1e-9, `phase ${ph}`);
    });
    assert.ok(count > 50, `points ${count}`);
  }
});

test("N contours have the requested closed-loop phase", () => {
  for (const c of nContours([-30, -90])) {
    c.x.forEach((ph, i) => {
      if (ph === null) return;
      const r = 10 ** (c.y[i] / 20);
      const a = (ph * Math.PI) / 180;
      const lr = r * Math.cos(a);
      const li = r * Math.sin(a);
      // T = L/(1+L)
      const dr = 1 + lr;
      const tr = (lr * dr + li * li) / (dr * dr + li * li);
      const ti = (li * dr - lr * li) / (dr * dr + li * li);
      close((Math.atan2(ti, tr) * 180) / Math.PI, c.level, 1e-6, `N=${c.level}`);
    });
  }
});

test("editor elements round-trip the paper's Eq 50 roots", () => {
  const q = (b, c) => {
    const re = -b / 2;
    const im = Math.sqrt(c - (b * b) / 4);
    return [[re, im], [re, -im]];
  };
  const zeros = [...q(5.13, 59.19), ...q(0.46, 212.8)];
  const els = rootsToElements(zeros, "zero");
  assert.equal(els.length, 2);
  assert.equal(els[0].type, "pair");
  close(els[0].wn, Math.sqrt(59.19), 1e-9, "wn");
  close(els[0].zeta, 5.13 / 2 / Math.sqrt(59.19), 1e-9, "zeta");
  const tf = elementsToTF(67.35, els);
  tf.zeros.forEach(([re, im], i) => {
    close(re, zeros[i][0], 1e-9, "re");
    close(im, zeros[i][1], 1e-9, "im");
  });
  const real = rootsToElements([-6.63, [-5.3, 0]], "pole");
  assert.deepEqual(real.map((e) => e.value), [-6.63, -5.3]);
});

test("checkTF names the bad field", () => {
  assert.match(checkTF({ gain: 0, zeros: [], poles: [] }), /^gain/);
  assert.match(checkTF({ gain: 1, zeros: [[1, 0], [2, 0]], poles: [[-1, 0]] }), /^zeros.*proper/);
  assert.match(checkTF({ gain: 1, zeros: [], poles: [[NaN, 0]] }), /^poles/);
  assert.equal(checkTF({ gain: 1, zeros: [[-1, 0]], poles: [[-2, 0]] }), null);
});
