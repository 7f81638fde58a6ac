// The live what-if's shared state: its sliders, what it has asked and drawn, and the Θ and system
// the page's state asks for (whatif.js, the sliders and the sample; track.js, the track).

import { systemKey } from "./bundles.js";
import { fmt } from "./figure.js";
import { app } from "./page.js";
import { SYSTEM_FIELDS } from "./state.js";

// One slider per field of the API's what-if request (`asterism_arcmin`, then `system.*`).
export const SLIDERS = [
  { field: "asterism_arcmin", label: "asterism diameter Θ", min: 0.5, max: 6, step: 0.01, unit: "′" },
  { field: "noise_rad2", label: "WFS noise", min: 0, max: 10, step: 0.05, unit: " rad²" },
  { field: "n_lgs", label: "guide stars", min: 1, max: 12, step: 1, unit: "" },
  { field: "lgs_altitude_m", label: "LGS altitude", min: 60000, max: 150000, step: 1000, unit: " km", shown: 1e-3 },
  { field: "zenith_deg", label: "zenith angle", min: 0, max: 60, step: 1, unit: "°" },
  { field: "outer_scale_m", label: "outer scale L0", min: 5, max: 100, step: 1, unit: " m" },
];

export const AS_BUILT_DEFAULTS = { zenith_deg: 0, outer_scale_m: 25, lgs_altitude_m: 90000 };

/** What the what-if has asked, shown and drawn (its part of the page's state is app.state). */
export const w = {
  ready: false,
  moving: false, // a slider is being dragged: samples only, no job
  inflight: false, // a sample request is on its way
  pending: false, // the state moved since it was sent
  sampleSeq: 0,
  job: null, // {controller, key, id, started, reason}
  cancelled: null, // key of a whole-database job the user cancelled (not restarted for it)
  exact: null, // {key, table, dbId, want} of the last whole-database answer
  shown: null, // what the two plots should show: {kind: "sample"|"database", key, ...}
  drawn: null, // what they show
  track: null, // {key, id, controller, started, result, timer}
  trackCancelled: null,
  trackDrawn: null,
  profile: null, // the selection the plots were last brought to
};

export const idOf = (field) => `wi-${field}`;

/** Θ as a short number: 3.2 reads 3.2, not 3.20. */
export const short = (v, step) => String(Number(v.toFixed(step < 1 ? 2 : 0)));

/** The bundle of the shown database as built: the sliders' "as built" values. */
export function built() {
  return app.bundles.get(systemKey(app.baseDb, null)) ?? null;
}

/** Θ and system the state asks for, the database's own values filling what it leaves out. */
export function wanted() {
  const b = built();
  if (!b) return null;
  const sys = b.summary?.system ?? {};
  const ast = b.table.asterisms;
  const wi = app.state.whatif;
  const clamp = (v) => Math.min(6, Math.max(0.5, v));
  const theta = clamp(wi?.asterism_arcmin ?? ast[Math.floor((ast.length - 1) / 2)] ?? 2);
  const system = {};
  for (const f of SYSTEM_FIELDS) {
    const v = wi?.system?.[f];
    if (v !== undefined) system[f] = v;
    else if (f === "lgs_altitude_m") system[f] = sys[f] ?? null; // no altitude: natural guide stars
    else system[f] = sys[f] ?? AS_BUILT_DEFAULTS[f];
  }
  return { theta, system };
}

export function keyOf(want) {
  return JSON.stringify([app.baseDb, want.system, want.theta]);
}

export function describe(system, theta) {
  const s = system;
  const gs = s.lgs_altitude_m === null ? `${s.n_lgs} NGS` : `${s.n_lgs} LGS at ${fmt(s.lgs_altitude_m / 1000)} km`;
  const ast = theta === undefined ? "" : `, Θ = ${short(theta, 0.01)}′`;
  return `${gs}${ast}, noise ${s.noise_rad2} rad², z = ${s.zenith_deg}°, L0 = ${s.outer_scale_m} m`;
}
