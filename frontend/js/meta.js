// Facts of the core the pages need, asked of the backend once per sign-in (GET /api/v1/meta):
// controllers, modes, limit keys (unit, label, bound kind), envelope peak keys, the channels in
// the sample row's order, the run spec's bounds. No page keeps its own copy of them.

import * as api from "./api.js";
import { setChannels } from "./channels.js";

let pending = null;
let loaded = null;

/** The meta answer (cached; a failed request is asked again next time). Fills channels.js. */
export function loadMeta() {
  if (!pending) {
    pending = api.get("/meta").then((m) => {
      setChannels(m.channels);
      loaded = m;
      return m;
    }, (e) => {
      pending = null;
      throw e;
    });
  }
  return pending;
}

/** The loaded meta answer (main.js loads it before any signed-in page renders). */
export function meta() {
  if (!loaded) throw new Error("meta.js: loadMeta() has not finished");
  return loaded;
}

/** [name, label] pairs of the controllers, for a select. */
export function controllerChoices() {
  return meta().controllers.map((c) => [c.name, c.label]);
}

/** The limit keys that have an envelope peak (stroke, force, ...), in the core's order. */
export function peakKeys() {
  return meta().limit_keys.filter((k) => k.peak);
}

/** A limit key's value as a form shows it (in ``shown_unit``; SI ``si`` × ``shown_factor``). */
export function limitShown(k, si) {
  return si === null || si === undefined || si === "" ? "" : Number((Number(si) * k.shown_factor).toPrecision(12));
}

/** A value typed in a limit field (``shown_unit``) back in the SI unit the API takes. */
export function limitSI(k, shown) {
  return Number((Number(shown) / k.shown_factor).toPrecision(12));
}

/** A limit key's label from the meta facts, with the unit its form field takes (e.g. "… [mm]"). */
export function limitLabel(k) {
  return `${k.label} [${k.shown_unit || k.unit}]`;
}

/** Whether a controller's runs have the damper attached (uncontrolled: no damper, no tracking). */
export function hasDamper(controller) {
  const c = meta().controllers.find((x) => x.name === controller);
  return !c || c.damper !== false;
}
