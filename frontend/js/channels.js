// The sample-row layout (rt_engine/core/channels.py), as the backend serves it (GET /api/v1/meta):
// meta.js fills these once signed in, before any page renders.

export let CHANNELS = [];
export let CHANNEL_NAMES = [];
export let CHANNEL_INDEX = {};

/** Set the channel list ([{name, unit, description}], in row order). */
export function setChannels(list) {
  CHANNELS = list.map(({ name, unit, description }) => ({ name, unit, description }));
  CHANNEL_NAMES = CHANNELS.map((c) => c.name);
  CHANNEL_INDEX = Object.fromEntries(CHANNELS.map((c, i) => [c.name, i]));
}

export function unitOf(name) {
  const i = CHANNEL_INDEX[name];
  return i === undefined ? "" : CHANNELS[i].unit;
}
