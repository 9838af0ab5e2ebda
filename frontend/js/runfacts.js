// Facts about a run put into words or numbers for the pages (pure: no DOM, node-tested in
// frontend/tests/runfacts.test.mjs): a trip's reason said once, whether the host's timing caused
// an end, the time left from the steps, % change against a baseline, ordinals.

import { fmt } from "./dom.js";

/**
 * A final run's reason said once: "tripped at step 409 (t = 0.2045 s): measurement timeout: …".
 * The engine's reason already ends in "(step N)"; that is dropped when the trip step is known.
 */
export function tripText(reason, tripStep, dt) {
  if (tripStep == null) return `reason: ${reason}`;
  const bare = String(reason).replace(/\s*\((?:at )?step \d+\)\s*$/, "");
  return `tripped at step ${tripStep}${dt ? ` (t = ${fmt(tripStep * dt, 4)} s)` : ""}: ${bare}`;
}

/** Whether the host's timing (late rig replies, missed deadlines) caused a run's end. */
export function timingCaused(run) {
  const why = String(run.reason || "");
  return /\b(measurement timeout|deadlines?|heartbeat|late)\b/i.test(why);
}

/**
 * Seconds left: a paced run steps at Ts, so (n_steps − step)·Ts; a fast one at the step rate seen
 * since the page opened. null while unknown.
 */
export function remainingSeconds(run, m, seen0, seenNow) {
  if (m.state !== "running" || !m.n_steps || m.step == null) return null;
  const left = Math.max(0, m.n_steps - m.step);
  const dt = run && run.spec ? run.spec.dt : null;
  if (run && run.mode === "realtime" && dt) return left * dt;
  if (!seen0 || !seenNow || seenNow.step <= seen0.step || seenNow.t <= seen0.t) return null;
  return left / ((1000 * (seenNow.step - seen0.step)) / (seenNow.t - seen0.t));
}

/** "−12.3 %" change of ``v`` against ``base`` (null when either is missing or the base is 0). */
export function pctChange(v, base) {
  if (v == null || base == null || !Number.isFinite(v) || !Number.isFinite(base) || base === 0) return null;
  return (100 * (v - base)) / Math.abs(base);
}

