// The tomoscope dashboard. One render path: the state lives in location.hash (state.js), every
// change goes through commit() (the only writer of the hash), a pasted link (hashchange) or
// Back/Forward (popstate), and render() brings the screen to the state, the live what-if's card
// included, redrawing only the parts whose inputs changed.
// Distributions are drawn from the database's columnar table; densities, percentile shifts, the
// representative-profile search, fits and tables come from the API's analyses.

import { ApiError, adaptComparisons, adaptTable, request } from "./api.js";
import { runJob } from "./jobs.js";
import { setMarker } from "./marker.js";
import {
  COLOURS, DENSITY_PARAMS, STREHL_NOTE, bindWindowPoints, densityFigure, exportFigure, fmt, histogramFigure, percentileFigure, profileFigure, relabel,
} from "./plots.js";
import { formatHash, parseHash } from "./state.js";
import { BANDS, inUnits, percentileRanks } from "./stats.js";
import { drawExplain, drawStudy, STUDY_VIEWS } from "./views.js";
import { initWhatIf, renderWhatIf } from "./whatif.js";
import { tiptopSelection } from "./tiptop.js";

const $ = (sel) => document.querySelector(sel);

export const app = {
  state: parseHash(location.hash),
  databases: [],
  baseDb: null, // the database whose profiles are shown (its own system = "as built")
  current: null, // the bundle drawn now: {key, dbId, summary, table, comparisons, ...}
  bundles: new Map(), // system key -> bundle: going back to a system is instant
  profiles: new Map(), // "db/id" -> profile detail (promise)
  median: new Map(), // db -> median profile (promise)
  analyses: new Map(), // API path -> answer (promise); databases never change
  drawn: new Map(), // plot div id -> key of what it shows
  firstPaintDone: false,
  gl: webglAvailable(),
};

/**
 * Whether plotly's WebGL traces can run here. They need WebGL and, since regl compiles its shaders
 * with `new Function`, a Content-Security-Policy that allows eval; otherwise the 10 000 points are
 * SVG (the same picture, several times slower to draw).
 */
function webglAvailable() {
  try {
    // eslint-disable-next-line no-new-func
    new Function("return 0");
  } catch {
    return false;
  }
  try {
    return Boolean(document.createElement("canvas").getContext("webgl"));
  } catch {
    return false;
  }
}

// -- small UI helpers ----------------------------------------------------------------------------

function setStatus(text, busy = false) {
  const el = $("#status");
  el.textContent = text;
  el.classList.toggle("busy", busy);
  document.body.dataset.busy = busy ? "true" : "false";
}

/** Show an error in words; `context` says what the page was trying to do. */
export function showError(context, err) {
  const box = $("#errors");
  const item = document.createElement("div");
  item.className = "error";
  const msg = err instanceof ApiError || err instanceof Error ? err.message : String(err);
  const text = document.createElement("span");
  text.textContent = `${context}: ${msg}`;
  const close = document.createElement("button");
  close.type = "button";
  close.textContent = "dismiss";
  close.addEventListener("click", () => item.remove());
  item.append(text, close);
  box.append(item);
}

let dragging = false; // a slider's motion under way: its one history entry is replaced as it moves

/** Whether the address already says `h` (an empty hash reads as "#"). */
function addressIs(h) {
  return h === location.hash || (h === "#" && location.hash === "");
}

/**
 * The only writer of location.hash (pushState and replaceState fire no hashchange):
 * "push" adds a history entry (a change Back should undo: selection, view, database, system,
 * a released slider); "transient" is a slider's motion: its first step adds one entry and the
 * later ones replace it, so Back undoes a whole drag; "replace" rewrites the entry (the state
 * normalised by render(), a cancelled computation).
 */
function writeHash(mode = "replace") {
  const h = formatHash(app.state);
  const url = h === "#" ? location.pathname + location.search : h;
  const same = addressIs(h);
  if (mode === "transient") {
    if (same) return;
    if (dragging) history.replaceState(null, "", url);
    else history.pushState(null, "", url);
    dragging = true;
    return;
  }
  if (mode === "push") {
    const inDrag = dragging;
    dragging = false;
    if (same) return; // a release where the motion left it: the drag's entry is the change
    if (inDrag) history.replaceState(null, "", url);
    else history.pushState(null, "", url);
    return;
  }
  if (!same) history.replaceState(null, "", url);
}

/**
 * Change the state, write the address, bring the screen to it.
 * @param {object} patch  fields of the state (state.js)
 * @param {{history?: "push"|"transient"|"replace"}} [options]  how the address changes (writeHash)
 */
export function commit(patch, { history: mode = "push" } = {}) {
  Object.assign(app.state, patch);
  writeHash(mode);
  // The what-if's part at once (render() brings it to the state again, idempotently): a slider
  // is answered without waiting for a render busy elsewhere (another system's job, a study).
  if (app.current) renderWhatIf();
  return scheduleRender();
}

/** The state read back from the address (a pasted link, Back or Forward). */
function fromAddress() {
  dragging = false;
  if (addressIs(formatHash(app.state))) return; // popstate and hashchange of one step
  app.state = parseHash(location.hash);
  scheduleRender();
}

const nextFrame = () => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));

function plotConfig() {
  return {
    responsive: true,
    displaylogo: false,
    // the card's PNG button exports the figure with its title, key and selection
    modeBarButtonsToRemove: ["lasso2d", "select2d", "toImage"],
  };
}

/** Draw a figure into a plot div with the page's one plot config. */
export async function draw(div, fig) {
  div.classList.toggle("gl-under", Boolean(fig.meta?.gl));
  await Plotly.react(div, fig.data, fig.layout, plotConfig());
  // a graph drawn while its card was laid out at another width (the number of cards changed
  // with the system) takes the card's width now, not the stale one plotly measured
  const svg = div.querySelector(".main-svg");
  if (svg && Math.abs(svg.getBoundingClientRect().width - div.clientWidth) > 2) await Plotly.Plots.resize(div);
  // a key at the foot that came out taller than the room its builder counted: more room
  const key = div.querySelector(".legend")?.getBoundingClientRect();
  const xtitle = div.querySelector(".xtitle")?.getBoundingClientRect();
  if (key && xtitle && fig.layout.legend?.yref === "container" && key.top < xtitle.bottom + 2) {
    await Plotly.relayout(div, { "margin.b": (div.layout.margin?.b ?? 46) + Math.ceil(xtitle.bottom + 4 - key.top) });
  }
  div._meta = fig.meta;
  div._fig = fig;
  div.dataset.drawn = "true";
  div.closest(".card")?.classList.remove("loading");
}

/** An analysis answer of the API, fetched once per path. */
export function analysis(path) {
  if (!app.analyses.has(path)) {
    const p = request(path);
    app.analyses.set(path, p);
    p.catch(() => app.analyses.delete(path));
  }
  return app.analyses.get(path);
}

// -- plotly.js, served by the API from the plotly wheel under a versioned URL --------------------

function scriptLoaded(el) {
  return new Promise((resolve) => {
    el.addEventListener("load", () => resolve(true), { once: true });
    el.addEventListener("error", () => resolve(false), { once: true });
  });
}

/**
 * plotly.js: the server writes its versioned `<script defer id="plotly-js">` into the page, so it
 * downloads while the page parses. Only where that is missing (the page served by another
 * static server) or failed is the URL asked from /health.
 */
async function loadPlotly() {
  if (window.Plotly) return;
  const tag = document.getElementById("plotly-js");
  if (tag && (await scriptLoaded(tag)) && window.Plotly) return;
  const health = await request("/health");
  const src = health.plotly_url
    ?? (health.plotly_version ? `/vendor/plotly-${health.plotly_version}.min.js` : null);
  if (!src) throw new ApiError("the server did not say where plotly.js is served (plotly_url in /health)");
  const s = document.createElement("script");
  s.src = src;
  const loaded = scriptLoaded(s);
  document.head.append(s);
  if (!(await loaded) || !window.Plotly) throw new ApiError(`cannot load plotly.js from ${src}`);
}

// -- databases and systems -----------------------------------------------------------------------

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

async function refreshDatabases() {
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
async function loadBundle(key, dbId, summary) {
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
  // Percentile ranks (the API's mid-rank definition) on first use: the first paint needs none.
  // Of a subset of the points, the server's ranks among every profile.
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
  performance.mark("tomoscope:table-ready");
  app.bundles.set(key, bundle);
  return bundle;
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
async function ensureBundle(base, system) {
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

function showProgress(fraction, status) {
  const wrap = $("#job-progress");
  wrap.hidden = false;
  const bar = wrap.querySelector("progress");
  bar.value = Math.max(0, Math.min(1, fraction));
  wrap.querySelector("span").textContent = `${status} ${(100 * bar.value).toFixed(0)} %`;
}

function hideProgress() {
  $("#job-progress").hidden = true;
}

// -- the render path -----------------------------------------------------------------------------

let rendering = null;
let renderAgain = false;

/** Run render() now, or once more after the one running (state changes are never lost). */
function scheduleRender() {
  if (rendering) {
    renderAgain = true;
    return rendering;
  }
  rendering = (async () => {
    do {
      renderAgain = false;
      try {
        await render();
      } catch (err) {
        showError("drawing the dashboard", err);
        setStatus("could not draw the data: see the message above");
      }
    } while (renderAgain);
    rendering = null;
  })();
  return rendering;
}

export function asterismIndex(t, value, fallback) {
  if (value !== null && value !== undefined) {
    const i = t.asterisms.findIndex((a) => Math.abs(a - value) < 1e-9);
    if (i >= 0) return i;
  }
  return fallback;
}

function fillSelect(sel, options, value) {
  const want = options.map(([v, label]) => `${v}\u0000${label}`).join("\u0001");
  if (sel.dataset.options !== want) {
    sel.replaceChildren(...options.map(([v, label]) => {
      const o = document.createElement("option");
      o.value = String(v);
      o.textContent = label;
      return o;
    }));
    sel.dataset.options = want;
  }
  sel.value = String(value);
}

async function render() {
  const s = app.state;
  // 1. the database and the system
  let dbs = app.databases;
  // a link to a database made since the list was fetched (a job's result): ask again once
  if (s.db && !dbs.some((d) => d.id === s.db)) dbs = await refreshDatabases();
  let base = s.db ? dbs.find((d) => d.id === s.db) : null;
  if (s.db && !base) {
    showError("database", new ApiError(`no database ${s.db}; showing the default one`));
    s.db = null;
  }
  base = base || dbs.find((d) => d.is_default) || dbs[0];
  if (!base) throw new ApiError("the server has no database");
  if (app.baseDb !== base.id) {
    app.baseDb = base.id;
    $("#db-select").value = base.id;
  }
  // The database as built first, so that "as built" is one click away even when the link asks
  // for another system.
  await ensureBundle(base, null);
  let bundle;
  try {
    bundle = await ensureBundle(base, s.system);
  } catch (err) {
    showError("another system", err);
    setStatus("the new system could not be computed; the plots show the database as built");
    s.system = null;
    bundle = await ensureBundle(base, null);
  }
  const changed = app.current !== bundle;
  app.current = bundle;
  const t = bundle.table;
  document.body.dataset.systemKey = bundle.key;
  document.body.dataset.database = bundle.dbId;
  // 2. the asterisms shown, normalised to built ones
  const mid = Math.floor((t.asterisms.length - 1) / 2);
  s.a = t.asterisms[asterismIndex(t, s.a, mid)];
  s.pa = t.asterisms[asterismIndex(t, s.pa, 0)];
  s.pb = t.asterisms[asterismIndex(t, s.pb, t.asterisms.length - 1)];
  if (s.profile && !t.index.has(s.profile)) {
    showError("selection", new ApiError(`profile ${s.profile} is not in database ${bundle.dbId}`));
    s.profile = null;
  }
  writeHash();
  if (changed) {
    fillSystemForm(bundle);
    renderHistory();
    fillOverlaySelect();
  }
  const astOptions = t.asterisms.map((a) => [a, `${fmt(a)}′`]);
  for (const [sel, v] of [["#density-asterism", s.a], ["#pick-asterism", s.a], ["#pct-a", s.pa], ["#pct-b", s.pb], ["#study-asterism", s.a]]) fillSelect($(sel), astOptions, v);
  $("#density-x").value = s.x;
  $("#units").value = s.units;
  $("#overlay-median").checked = s.median;
  fillOverlayValue();
  for (const el of document.querySelectorAll(".system-tag")) el.textContent = systemTagText(bundle);
  showTabs(s.view);
  renderWhatIf(); // starts what it needs (samples, jobs, the track) and draws what has come

  // 3. the parts of the view shown, each redrawn only when what it shows changed
  if (s.view === "distributions") {
    await renderHistograms();
    if (!app.firstPaintDone) {
      // First meaningful paint: the error distribution of every asterism is on the screen.
      await nextFrame();
      app.firstPaintDone = true;
      performance.mark("tomoscope:first-meaningful-paint");
    }
    await renderDensity();
    await renderPercentiles();
    await renderProfile();
    placeMarkers();
    renderExplain();
  } else {
    await drawStudy(s.view);
  }
  renderSelectionInfo();
  renderPicker();
  bindPlotClicks();
  const drawn = t.decimated ? ` (${t.n} of them drawn as points; statistics of all)` : "";
  setStatus(`${t.nTotal ?? t.n} profiles${drawn} · ${bundle.tag} · Θ = ${t.asterisms.map(fmt).join(", ")}′`);
  if (!document.body.dataset.ready) performance.mark("tomoscope:all-plots-drawn");
  document.body.dataset.ready = "true";
  document.body.dataset.view = s.view;
  if (s.profile) document.body.dataset.selected = s.profile;
  else delete document.body.dataset.selected;
}

export function systemTagText(b) {
  return `${b.tag} · database ${b.summary?.name ?? b.dbId}`;
}

function showTabs(view) {
  for (const sec of document.querySelectorAll("main > .view")) sec.hidden = sec.id !== `view-${view}`;
  for (const tab of document.querySelectorAll(".tabs a[data-view]")) {
    if (tab.dataset.view === view) tab.setAttribute("aria-current", "page");
    else tab.removeAttribute("aria-current");
  }
}

/** Redraw a plot when `key` differs from what it shows. */
async function part(div, key, build) {
  if (app.drawn.get(div.id) === key && div.dataset.drawn) return false;
  const fig = await build();
  if (!fig) return false;
  await draw(div, fig);
  app.drawn.set(div.id, key);
  return true;
}

function size(div) {
  // Sizes rounded to 20 px: a redraw (labels placed anew) only when the plot really changed.
  return [Math.round((div.clientWidth || 400) / 20) * 20, Math.round((div.clientHeight || 300) / 20) * 20];
}

async function renderHistograms() {
  const b = app.current;
  const t = b.table;
  const holder = $("#histograms");
  const cards = [];
  t.asterisms.forEach((a, k) => {
    let card = holder.children[k];
    if (!card) {
      card = $("#tpl-hist").content.firstElementChild.cloneNode(true);
      holder.append(card);
    }
    card.dataset.asterism = String(a);
    card.querySelector("h2").textContent = `Error at Θ = ${fmt(a)}′`;
    card.querySelector(".system-tag").textContent = systemTagText(b);
    const div = card.querySelector(".plot");
    div.id = `plot-hist-${k}`;
    div.dataset.kind = "histogram";
    div.dataset.asterismIndex = String(k);
    cards.push(card);
  });
  while (holder.children.length > t.asterisms.length) holder.lastElementChild.remove();
  const strehl = $("#strehl-note");
  strehl.hidden = !(app.state.units in BANDS);
  strehl.textContent = STREHL_NOTE;
  // The log-normal fits come after the first paint; the bars do not wait for them.
  const fits = app.firstPaintDone ? await distributions(b).catch(() => null) : null;
  // a decimated table: the bars are the server's histograms of every profile
  const aggregates = t.decimated ? await histogramsOf(b, app.state.units) : null;
  await Promise.all(cards.map((card, k) => {
    const div = card.querySelector(".plot");
    const [w, h] = size(div);
    const fit = fits?.[k]?.lognormal ?? null;
    const aggregate = aggregates?.find((g) => Math.abs(g.asterism_arcmin - t.asterisms[k]) < 1e-9) ?? null;
    const key = JSON.stringify([b.key, k, app.state.units, w, h, Boolean(fit)]);
    return part(div, key, () => histogramFigure(t, k, b.comparisons, { units: app.state.units, width: w, height: h, fit, aggregate }));
  }));
  if (!app.firstPaintDone) performance.mark("tomoscope:histograms-drawn");
  if (!fits && app.firstPaintDone === false) {
    // draw the fits in as soon as they are known
    distributions(b).then(() => app.current === b && scheduleRender()).catch((err) => showError("log-normal fits", err));
  }
}

/** The server's histograms of every profile (in nm they came with the decimated table). */
function histogramsOf(b, units) {
  if (units === "nm" && b.table.histograms) return Promise.resolve(b.table.histograms);
  return analysis(`/databases/${encodeURIComponent(b.dbId)}/histograms?units=${units}`).then((r) => r.histograms);
}

/** /distribution of every asterism (histogram, quartiles with intervals, log-normal fit). */
export function distributions(b) {
  return analysis(`/databases/${encodeURIComponent(b.dbId)}/distribution`).then((r) => {
    // in the order of the table's asterisms
    return b.table.asterisms.map((a) => r.distributions.find((d) => Math.abs(d.asterism_arcmin - a) < 1e-9) ?? null);
  });
}

async function renderDensity() {
  const b = app.current;
  const t = b.table;
  const s = app.state;
  const k = asterismIndex(t, s.a, 0);
  const div = $("#plot-density");
  div.dataset.kind = "density";
  const par = DENSITY_PARAMS[s.x];
  // on screen the title reads on into its selector ("Error vs [ground fraction]"); a PNG says it whole
  div.closest(".card").dataset.title = `Error vs ${{ r0: "r0", theta0: "θ0", heff: "h̄", gl: "ground fraction" }[s.x]}`;
  const [w, h] = size(div);
  const key = JSON.stringify([b.key, k, s.x, s.units, w, h]);
  await part(div, key, async () => {
    const card = div.closest(".card");
    card.classList.add("loading");
    // 64 × 64 for the full database; coarser for small ones, so that the smoothed histogram
    // (one bin of blur) still gives closed contours
    const bins = Math.max(12, Math.min(64, Math.round(Math.sqrt(t.n) / 1.6)));
    const r = await analysis(`/databases/${encodeURIComponent(b.dbId)}/density?asterism=${t.asterisms[k]}&x=${par.api}&bins=${bins}`);
    if (app.current !== b) return null;
    renderCorrelations(r.correlations);
    return densityFigure(t, k, b.comparisons, r.density, { units: s.units, x: s.x, width: w, height: h, gl: app.gl });
  });
  if (t.decimated && div.on) {
    bindWindowPoints(div, () => (app.current?.table.decimated ? {
      t: app.current.table, k: asterismIndex(app.current.table, app.state.a, 0), x: app.state.x, units: app.state.units,
      points: (q) => request(`/databases/${encodeURIComponent(app.current.dbId)}/points?${q}`),
    } : null));
  }
}

function renderCorrelations(list) {
  const names = { r0_m: "r0", theta0_arcsec: "θ0", heff_m: "h̄", gl_fraction: "ground fraction" };
  $("#density-correlations").textContent = "Spearman ρ of the error with " + (list ?? [])
    .map((c) => `${names[c.parameter] ?? c.parameter} ${c.spearman_rho.toFixed(2)}`).join(", ");
}

async function renderPercentiles() {
  const b = app.current;
  const s = app.state;
  const div = $("#plot-percentiles");
  div.dataset.kind = "percentiles";
  const [w, h] = size(div);
  const key = JSON.stringify([b.key, s.pa, s.pb, w, h]);
  await part(div, key, async () => {
    let r = await percentileShift(b, s.pa, s.pb);
    if (app.current !== b) return null;
    if (b.table.decimated) {
      // the points drawn at their percentiles among every profile; the movers by id
      const t = b.table;
      const ia = asterismIndex(t, s.pa, 0);
      const ib = asterismIndex(t, s.pb, 0);
      const mv = r.movers ?? { index: [], id: [] };
      r = { ...r, percentile_a: Array.from(b.pct[ia]), percentile_b: Array.from(b.pct[ib]),
        movers: { ...mv, index: (mv.id ?? []).map((id) => t.index.get(String(id)) ?? -1) } };
    }
    div._shift = r;
    return percentileFigure(b.table, r, { width: w, height: h, nAsterisms: b.table.asterisms.length, gl: app.gl });
  });
}

export function percentileShift(b, pa, pb) {
  const full = b.table.decimated ? "&full=false" : "";
  return analysis(`/databases/${encodeURIComponent(b.dbId)}/percentiles?a=${pa}&b=${pb}&n_named=5${full}`);
}

// -- selection -----------------------------------------------------------------------------------

/** Select a profile everywhere: rings and lines on every plot, the profile plot, the URL. */
export async function selectProfile(id) {
  performance.mark("tomoscope:select-start");
  const row = app.current?.table.index.get(String(id));
  if (row === undefined) {
    showError("selection", new ApiError(`profile ${id} is not in database ${app.current?.dbId}`));
    return;
  }
  await commit({ profile: String(id) });
  await nextFrame();
  performance.mark("tomoscope:select-end");
  performance.measure("tomoscope:selection", "tomoscope:select-start", "tomoscope:select-end");
}

/** Where the selected profile sits on a plot (data coordinates), or null. */
export function selectedSpec(div) {
  const b = app.current;
  const id = app.state.profile;
  const row = id ? b.table.index.get(id) : undefined;
  if (row === undefined || !div?.dataset.drawn) return null;
  const t = b.table;
  const kind = div.dataset.kind;
  if (kind === "histogram") return { kind: "line", x: inUnits(t.total[Number(div.dataset.asterismIndex)][row], app.state.units), label: id };
  if (kind === "density") {
    const par = DENSITY_PARAMS[app.state.x];
    const k = asterismIndex(t, app.state.a, 0);
    return { kind: "ring", x: t[par.column][row] * par.scale, y: inUnits(t.total[k][row], app.state.units), label: id };
  }
  if (kind === "percentiles" && div._shift) return { kind: "ring", x: div._shift.percentile_a[row], y: div._shift.percentile_b[row], label: id };
  if (kind === "cumulative") {
    const k = asterismIndex(t, app.state.a, 0);
    return { kind: "ring", x: inUnits(t.total[k][row], app.state.units), y: app.state.units === "nm" ? b.pct[k][row] : 100 - b.pct[k][row], label: `${id} (Θ = ${fmt(t.asterisms[k])}′)` };
  }
  return null;
}

/** The selection marker on every distribution plot (HTML over the plot: no redraw). */
function placeMarkers() {
  for (const div of document.querySelectorAll("#view-distributions .plot[data-drawn], #plot-cumulative[data-drawn]")) {
    if (div.dataset.kind === "profile" || div.dataset.kind === "explain") continue;
    const spec = selectedSpec(div);
    if (div.dataset.kind === "density") keepLabelsClear(div, spec);
    setMarker(div, spec);
  }
}

/**
 * The density's labels placed again clear of the selected profile's ring (only the annotations
 * are redrawn, not the points), or back where they were drawn when nothing is selected.
 */
function keepLabelsClear(div, spec) {
  const fig = div._fig;
  if (!fig?.meta?.labels) return;
  const key = JSON.stringify([app.drawn.get(div.id), spec?.x, spec?.y]);
  if (div._labelKey === key) return;
  div._labelKey = key;
  const annotations = relabel(fig, spec) ?? fig.meta.labels.annotations;
  Plotly.relayout(div, { annotations });
}

async function profileDetail(dbId, id) {
  const key = `${dbId}/${id}`;
  if (!app.profiles.has(key)) {
    const p = request(`/databases/${encodeURIComponent(dbId)}/profiles/${encodeURIComponent(id)}`);
    app.profiles.set(key, p);
    p.catch(() => app.profiles.delete(key));
  }
  return app.profiles.get(key);
}

function medianProfile(dbId) {
  if (!app.median.has(dbId)) {
    const p = request(`/databases/${encodeURIComponent(dbId)}/median-profile`);
    app.median.set(dbId, p);
    p.catch(() => app.median.delete(dbId));
  }
  return app.median.get(dbId);
}

async function renderProfile() {
  const b = app.current;
  const s = app.state;
  const div = $("#plot-profile");
  div.dataset.kind = "profile";
  const key = JSON.stringify([b.key, s.profile, s.overlay, s.median]);
  if (app.drawn.get(div.id) === key && div.dataset.drawn) return;
  const card = div.closest(".card");
  card.classList.add("loading");
  const waiting = [];
  if (s.median && !app.median.has(b.dbId)) waiting.push("the database median profile");
  if (s.profile && !app.profiles.has(`${b.dbId}/${s.profile}`)) waiting.push(`profile ${s.profile}`);
  card.dataset.loadingText = waiting.length ? `loading ${waiting.join(" and ")}…` : "drawing…";
  if (waiting.length) setStatus(`loading ${waiting.join(" and ")}…`, true);
  const traces = [];
  let title = "Profile";
  let when = "none selected: click a point or a bar, or use the picker";
  const jobs = [];
  if (s.profile) {
    jobs.push(profileDetail(b.dbId, s.profile).then((p) => {
      traces.push({ order: 0, label: `profile ${s.profile}`, heights_m: p.heights_m, cn2dh: p.cn2dh, colour: COLOURS.selected, width: 2.5 });
      title = `Profile ${s.profile}`;
      when = [p.night && `night ${p.night}`, p.time].filter(Boolean).join(" · ");
    }).catch((err) => showError(`profile ${s.profile}`, err)));
  }
  if (s.overlay.startsWith("profile:")) {
    const other = s.overlay.slice("profile:".length);
    jobs.push(profileDetail(b.dbId, other).then((p) => {
      traces.push({ order: 1, label: `profile ${other}`, heights_m: p.heights_m, cn2dh: p.cn2dh, colour: COLOURS.other, dash: "dot", markerSize: 5 });
    }).catch((err) => showError(`profile ${other}`, err)));
  } else {
    const overlay = b.comparisons.find((c) => c.name === s.overlay);
    if (overlay) traces.push({ order: 1, label: overlay.name, heights_m: overlay.heights_m, cn2dh: overlay.cn2dh, colour: COLOURS[overlay.kind] ?? COLOURS.other, dash: "dot", markerSize: 6 });
  }
  if (s.median) {
    jobs.push(medianProfile(b.dbId).then((m) => {
      traces.push({ order: 2, label: "database median profile", heights_m: m.heights_m, cn2dh: m.cn2dh, colour: COLOURS.median, dash: "dash", width: 1.5 });
    }).catch((err) => showError("median profile", err)));
  }
  await Promise.all(jobs);
  if (JSON.stringify([app.current.key, app.state.profile, app.state.overlay, app.state.median]) !== key) return; // superseded
  traces.sort((p, q) => p.order - q.order);
  $("#profile-title").textContent = title;
  $("#profile-when").textContent = when;
  await draw(div, profileFigure(traces, { width: div.clientWidth }));
  app.drawn.set(div.id, key);
}

function renderExplain() {
  const card = $("#card-explain");
  const id = app.state.profile;
  card.hidden = false;
  drawExplain(id).catch((err) => showError(`explaining profile ${id}`, err));
}

function renderSelectionInfo() {
  const b = app.current;
  const t = b.table;
  const id = app.state.profile;
  const row = id ? t.index.get(id) : undefined;
  $("#selection-empty").hidden = row !== undefined;
  $("#selection-body").hidden = row === undefined;
  if (row === undefined) return;
  $("#sel-id").textContent = id;
  $("#sel-when").textContent = [t.night[row] && `night ${t.night[row]}`, t.time[row]].filter(Boolean).join(" · ");
  const params = [
    ["r0 (500 nm)", `${(t.r0_m[row] * 100).toFixed(1)} cm`, b.pctR0[row]],
    ["θ0", `${t.theta0_arcsec[row].toFixed(2)}″`, b.pctTheta0[row]],
    ["h̄", `${(t.heff_m[row] / 1000).toFixed(2)} km`, b.pctHeff[row]],
    ["ground fraction (<1 km)", `${(100 * t.gl_fraction[row]).toFixed(0)} %`, b.pctGl[row]],
  ];
  $("#sel-params").replaceChildren(...params.map(([name, value, pct]) => rowOf([name, value, `${pct.toFixed(0)} %`])));
  const band = app.state.units in BANDS ? app.state.units : null;
  $("#sel-errors-head").replaceChildren(rowOf(["Θ", "total nm", "tomo nm", "noise nm", "pct", ...(band ? [`Strehl ${band}`] : [])], "th"));
  $("#sel-errors").replaceChildren(...t.asterisms.map((a, k) => rowOf([
    `${fmt(a)}′`,
    `${t.total[k][row].toFixed(0)}`,
    t.tomography ? `${t.tomography[k][row].toFixed(0)}` : "",
    t.noise ? `${t.noise[k][row].toFixed(0)}` : "",
    `${b.pct[k][row].toFixed(1)} %`,
    ...(band ? [inUnits(t.total[k][row], band).toFixed(3)] : []),
  ])));
  for (const a of document.querySelectorAll("#sel-downloads a")) {
    a.href = `/api/v1/databases/${encodeURIComponent(b.dbId)}/profiles/${encodeURIComponent(id)}/download?format=${a.dataset.format}`;
  }
  tiptopSelection(app, b, id);
}

export function rowOf(cells, tag = "td") {
  const tr = document.createElement("tr");
  for (const v of cells) {
    const td = document.createElement(tag);
    if (v instanceof Node) td.append(v);
    else td.textContent = v ?? "";
    tr.append(td);
  }
  return tr;
}

// -- representative-profile picker (POST /select) --------------------------------------------------

let pickTimer = null;
let pickSeq = 0;

function renderPicker() {
  const b = app.current;
  const k = asterismIndex(b.table, Number($("#pick-asterism").value), 0);
  const targets = ["error", "r0", "theta0"].map((s) => Number($(`#pick-${s}`).value));
  const key = JSON.stringify([b.key, b.table.asterisms[k], targets]);
  const list = $("#pick-results");
  for (const li of list.querySelectorAll("li")) li.classList.toggle("current", li.dataset.id === app.state.profile);
  if (list.dataset.key === key) return;
  list.dataset.key = key;
  for (const s of ["error", "r0", "theta0"]) $(`#pick-${s}-value`).textContent = `${$(`#pick-${s}`).value} %`;
  clearTimeout(pickTimer);
  const seq = ++pickSeq;
  pickTimer = setTimeout(async () => {
    try {
      const r = await request(`/databases/${encodeURIComponent(b.dbId)}/select`, {
        json: { asterisms_arcmin: [b.table.asterisms[k]], error_pct: targets[0], r0_pct: targets[1], theta0_pct: targets[2], n: 5 },
      });
      if (seq !== pickSeq) return;
      const sel = r.selections[0];
      list.replaceChildren(...sel.ids.map((id, i) => {
        const li = document.createElement("li");
        li.dataset.id = id;
        li.classList.toggle("current", id === app.state.profile);
        const btn = document.createElement("button");
        btn.type = "button";
        btn.textContent = id;
        btn.addEventListener("click", () => selectProfile(id));
        const info = document.createElement("span");
        const p = sel.percentiles;
        info.textContent = ` error ${p.error[i].toFixed(0)} %, r0 ${p.r0[i].toFixed(0)} %, θ0 ${p.theta0[i].toFixed(0)} % (off by ${sel.distance[i].toFixed(1)})`;
        li.append(btn, info, pickStability(b, id, p.error[i]));
        return li;
      }));
      list.dataset.asterism = String(b.table.asterisms[k]);
      list.dataset.ready = key;
    } catch (err) {
      if (seq === pickSeq) showError("representative profile", err);
    }
  }, 120);
}

/** How the profile's error percentile moves over the database's asterisms (as `tomoscope select`
 * gives it): its percentile at the picked asterism, then its lowest and highest over all. */
function pickStability(b, id, pct) {
  const span = document.createElement("span");
  span.className = "pick-stability";
  const row = b.table.index.get(id);
  const ast = b.table.asterisms;
  if (row === undefined || ast.length < 2) return span;
  const track = b.pct.map((col) => col[row]);
  span.dataset.low = String(Math.min(...track));
  span.dataset.high = String(Math.max(...track));
  span.textContent = ` · p${pct.toFixed(0)} → p${Math.min(...track).toFixed(0)}..p${Math.max(...track).toFixed(0)} over ${fmt(Math.min(...ast))}-${fmt(Math.max(...ast))}′`;
  span.title = ast.map((a, k) => `${fmt(a)}′: p${track[k].toFixed(1)}`).join(", ");
  return span;
}

// -- the system shown (the what-if sliders of whatif.js ask for another through requestSystem) --

function fillSystemForm(bundle) {
  $("#sys-shown").textContent = `${bundle.tag} · Θ = ${bundle.table.asterisms.map(fmt).join(", ")}′ · database ${bundle.summary?.name ?? bundle.dbId}`;
}

function sameAsBuilt(sys) {
  const base = app.bundles.get(systemKey(app.baseDb, null));
  if (!base) return false;
  const s = base.summary?.system;
  const ast = base.table.asterisms;
  return s && sys.n_lgs === s.n_lgs && sys.noise_rad2 === s.noise_rad2
    && (sys.lgs_altitude_m ?? null) === (s.lgs_altitude_m ?? null)
    && (sys.zenith_deg ?? s.zenith_deg) === s.zenith_deg && (sys.outer_scale_m ?? s.outer_scale_m) === s.outer_scale_m
    && sys.asterisms_arcmin.length === ast.length && sys.asterisms_arcmin.every((a, i) => Math.abs(a - ast[i]) < 1e-9);
}

/** Show the errors of another system (null: the database as built); a job computes them. */
export async function requestSystem(sys) {
  const system = sys && sameAsBuilt(sys) ? null : sys;
  await commit({ system });
}

function renderHistory() {
  const list = $("#sys-history");
  const prefix = JSON.stringify([app.baseDb]).slice(0, -1);
  list.replaceChildren(...[...app.bundles.values()].filter((b) => b.key.startsWith(prefix)).map((b) => {
    const li = document.createElement("li");
    const [, sys] = JSON.parse(b.key);
    const text = `${sys ? "" : "as built: "}Θ = ${b.table.asterisms.map(fmt).join(", ")}′ · ${b.tag}`;
    if (b === app.current) {
      // the system on the screen: a label, not a button that does nothing
      li.className = "current";
      const strong = document.createElement("strong");
      strong.textContent = "shown now";
      li.append(strong, document.createTextNode(` ${text}`));
    } else {
      const btn = document.createElement("button");
      btn.type = "button";
      btn.textContent = text;
      btn.title = "show this system again (computed already: nothing is recomputed)";
      btn.addEventListener("click", () => requestSystem(sys));
      li.append(btn);
    }
    return li;
  }));
}

// -- plot clicks and the PNG export ----------------------------------------------------------------

// Plotly keeps handlers across Plotly.react, so bind each plot once.
function bindPlotClicks() {
  for (const div of document.querySelectorAll(".plot[data-drawn]")) {
    if (div.dataset.clickBound) continue;
    div.dataset.clickBound = "true";
    div.on("plotly_click", (ev) => onPlotClick(div, ev));
  }
}

function onPlotClick(div, ev) {
  const pt = ev?.points?.[0];
  if (!pt || !app.current) return;
  const t = app.current.table;
  const kind = div.dataset.kind;
  let row = null;
  const trace = pt.data ?? {};
  if (kind === "histogram" && pt.curveNumber === 0) row = pt.customdata;
  else if ((kind === "density" || kind === "percentiles") && pt.curveNumber === 0) row = pt.pointNumber;
  else if (kind === "percentiles" && trace.name === "moved most") row = pt.customdata;
  else if (kind === "density" && typeof pt.customdata === "string") {
    // a comparison profile: overlay it on the profile plot rather than select it
    commit({ overlay: pt.customdata });
    return;
  } else if (typeof pt.customdata === "string" && t.index.has(pt.customdata)) row = t.index.get(pt.customdata);
  if (row === null || row === undefined || row < 0 || row >= t.n) return;
  selectProfile(t.ids[row]);
}

/** The figure of a card as a PNG: title, system, key and the selected profile in the image. */
export function exportPng(div, name) {
  const card = div.closest(".card");
  const title = cardTitle(card) || name;
  const fig = exportFigure(div, { title, subtitle: systemTagText(app.current), selected: selectedSpec(div) });
  return Plotly.downloadImage(fig, { format: "png", filename: `tomoscope-${name}`, width: 1100, height: 720, scale: 2 });
}

/** The export figure of a plot, for tests and other formats. */
export function exportFigureOf(div) {
  const card = div.closest(".card");
  return exportFigure(div, { title: cardTitle(card), subtitle: systemTagText(app.current), selected: selectedSpec(div) });
}

/** A card's title: its heading, or the whole title where the heading reads on into a selector. */
function cardTitle(card) {
  return card.dataset.title ?? card.querySelector("h2")?.textContent ?? "";
}

// -- wiring -----------------------------------------------------------------------------------------

function fillOverlaySelect() {
  const sel = $("#overlay-select");
  const none = document.createElement("option");
  none.value = "";
  none.textContent = "no comparison profile";
  sel.replaceChildren(none, ...app.current.comparisons.map((c) => {
    const o = document.createElement("option");
    o.value = c.name;
    o.textContent = `${c.name} (${c.kind})`;
    return o;
  }));
}

function fillOverlayValue() {
  const sel = $("#overlay-select");
  const v = app.state.overlay;
  if (v && ![...sel.options].some((o) => o.value === v)) {
    const o = document.createElement("option");
    o.value = v;
    o.textContent = v.replace(/^profile:/, "profile ");
    sel.append(o);
  }
  sel.value = v;
}

function bindUI() {
  $("#density-asterism").addEventListener("change", (ev) => commit({ a: Number(ev.target.value) }));
  $("#study-asterism").addEventListener("change", (ev) => commit({ a: Number(ev.target.value) }));
  $("#density-x").addEventListener("change", (ev) => commit({ x: ev.target.value }));
  $("#units").addEventListener("change", (ev) => commit({ units: ev.target.value }));
  $("#pct-a").addEventListener("change", (ev) => commit({ pa: Number(ev.target.value) }));
  $("#pct-b").addEventListener("change", (ev) => commit({ pb: Number(ev.target.value) }));
  $("#pick-asterism").addEventListener("change", (ev) => commit({ a: Number(ev.target.value) }));
  for (const s of ["#pick-error", "#pick-r0", "#pick-theta0"]) $(s).addEventListener("input", () => renderPicker());
  $("#pick-best").addEventListener("click", () => {
    const first = $("#pick-results li");
    if (first) selectProfile(first.dataset.id);
  });
  $("#overlay-select").addEventListener("change", (ev) => commit({ overlay: ev.target.value }));
  $("#overlay-median").addEventListener("change", (ev) => commit({ median: ev.target.checked }));
  $("#db-select").addEventListener("change", (ev) => {
    const d = app.databases.find((x) => x.id === ev.target.value);
    commit({ db: d?.is_default ? null : ev.target.value, profile: null, system: null, overlay: "", whatif: null, track: null });
  });
  for (const a of document.querySelectorAll(".tabs a[data-view]")) {
    a.addEventListener("click", (ev) => {
      ev.preventDefault();
      commit({ view: a.dataset.view });
    });
  }
  document.body.addEventListener("click", (ev) => {
    const btn = ev.target.closest("[data-png]");
    if (!btn) return;
    const card = btn.closest(".card");
    const div = card.querySelector(".plot");
    if (!div?.dataset.drawn) return;
    const name = btn.dataset.png === "histogram" ? `histogram-${card.dataset.asterism}arcmin` : btn.dataset.png;
    exportPng(div, name);
  });
  // A pasted or edited link, Back or Forward: the whole state is read from the address.
  window.addEventListener("popstate", fromAddress);
  window.addEventListener("hashchange", fromAddress);
  let resizeTimer = null;
  const ro = new ResizeObserver(() => {
    clearTimeout(resizeTimer);
    resizeTimer = setTimeout(() => app.current && scheduleRender(), 150);
  });
  for (const sel of ["#histograms", "#plot-density", "#plot-percentiles"]) ro.observe($(sel));
}

async function main() {
  bindUI();
  setStatus("loading plotly.js and the list of databases…", true);
  try {
    // plotly.js (a few MB to parse) loads while the table travels.
    const plotly = loadPlotly().then(() => performance.mark("tomoscope:plotly-loaded"));
    const dbs = await refreshDatabases();
    if (!dbs.length) throw new ApiError("the server has no database");
    const wanted = (app.state.db && dbs.find((d) => d.id === app.state.db)) || dbs.find((d) => d.is_default) || dbs[0];
    await Promise.all([plotly, loadBundle(systemKey(wanted.id, null), wanted.id, wanted)]);
    initWhatIf(); // its sliders, before the first render brings them to the state
    await scheduleRender();
  } catch (err) {
    showError("loading the dashboard", err);
    setStatus("could not load the data: see the message above");
  }
}

main();
