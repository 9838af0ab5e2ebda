import { test } from "node:test";
import assert from "node:assert/strict";
import { History, boundRegions, forbiddenIntervals, frequencyMarks, leadLag, mCircleLabel } from "../js/qftchart.js";
import { closedLoopDb, evalZPK, toNichols } from "../js/nichols.js";

test("forbidden side is the complement of the allowed intervals", () => {
  assert.deepEqual(forbiddenIntervals([[3, null]], 100), [[-100, 3]]);                 // lower bound
  assert.deepEqual(forbiddenIntervals([[null, -2], [5, null]], 100), [[-2, 5]]);       // closed contour
  assert.deepEqual(forbiddenIntervals([[null, null]], 100), []);                       // unconstrained
  assert.deepEqual(forbiddenIntervals([], 100), [[-100, 100]]);                        // infeasible phase
  assert.deepEqual(forbiddenIntervals([[1, 2]], 100), [[-100, 1], [2, 100]]);
});

test("bound regions: one strip per interval over runs of equal count, edges only where finite", () => {
  const phases = [0, -1, -2, -3];
  const bound = [[[3, null]], [[4, null]], [[null, -2], [5, null]], [[null, -1], [6, null]]];
  const r = boundRegions(bound, phases, 100);
  const subpaths = r.y.filter((v) => v === null).length;
  assert.equal(subpaths, 2);
  assert.ok(r.y.includes(-100) && r.y.includes(3) && r.y.includes(6));
  assert.ok(!r.edges.y.includes(-100) && r.edges.y.includes(4) && r.edges.y.includes(-2));
});

test("M-circle labels sit on their circle", () => {
  for (const lev of [6, 3, 1, 0.5, 0, -3, -12]) {
    const p = mCircleLabel(lev);
    assert.ok(Math.abs(closedLoopDb(p.x, p.y) - lev) < 1e-9, `${lev}`);
    assert.equal(p.text, `${lev} dB`);
  }
});

test("lead/lag element adds the asked phase at w without changing the magnitude there", () => {
  for (const phi of [30, -30, 60, -5]) {
    const w = 7;
    const e = leadLag(w, phi);
    const r = evalZPK(e.gainFactor, [e.zero], [e.pole], [w]);
    const n = toNichols(r.re, r.im);
    assert.ok(Math.abs(n.phase[0] - phi) < 1e-9, `${phi}: ${n.phase[0]}`);
    assert.ok(Math.abs(n.mag[0]) < 1e-9);
  }
  assert.equal(leadLag(1, 120).phaseDeg, 80);
});

test("frequency marks are 1-2-5 inside the band", () => {
  assert.deepEqual(frequencyMarks(0.15, 12), [0.2, 0.5, 1, 2, 5, 10]);
});

test("history undoes and redoes, a new edit drops the redo branch", () => {
  const h = new History(3);
  h.push({ g: 1 });
  h.push({ g: 2 });
  assert.deepEqual(h.undo({ g: 3 }), { g: 2 });
  assert.deepEqual(h.redo({ g: 2 }), { g: 3 });
  assert.deepEqual(h.undo({ g: 3 }), { g: 2 });
  h.push({ g: 2 });
  assert.equal(h.canRedo, false);
  for (let i = 0; i < 5; i++) h.push({ g: 10 + i });
  assert.equal(h.past.length, 3);
});
