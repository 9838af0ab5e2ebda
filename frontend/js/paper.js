// The paper's Table 1 (index meanings) and Table 2 (experimental values), for side-by-side display.

export const INDEX_META = [
  ["J1", "normalised peak floor acceleration", "-"],
  ["J2", "normalised RMS floor acceleration", "-"],
  ["J3", "1st-floor peak relative displacement", "cm"],
  ["J4", "1st-floor peak absolute acceleration", "m/s²"],
  ["J5", "peak control force / building weight", "-"],
  ["J6", "RMS damper force", "N"],
];

export const TRACKING_META = [
  ["tracking_delay_ms", "actuator tracking delay", "ms"],
  ["tracking_rms_pct", "RMS tracking error / peak desired", "%"],
  ["tracking_peak_pct", "peak tracking error / peak desired", "%"],
];

export const REFERENCE_META = [
  ["uncontrolled_peak_acc", "uncontrolled peak floor acceleration (J1 reference)", "m/s²"],
  ["uncontrolled_rms_acc", "uncontrolled RMS floor acceleration (J2 reference)", "m/s²"],
];

// Table 2 (experimental, real damper and actuator): J1..J6.
export const TABLE2 = {
  elcentro: { "clipped-qft": [0.67, 0.40, 3.36, 3.77, 0.12, 259.64], "model-qft": [0.62, 0.30, 2.31, 3.92, 0.11, 346.05] },
  lomaprieta: { "clipped-qft": [0.92, 0.47, 3.38, 5.25, 0.11, 178.04], "model-qft": [0.92, 0.41, 3.64, 5.47, 0.11, 283.86] },
  northridge: { "clipped-qft": [0.73, 0.52, 6.27, 5.94, 0.11, 202.37], "model-qft": [0.64, 0.42, 4.76, 5.06, 0.11, 302.42] },
};

export const EARTHQUAKE_NAMES = { elcentro: "El Centro", lomaprieta: "Loma Prieta", northridge: "Northridge" };

/** Which Table 2 earthquake a record name belongs to (built-in names and file names). */
export function earthquakeOf(record) {
  const r = String(record || "").toLowerCase();
  if (/elcentro|elc|impvall|ielc/.test(r)) return "elcentro";
  if (/loma|lomap/.test(r)) return "lomaprieta";
  if (/northr|sylmar/.test(r)) return "northridge";
  return null;
}

/** The paper's J1..J6 for a record and controller, or null. */
export function paperValues(record, controller) {
  const eq = earthquakeOf(record);
  return eq && TABLE2[eq][controller] ? TABLE2[eq][controller] : null;
}
