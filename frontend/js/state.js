// The page's state lives in location.hash, so a view is a link that can be shared. The system
// fields carry the API's names (those of `system` in POST /jobs and …/whatif/sample):
//   #profile=<id>&db=<database>&view=<tab>&a=<Θ for density, picker, studies>&pa=<Θ>&pb=<Θ>
//    &x=r0|theta0|heff|gl (density against)&units=nm|J|H|K (errors as nm or Strehl)
//    &asterisms_arcmin=1,2,4&n_lgs=6&noise_rad2=1&lgs_altitude_m=90000|ngs&zenith_deg=30
//    &outer_scale_m=25                    (the system every plot shows, when not the database's)
//    &wi.asterism_arcmin=3.3&wi.noise_rad2=2&…  (the live what-if's sliders, same names)
//    &track=<id>                          (the percentile track of that profile)
//    &overlay=<comparison name or profile:<id>>&median=1
// parseHash and formatHash are inverse: app.js is the only writer of the hash.

/** The AO-system fields a link may set, by their API names. */
export const SYSTEM_FIELDS = ["n_lgs", "noise_rad2", "lgs_altitude_m", "zenith_deg", "outer_scale_m"];
const WHATIF_PREFIX = "wi.";
// Links written before the keys took the API's names.
const OLD_SYSTEM_KEYS = { ast: "asterisms_arcmin", nlgs: "n_lgs", noise: "noise_rad2", hlgs: "lgs_altitude_m", zen: "zenith_deg", l0: "outer_scale_m" };

export const VIEWS = ["distributions", "cumulative", "table", "pairs", "scaling", "averaging", "compression"];
export const DENSITY_X = ["r0", "theta0", "heff", "gl"];
export const UNITS = ["nm", "J", "H", "K"];

function numberOf(v) {
  if (v === null || v === "") return null;
  const x = Number(v);
  return Number.isFinite(x) ? x : null;
}

/** System fields under `prefix`: a missing field is undefined (as built); NGS is lgs_altitude_m null. */
function readSystem(p, prefix) {
  const sys = {};
  let any = false;
  for (const f of SYSTEM_FIELDS) {
    const v = p.get(prefix + f);
    if (v === null) continue;
    any = true;
    if (f === "lgs_altitude_m" && v === "ngs") sys[f] = null;
    else {
      const x = numberOf(v);
      if (x !== null) sys[f] = x;
    }
  }
  return any ? sys : null;
}

function writeSystem(p, prefix, sys) {
  for (const f of SYSTEM_FIELDS) {
    const v = sys[f];
    if (v === undefined) continue;
    if (f === "lgs_altitude_m" && v === null) p.set(prefix + f, "ngs");
    else if (v !== null) p.set(prefix + f, String(v));
  }
}

/**
 * Parse a hash string into the state object.
 * @returns {{profile: string|null, db: string|null, a: number|null, pa: number|null,
 *   pb: number|null, view: string, x: string, units: string, overlay: string, median: boolean,
 *   system: null | {asterisms_arcmin: number[], n_lgs?: number, noise_rad2?: number,
 *     lgs_altitude_m?: number|null, zenith_deg?: number, outer_scale_m?: number},
 *   whatif: null | {asterism_arcmin: number|null, system: object}, track: string|null}}
 */
export function parseHash(hash) {
  const p = new URLSearchParams(hash.replace(/^#/, ""));
  for (const [old, name] of Object.entries(OLD_SYSTEM_KEYS)) {
    if (p.has(old) && !p.has(name)) p.set(name, p.get(old));
  }
  const num = (k) => numberOf(p.get(k));
  let system = null;
  const fields = readSystem(p, "");
  if (fields || p.has("asterisms_arcmin")) {
    const ast = (p.get("asterisms_arcmin") ?? "")
      .split(",")
      .filter((s) => s.trim() !== "")
      .map((s) => Number(s))
      .filter((x) => Number.isFinite(x) && x >= 0);
    system = { asterisms_arcmin: ast, ...fields };
  }
  let whatif = null;
  const wiSystem = readSystem(p, WHATIF_PREFIX);
  if (wiSystem || p.has(`${WHATIF_PREFIX}asterism_arcmin`)) {
    whatif = { asterism_arcmin: num(`${WHATIF_PREFIX}asterism_arcmin`), system: wiSystem ?? {} };
  }
  const view = p.get("view");
  const x = p.get("x");
  const units = p.get("units");
  return {
    profile: p.get("profile") || null,
    db: p.get("db") || null,
    a: num("a"),
    pa: num("pa"),
    pb: num("pb"),
    view: VIEWS.includes(view) ? view : "distributions",
    x: DENSITY_X.includes(x) ? x : "r0",
    units: UNITS.includes(units) ? units : "nm",
    overlay: p.get("overlay") ?? "",
    median: p.get("median") === "1",
    system,
    whatif,
    track: p.get("track") || null,
  };
}

/** The hash string of a state object (keys with their default value are left out). */
export function formatHash(state) {
  const p = new URLSearchParams();
  if (state.profile) p.set("profile", state.profile);
  if (state.db) p.set("db", state.db);
  if (state.view && state.view !== "distributions") p.set("view", state.view);
  if (state.a !== null && state.a !== undefined) p.set("a", String(state.a));
  if (state.pa !== null && state.pa !== undefined) p.set("pa", String(state.pa));
  if (state.pb !== null && state.pb !== undefined) p.set("pb", String(state.pb));
  if (state.x && state.x !== "r0") p.set("x", state.x);
  if (state.units && state.units !== "nm") p.set("units", state.units);
  if (state.overlay) p.set("overlay", state.overlay);
  if (state.median) p.set("median", "1");
  const s = state.system;
  if (s) {
    if (s.asterisms_arcmin?.length) p.set("asterisms_arcmin", s.asterisms_arcmin.join(","));
    writeSystem(p, "", s);
  }
  const w = state.whatif;
  if (w) {
    if (w.asterism_arcmin !== null && w.asterism_arcmin !== undefined) p.set(`${WHATIF_PREFIX}asterism_arcmin`, String(w.asterism_arcmin));
    writeSystem(p, WHATIF_PREFIX, w.system ?? {});
  }
  if (state.track) p.set("track", state.track);
  // URLSearchParams escapes "," and ":" ; keep lists and "profile:<id>" readable.
  return "#" + p.toString().replace(/%2C/g, ",").replace(/%3A/g, ":");
}
