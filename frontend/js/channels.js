// The fixed sample-row layout, mirrored from rt_engine/channels.py (a pytest test keeps them equal).
export const CHANNELS = [
  ["t", "s", "time since the start of the record"],
  ["ag", "m/s^2", "ground acceleration (scaled record)"],
  ["x1", "m", "floor 1 displacement relative to the ground (x1r)"],
  ["x2", "m", "floor 2 displacement relative to the ground"],
  ["x3", "m", "floor 3 displacement relative to the ground"],
  ["v1", "m/s", "floor 1 velocity relative to the ground"],
  ["v2", "m/s", "floor 2 velocity relative to the ground"],
  ["v3", "m/s", "floor 3 velocity relative to the ground"],
  ["a1", "m/s^2", "floor 1 absolute acceleration"],
  ["a2", "m/s^2", "floor 2 absolute acceleration"],
  ["a3", "m/s^2", "floor 3 absolute acceleration"],
  ["xp_des", "m", "desired piston displacement d = x1/S_L"],
  ["xp_cmd", "m", "commanded piston displacement (compensator output u)"],
  ["xp", "m", "measured piston displacement (LVDT)"],
  ["vp", "m/s", "piston velocity"],
  ["v_cmd", "V", "commanded damper voltage"],
  ["u_f", "V", "filtered damper voltage u (Eq 11)"],
  ["f_des", "N", "desired damper force (damper scale) from the control law"],
  ["f_d", "N", "measured damper force (load cell, damper scale)"],
  ["F", "N", "force on the structure F = S_F*f_d"],
  ["z", "1", "Bouc-Wen evolutionary variable z"],
].map(([name, unit, description]) => ({ name, unit, description }));

export const CHANNEL_NAMES = CHANNELS.map((c) => c.name);
export const CHANNEL_INDEX = Object.fromEntries(CHANNELS.map((c, i) => [c.name, i]));

export function unitOf(name) {
  const i = CHANNEL_INDEX[name];
  return i === undefined ? "" : CHANNELS[i].unit;
}
