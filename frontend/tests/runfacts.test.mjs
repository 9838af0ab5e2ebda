import { test } from "node:test";
import assert from "node:assert/strict";
import { ordinal } from "../js/dom.js";
import { COLORS, colorOf } from "../js/palette.js";
import { pctChange, remainingSeconds, timingCaused, tripText } from "../js/runfacts.js";

test("a trip is explained once (the engine's '(step N)' is not repeated)", () => {
  const t = tripText("measurement timeout: 3 consecutive steps without a valid measurement (step 409)", 409, 5e-4);
  assert.equal(t, "tripped at step 409 (t = 0.2045 s): measurement timeout: 3 consecutive steps without a valid measurement");
  assert.equal(t.match(/409/g).length, 1);
  assert.equal(tripText("e-stop (operator)", null, 5e-4), "reason: e-stop (operator)");
});

test("the host's timing is named only for timing ends", () => {
  assert.ok(timingCaused({ reason: "measurement timeout: 1 consecutive steps without a valid measurement (step 5)" }));
  assert.ok(timingCaused({ reason: "engine heartbeat lost" }));
  assert.ok(!timingCaused({ reason: "piston stroke 12.9 mm beyond +-12.7 mm (step 88)" }));
  assert.ok(!timingCaused({ reason: null }));
  assert.ok(!timingCaused({ reason: "the simulated structure diverged: non-finite state" }));   // "simuLATEd"
});

test("remaining time comes from the steps, not the wall clock since the start", () => {
  // the issue: a 30 s paced run at 6 % showed 37 s (start-up time counted as run time)
  const run = { mode: "realtime", spec: { dt: 5e-4 } };
  const left = remainingSeconds(run, { state: "running", step: 3600, n_steps: 60000 });
  assert.ok(Math.abs(left - 28.2) < 1e-9, left);
  // a fast run: the step rate seen (10 000 steps in 0.5 s) -> 50 000 steps left = 2.5 s
  const fast = { mode: "fast", spec: { dt: 5e-4 } };
  assert.equal(remainingSeconds(fast, { state: "running", step: 10000, n_steps: 60000 }, { t: 0, step: 0 }, { t: 500, step: 10000 }), 2.5);
  assert.equal(remainingSeconds(fast, { state: "running", step: 10, n_steps: 60000 }, null, null), null);
  assert.equal(remainingSeconds(run, { state: "completed", step: 60000, n_steps: 60000 }), null);
});

test("% change against a baseline", () => {
  assert.ok(Math.abs(pctChange(0.5, 0.4) - 25) < 1e-9);
  assert.ok(Math.abs(pctChange(0.3, 0.4) + 25) < 1e-9);
  assert.equal(pctChange(1, 0), null);
  assert.equal(pctChange(null, 1), null);
});

test("ordinals", () => {
  assert.deepEqual([1, 2, 3, 4, 11, 12, 13, 21, 22, 23, 101, 111].map(ordinal),
    ["1st", "2nd", "3rd", "4th", "11th", "12th", "13th", "21st", "22nd", "23rd", "101st", "111th"]);
});

test("the palette is Okabe-Ito, distinct, and cycles", () => {
  assert.equal(new Set(COLORS).size, COLORS.length);
  assert.equal(COLORS[0], "#0072B2");
  assert.equal(colorOf(COLORS.length), COLORS[0]);
  assert.equal(colorOf(-1), COLORS[COLORS.length - 1]);
});
