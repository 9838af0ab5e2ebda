// Parse ground-motion files in the browser for the upload preview (the backend parses them again
// on upload and is the authority). PEER AT2: 4 header lines, the 4th gives NPTS and DT, then
// values in g. CSV: two columns time [s], acceleration [g] (an optional header line).

export class RecordParseError extends Error {}

export function parseAT2(text) {
  const lines = text.split(/\r?\n/);
  if (lines.length < 5) throw new RecordParseError("AT2: fewer than 5 lines (need a 4-line header and data)");
  const hdr = lines[3];
  const npts = /NPTS\s*=\s*(\d+)/i.exec(hdr);
  const dt = /DT\s*=\s*([0-9.eE+-]+)/i.exec(hdr);
  if (!npts || !dt) throw new RecordParseError(`AT2 line 4: expected "NPTS= n, DT= dt SEC", got ${JSON.stringify(hdr.slice(0, 60))}`);
  const n = Number(npts[1]);
  const step = Number(dt[1]);
  if (!(step > 0)) throw new RecordParseError("AT2 line 4: DT must be > 0");
  const acc = [];
  for (let i = 4; i < lines.length && acc.length < n; i++) {
    for (const tok of lines[i].trim().split(/\s+/)) {
      if (!tok) continue;
      const v = Number(tok);
      if (!Number.isFinite(v)) throw new RecordParseError(`AT2 line ${i + 1}: not a number: ${JSON.stringify(tok)}`);
      acc.push(v);
    }
  }
  if (acc.length < n) throw new RecordParseError(`AT2: NPTS says ${n} values, found ${acc.length}`);
  return summarise(step, acc.slice(0, n));
}

export function parseCSV(text) {
  const rows = text.split(/\r?\n/).map((l) => l.trim()).filter((l) => l && !l.startsWith("#"));
  const t = [];
  const a = [];
  rows.forEach((line, i) => {
    const cells = line.split(/[,;\s]+/);
    const x = Number(cells[0]);
    const y = Number(cells[1]);
    if (cells.length < 2 || !Number.isFinite(x) || !Number.isFinite(y)) {
      if (i === 0) return; // header line
      throw new RecordParseError(`CSV line ${i + 1}: expected "time, acceleration", got ${JSON.stringify(line.slice(0, 60))}`);
    }
    t.push(x);
    a.push(y);
  });
  if (t.length < 2) throw new RecordParseError("CSV: need at least 2 samples");
  const dt = t[1] - t[0];
  if (!(dt > 0)) throw new RecordParseError("CSV: time must increase");
  return summarise(dt, a);
}

function summarise(dt, accel_g) {
  let pga = 0;
  for (const v of accel_g) pga = Math.max(pga, Math.abs(v));
  return { dt, accel_g, npts: accel_g.length, duration: dt * (accel_g.length - 1), pga_g: pga };
}

export function parseRecordFile(name, text) {
  return /\.csv$/i.test(name) ? parseCSV(text) : parseAT2(text);
}
