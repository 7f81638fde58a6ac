// The page's state lives in location.hash, so a view is a link that can be shared:
//   #profile=<id>&db=<database>&view=<tab>&a=<Θ for density, picker, studies>&pa=<Θ>&pb=<Θ>
//    &x=r0|theta0|heff|gl (density against)&units=nm|J|H|K (errors as nm or Strehl)
//    &ast=1,2,4&nlgs=6&noise=1&hlgs=90000   (another system; hlgs=ngs for natural guide stars)
//    &overlay=<comparison name or profile:<id>>&median=1
// parseHash and formatHash are inverse: app.js is the only writer of the hash.

const SYSTEM_KEYS = ["ast", "nlgs", "noise", "hlgs", "zen", "l0"];

export const VIEWS = ["distributions", "cumulative", "table", "pairs", "scaling", "averaging", "compression"];
export const DENSITY_X = ["r0", "theta0", "heff", "gl"];
export const UNITS = ["nm", "J", "H", "K"];

/**
 * Parse a hash string into the state object.
 * @returns {{profile: string|null, db: string|null, a: number|null, pa: number|null,
 *   pb: number|null, view: string, x: string, units: string, overlay: string, median: boolean,
 *   system: null | {asterisms_arcmin: number[], n_lgs: number|null, noise_rad2: number|null,
 *   lgs_altitude_m: number|null|undefined, zenith_deg: number|null, outer_scale_m: number|null}}}
 */
export function parseHash(hash) {
  const p = new URLSearchParams(hash.replace(/^#/, ""));
  const num = (k) => {
    const v = p.get(k);
    if (v === null || v === "") return null;
    const x = Number(v);
    return Number.isFinite(x) ? x : null;
  };
  let system = null;
  if (SYSTEM_KEYS.some((k) => p.has(k))) {
    const ast = (p.get("ast") ?? "")
      .split(",")
      .filter((s) => s.trim() !== "")
      .map((s) => Number(s))
      .filter((x) => Number.isFinite(x) && x >= 0);
    const hlgs = p.get("hlgs");
    system = {
      asterisms_arcmin: ast,
      n_lgs: num("nlgs"),
      noise_rad2: num("noise"),
      // undefined: as built; null: natural guide stars
      lgs_altitude_m: hlgs === null ? undefined : hlgs === "ngs" ? null : num("hlgs"),
      zenith_deg: num("zen"),
      outer_scale_m: num("l0"),
    };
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
    if (s.asterisms_arcmin?.length) p.set("ast", s.asterisms_arcmin.join(","));
    if (s.n_lgs !== null && s.n_lgs !== undefined) p.set("nlgs", String(s.n_lgs));
    if (s.noise_rad2 !== null && s.noise_rad2 !== undefined) p.set("noise", String(s.noise_rad2));
    if (s.lgs_altitude_m === null) p.set("hlgs", "ngs");
    else if (s.lgs_altitude_m !== undefined) p.set("hlgs", String(s.lgs_altitude_m));
    if (s.zenith_deg !== null && s.zenith_deg !== undefined) p.set("zen", String(s.zenith_deg));
    if (s.outer_scale_m !== null && s.outer_scale_m !== undefined) p.set("l0", String(s.outer_scale_m));
  }
  // URLSearchParams escapes "," and ":" ; keep lists and "profile:<id>" readable.
  return "#" + p.toString().replace(/%2C/g, ",").replace(/%3A/g, ":");
}
