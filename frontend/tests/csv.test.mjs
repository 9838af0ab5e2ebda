import { test } from "node:test";
import assert from "node:assert/strict";
import { parseSignalsCSV, rowsToColumns } from "../js/csv.js";
import { earthquakeOf, paperValues } from "../js/paper.js";

test("signals CSV header units stripped and columns parsed", () => {
  const p = parseSignalsCSV("t [s],x1 [m],z [1]\n0,0.5,1\n0.0005,0.25,-1\n");
  assert.deepEqual(p.names, ["t", "x1", "z"]);
  assert.equal(p.rows, 2);
  assert.deepEqual(Array.from(p.cols.x1), [0.5, 0.25]);
  assert.throws(() => parseSignalsCSV("t [s],x1 [m]\n0,1,2\n"), /line 2/);
});

test("rowsToColumns transposes", () => {
  const c = rowsToColumns(["t", "a"], [[0, 1], [1, 2]]);
  assert.deepEqual(Array.from(c.a), [1, 2]);
});

test("paper Table 2 lookup by record name", () => {
  assert.equal(earthquakeOf("elcentro"), "elcentro");
  assert.equal(earthquakeOf("RSN1086_NORTHR_SYL360"), "northridge");
  assert.equal(earthquakeOf("lomaprieta"), "lomaprieta");
  assert.deepEqual(paperValues("elcentro", "clipped-qft"), [0.67, 0.40, 3.36, 3.77, 0.12, 259.64]);
  assert.equal(paperValues("elcentro", "passive-on"), null);
  assert.equal(paperValues("mystery", "clipped-qft"), null);
});
