// Downloads that need the bearer token (a plain link cannot send it): fetch, then save the blob
// under the name the server gives (Content-Disposition), and the export/report buttons of the
// run detail, compare and study pages (docs/exports.md).

import * as api from "./api.js";
import { h, toast } from "./dom.js";

/** The file name of a Content-Disposition header, or null. */
export function dispositionName(header) {
  const m = /filename\*?=(?:UTF-8'')?"?([^";]+)"?/i.exec(header || "");
  return m ? decodeURIComponent(m[1]) : null;
}

/** GET `path` with the token and save it; `open`: show it in a new tab instead (HTML reports). */
export async function download(path, params, fallback, { open = false } = {}) {
  try {
    const resp = await api.request("GET", path, { raw: true, params });
    const blob = await resp.blob();
    const href = URL.createObjectURL(blob);
    if (open) {
      window.open(href, "_blank", "noopener");
    } else {
      const a = h("a", { href, download: dispositionName(resp.headers.get("Content-Disposition")) || fallback });
      document.body.append(a);
      a.click();
      a.remove();
    }
    setTimeout(() => URL.revokeObjectURL(href), 60_000);
  } catch (e) {
    toast(`Download failed: ${e.message}`);
  }
}

const FORMATS = [
  ["mat", "MATLAB .mat", "every column with units, spec, snapshot, telemetry, indices, provenance (scipy.io)"],
  ["h5", "HDF5 .h5", "datasets with unit attributes and the same metadata (h5py)"],
  ["zip", "CSV + metadata .zip", "the CSV and a JSON sidecar: run, record, scale, controller, law, Ts, units, provenance"],
];

/**
 * Buttons: exports (`exportPath?format=`) and the report (`reportBase.html|.pdf`).
 * `params`: extra query (e.g. {ids}); `stem`: a fallback file name.
 */
export function exportButtons(exportPath, reportBase, params = {}, stem = "export") {
  const btn = (id, text, title, fn) => h("button", { type: "button", id, title, onclick: fn }, text);
  return h("div", { class: "toolbar export-buttons" },
    FORMATS.map(([fmt, text, title]) => btn(`export-${fmt}`, text, title,
      () => download(exportPath, { ...params, format: fmt }, `${stem}.${fmt}`))),
    btn("report-html", "Report (HTML)", "a self-contained page: Table 2 layout, figures, provenance; opens offline",
      () => download(`${reportBase}.html`, params, `${stem}-report.html`, { open: true })),
    btn("report-pdf", "Report (PDF)", "the same report as PDF",
      () => download(`${reportBase}.pdf`, params, `${stem}-report.pdf`)));
}
