import { test } from "node:test";
import assert from "node:assert/strict";
import { noticeText } from "../js/ws.js";
import { dispositionName } from "../js/downloads.js";
import { CONFIG, figureName } from "../js/plots.js";

test("a notice says a trip is a trip, with its step once", () => {
  const trip = noticeText({ id: 7, state: "aborted", trip_step: 409, reason: "stroke 21 mm > 20 mm", record: "elcentro", controller: "clipped-qft" });
  assert.equal(trip.title, "Run #7 tripped");
  assert.equal(trip.body, "elcentro, clipped-qft — stroke 21 mm > 20 mm (step 409)");
  const once = noticeText({ id: 7, state: "aborted", trip_step: 409, reason: "stroke limit at step 409" });
  assert.equal(once.body.match(/step 409/g).length, 1);
  const done = noticeText({ id: 8, state: "completed", trip_step: null, reason: null, record: "northridge", controller: "model-qft" });
  assert.deepEqual(done, { title: "Run #8 completed", body: "northridge, model-qft" });
});

test("downloads are saved under the server's file name", () => {
  assert.equal(dispositionName('attachment; filename="run-17-elcentro-model-qft.mat"'), "run-17-elcentro-model-qft.mat");
  assert.equal(dispositionName("inline; filename=report.html"), "report.html");
  assert.equal(dispositionName(null), null);
});

test("every plot offers SVG and PNG, named after its title", () => {
  assert.deepEqual(CONFIG.modeBarButtonsToAdd.map((b) => b.name), ["Download as SVG", "Download as PNG"]);
  assert.ok(CONFIG.modeBarButtonsToRemove.includes("toImage"));
  assert.equal(figureName({ layout: { title: { text: "Floor 1 <b>displacement</b> [cm]" } } }), "floor-1-displacement-cm");
  assert.equal(figureName({ layout: {} }), "qftlab-plot");
});
