import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { parseAT2, parseCSV, RecordParseError } from "../js/records.js";

const dir = new URL("../../rt_engine/core/data/ground_motions/", import.meta.url);

test("AT2 El Centro legacy: NPTS, DT and PGA as in the data README", () => {
  const r = parseAT2(readFileSync(new URL("IELC180_legacy.AT2", dir), "utf8"));
  assert.equal(r.npts, 4000);
  assert.equal(r.dt, 0.01);
  assert.ok(Math.abs(r.pga_g - 0.3129) < 5e-4, `pga ${r.pga_g}`);
});

test("AT2 NGA-West2 header style", () => {
  const r = parseAT2(readFileSync(new URL("RSN1086_NORTHR_SYL360.AT2", dir), "utf8"));
  assert.equal(r.npts, 2000);
  assert.equal(r.dt, 0.02);
  assert.ok(Math.abs(r.pga_g - 0.8434) < 5e-4, `pga ${r.pga_g}`);
});

test("CSV with a header and bad lines named", () => {
  const r = parseCSV("t,acc\n0,0.1\n0.01,-0.3\n0.02,0.2\n");
  assert.equal(r.npts, 3);
  assert.ok(Math.abs(r.dt - 0.01) < 1e-12);
  assert.equal(r.pga_g, 0.3);
  assert.throws(() => parseCSV("t,a\n0,1\n0.01,x\n"), (e) => e instanceof RecordParseError && /line 3/.test(e.message));
  assert.throws(() => parseAT2("a\nb\nc\nno header here\n1 2 3"), /line 4/);
});
