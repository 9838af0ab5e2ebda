import { test } from "node:test";
import assert from "node:assert/strict";
import { describe } from "../js/queue.js";

test("header text of each queue state, who and why in the tooltip", () => {
  const held = describe({ state: "held", since: "2026-01-01T00:00:00", by: "user:ann", reason: "smoke" });
  assert.equal(held.text, "queue HELD");
  assert.equal(held.cls, "queue queue-held");
  assert.match(held.title, /nothing starts until an operator re-arms — user:ann: smoke/);
  assert.equal(describe({ state: "armed", by: "", reason: "" }).text, "queue armed");
  assert.equal(describe({ state: "paused", by: "user:bo", reason: "lunch" }).cls, "queue queue-paused");
  assert.equal(describe(null).text, "queue …");
});
