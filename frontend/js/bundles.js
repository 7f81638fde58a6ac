// Databases and systems: the list of databases, and the bundle of one (database, system) — its
// columnar table, comparison profiles and percentile ranks — loaded once, or computed by a job
// when the system is not the one the database was built for.

import { ApiError, adaptComparisons, adaptTable, request } from "./api.js";
import { $, hideProgress, setStatus, showError, showProgress } from "./dom.js";
import { fmt } from "./figure.js";
import { runJob } from "./jobs.js";
import { app } from "./page.js";
import { percentileRanks } from "./stats.js";

export function describeSystem(sys) {
  if (!sys) return "system unknown";
  const gs = sys.lgs_altitude_m === null || sys.lgs_altitude_m === undefined
    ? `${sys.n_lgs} NGS`
    : `${sys.n_lgs} LGS at ${fmt(sys.lgs_altitude_m / 1000)} km`;
  const extra = [];
  if (sys.zenith_deg) extra.push(`zenith ${fmt(sys.zenith_deg)}°`);
  if (sys.outer_scale_m !== undefined && sys.outer_scale_m !== 25) extra.push(`L0 ${fmt(sys.outer_scale_m)} m`);
  return [`${gs}`, `noise ${fmt(sys.noise_rad2)} rad²`, `D ${fmt(sys.telescope_diameter_m)} m`, ...extra].join(" · ");
}

/** A database's name in the list: job results carry their system and id, so two never read alike. */
function databaseLabel(d) {
  const ast = (d.asterisms_arcmin ?? []).map(fmt).join(", ");
  if (d.source === "default" || d.is_default || !d.system) return `${d.name} (${d.n_profiles} profiles)`;
  const base = String(d.name).split(" / ")[0];
  return `${base} · Θ ${ast}′ · ${describeSystem(d.system)} (${d.n_profiles} profiles, ${d.id.slice(0, 8)})`;
}

export function systemKey(baseDb, sys) {
  return JSON.stringify([baseDb, sys ?? null]);
}

export async function refreshDatabases() {
  try {
    app.databases = await request("/databases");
  } catch (err) {
    showError("list of databases", err);
  }
  const sel = $("#db-select");
  const shown = app.databases.filter((d) => d.has_errors !== false);
  sel.replaceChildren(...shown.map((d) => {
    const o = document.createElement("option");
    o.value = d.id;
    o.textContent = databaseLabel(d);
    o.selected = d.id === app.baseDb;
    return o;
  }));
  return app.databases;
}

/** Load (or take from the cache) the table and comparisons of one database. */
export async function loadBundle(key, dbId, summary) {
  if (app.bundles.has(key)) return app.bundles.get(key);
  setStatus(`loading the table of ${summary?.name ?? dbId}…`, true);
  const enc = encodeURIComponent(dbId);
  // a large database: its histograms of every profile and a stratified subset of the points
  const [rawTable, rawComparisons] = await Promise.all([
    request(`/databases/${enc}/table${summary?.large ? "?points=auto" : ""}`),
    request(`/databases/${enc}/comparisons`).catch((err) => {
      showError(`comparison profiles of ${dbId} (plots are drawn without them)`, err);
      return [];
    }),
  ]);
  performance.mark("tomoscope:table-fetched");
  const table = adaptTable(rawTable);
  if (table.asterisms.length === 0) throw new ApiError(`database ${dbId} has no error table yet`);
  // decimated: t.n points drawn of t.nTotal profiles; every statistic is the server's, of all
  table.nTotal = rawTable.n_profiles ?? table.n;
  table.decimated = Boolean(rawTable.decimated);
  table.histograms = rawTable.histograms ?? null;
  const comparisons = adaptComparisons(rawComparisons, table.asterisms);
  const bundle = { key, dbId, summary, table, comparisons, tag: describeSystem(summary?.system) };
  // a subset's columns as sent, to which addPoints adds the profiles it asks for
  if (table.decimated) bundle.raw = rawTable;
  defineRanks(bundle, rawTable);
  performance.mark("tomoscope:table-ready");
  app.bundles.set(key, bundle);
  return bundle;
}

/**
 * Add to a large database's subset of points those of `ids` that are not among them, asked of
 * the server (`/points/of`): the selected profile and the picker's choices are then drawn in
 * every plot, at their percentiles among every profile. True when points were added.
 */
export async function addPoints(bundle, ids) {
  const t = bundle.table;
  const missing = [...new Set(ids.map(String))].filter((id) => !t.index.has(id));
  if (!t.decimated || !bundle.raw || missing.length === 0) return false;
  const q = missing.map((id) => `id=${encodeURIComponent(id)}`).join("&");
  const raw = await request(`/databases/${encodeURIComponent(bundle.dbId)}/points/of?${q}`);
  // another call may have added some while this one travelled
  const pick = raw.ids.map(String).flatMap((id, i) => (t.index.has(id) ? [] : [i]));
  if (pick.length === 0) return false;
  bundle.raw = appendPoints(bundle.raw, raw, pick);
  const { nTotal, decimated, histograms } = t;
  Object.assign(t, adaptTable(bundle.raw), { nTotal, decimated, histograms });
  defineRanks(bundle, bundle.raw);
  return true;
}

/** The columns of `a` (`a.ids.length` points) followed by those of `b` at rows `pick`. */
function appendPoints(a, b, pick) {
  const n = a.ids.length;
  const join = (x, y) => {
    if (Array.isArray(x)) return x.length === n && Array.isArray(y) ? x.concat(pick.map((i) => y[i])) : x;
    if (x && typeof x === "object" && y && typeof y === "object") {
      return Object.fromEntries(Object.entries(x).map(([k, v]) => [k, join(v, y[k])]));
    }
    return x;
  };
  const { asterisms_arcmin: asterisms, histograms, ...columns } = a;
  return { ...join(columns, b), asterisms_arcmin: asterisms, histograms, n_points: n + pick.length };
}

/**
 * Percentile ranks (the API's mid-rank definition) on first use: the first paint needs none.
 * Of a subset of the points, the server's ranks among every profile.
 */
function defineRanks(bundle, rawTable) {
  const table = bundle.table;
  const serverPct = rawTable.percentiles ?? null;
  const ranks = (name, values) => (serverPct ? Float64Array.from(serverPct[name], (v) => v ?? NaN) : percentileRanks(values));
  lazy(bundle, "pct", () => table.asterisms.map((a, k) => {
    if (!serverPct) return percentileRanks(table.total[k]);
    const key = Object.keys(serverPct.total_nm).find((s) => Math.abs(Number(s) - a) < 1e-9);
    return Float64Array.from(serverPct.total_nm[key], (v) => v ?? NaN);
  }));
  lazy(bundle, "pctR0", () => ranks("r0_m", table.r0_m));
  lazy(bundle, "pctTheta0", () => ranks("theta0_arcsec", table.theta0_arcsec));
  lazy(bundle, "pctHeff", () => ranks("heff_m", table.heff_m));
  lazy(bundle, "pctGl", () => ranks("gl_fraction", table.gl_fraction));
}

function lazy(obj, name, compute) {
  Object.defineProperty(obj, name, {
    configurable: true,
    enumerable: true,
    get() {
      const value = compute();
      Object.defineProperty(obj, name, { value, enumerable: true });
      return value;
    },
  });
}

/** The bundle of (database, system): a job computes it if the system is not the one built. */
export async function ensureBundle(base, system) {
  const key = systemKey(base.id, system);
  if (app.bundles.has(key)) return app.bundles.get(key);
  let dbId = base.id;
  let summary = base;
  if (system) {
    const overrides = {};
    if (system.n_lgs !== null && system.n_lgs !== undefined) overrides.n_lgs = system.n_lgs;
    if (system.noise_rad2 !== null && system.noise_rad2 !== undefined) overrides.noise_rad2 = system.noise_rad2;
    if (system.lgs_altitude_m !== undefined) overrides.lgs_altitude_m = system.lgs_altitude_m;
    for (const k of ["zenith_deg", "outer_scale_m"]) {
      if (system[k] !== null && system[k] !== undefined) overrides[k] = system[k];
    }
    const body = { database: base.id, system: overrides };
    if (system.asterisms_arcmin?.length) body.asterisms_arcmin = system.asterisms_arcmin;
    setStatus("computing the errors of every profile for the new system…", true);
    showProgress(0, "queued");
    try {
      dbId = await runJob(body, showProgress);
    } finally {
      hideProgress();
    }
    summary = (await refreshDatabases()).find((d) => d.id === dbId) ?? { id: dbId, name: dbId };
  }
  return loadBundle(key, dbId, summary);
}
