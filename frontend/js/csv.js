// Parse the backend's signals CSV (header "name [unit],...") into columns of Float64Array.

export function parseSignalsCSV(text) {
  const nl = text.indexOf("\n");
  if (nl < 0) throw new RangeError("signals CSV: no header line");
  const header = text.slice(0, nl).trim().split(",");
  const names = header.map((hd) => hd.replace(/\s*\[.*\]\s*$/, "").trim());
  const lines = text.slice(nl + 1).split("\n");
  let n = lines.length;
  while (n > 0 && !lines[n - 1].trim()) n--;
  const cols = names.map(() => new Float64Array(n));
  for (let i = 0; i < n; i++) {
    const cells = lines[i].split(",");
    if (cells.length !== names.length) throw new RangeError(`signals CSV line ${i + 2}: ${cells.length} values, expected ${names.length}`);
    for (let c = 0; c < cells.length; c++) cols[c][i] = Number(cells[c]);
  }
  const out = { names, header, rows: n, cols: {} };
  names.forEach((nm, i) => { out.cols[nm] = cols[i]; });
  return out;
}

/** Columns from a {channels, data: [[row]...]} JSON block (the WS/`/signals` shape). */
export function rowsToColumns(channels, data) {
  const cols = {};
  channels.forEach((c, j) => {
    const a = new Float64Array(data.length);
    for (let i = 0; i < data.length; i++) a[i] = data[i][j];
    cols[c] = a;
  });
  return cols;
}
