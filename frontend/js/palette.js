// The ONE colour palette of the dashboard's floors, runs and series: Okabe & Ito's
// colour-blind-safe set ("Color Universal Design", 2008), distinguishable with protanopia,
// deuteranopia and tritanopia. Yellow (#F0E442) is left to the end: it is hard to see as a thin
// line on white. Every page takes its series colours from here (plots.js re-exports COLORS).

export const OKABE_ITO = {
  blue: "#0072B2", vermillion: "#D55E00", bluishGreen: "#009E73", orange: "#E69F00",
  reddishPurple: "#CC79A7", skyBlue: "#56B4E9", black: "#000000", yellow: "#F0E442",
};

export const COLORS = [OKABE_ITO.blue, OKABE_ITO.vermillion, OKABE_ITO.bluishGreen, OKABE_ITO.orange,
  OKABE_ITO.reddishPurple, OKABE_ITO.skyBlue, OKABE_ITO.black, OKABE_ITO.yellow];

/** The colour of the i-th series (floor, run, controller), cycling through the palette. */
export function colorOf(i) {
  return COLORS[((i % COLORS.length) + COLORS.length) % COLORS.length];
}
