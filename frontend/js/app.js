// The tomoscope dashboard: every distribution is drawn from one request (the database's columnar
// table); the selected profile, the asterisms shown and the system live in location.hash.

import { ApiError, adaptComparisons, adaptTable, request } from "./api.js";
import { runJob } from "./jobs.js";
import { setMarker } from "./marker.js";
import { COLOURS, densityFigure, fmt, histogramFigure, percentileFigure, profileFigure } from "./plots.js";
import { formatHash, parseHash } from "./state.js";
import { nearestToPercentiles, percentileRanks } from "./stats.js";
import { initViews, showView } from "./views.js";
import { initWhatIf } from "./whatif.js";

const $ = (sel) => document.querySelector(sel);

const app = {
  state: parseHash(location.hash),
  databases: [],
  baseDb: null, // the database whose profiles are shown (its own system = "as built")
  current: null, // the bundle drawn now: {key, dbId, summary, table, comparisons, pct, ...}
  bundles: new Map(), // system key -> bundle: going back to a system is instant
  profiles: new Map(), // "db/id" -> profile detail
  median: new Map(), // db -> median profile
  gl: webglAvailable(),
  firstPaintDone: false,
  selectSeq: 0,
};

// -- small UI helpers ----------------------------------------------------------------------------

/**
 * Whether plotly's WebGL traces can run here. They need WebGL and, since regl compiles its shaders
 * with `new Function`, a Content-Security-Policy that allows eval; a strict `script-src 'self'`
 * forbids it, and then the SVG traces are used (slower to draw, same pictures).
 */
function webglAvailable() {
  try {
    // eslint-disable-next-line no-new-func
    new Function("return 0");
  } catch {
    return false;
  }
  try {
    const c = document.createElement("canvas");
    return Boolean(c.getContext("webgl"));
  } catch {
    return false;
  }
}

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

function writeHash() {
  const h = formatHash(app.state);
  if (h !== location.hash && !(h === "#" && location.hash === "")) {
    history.replaceState(null, "", h === "#" ? location.pathname + location.search : h);
  }
}

const nextFrame = () => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));

function plotConfig(name) {
  return {
    responsive: true,
    displaylogo: false,
    modeBarButtonsToRemove: ["lasso2d", "select2d"],
    toImageButtonOptions: { format: "png", filename: `tomoscope-${name}`, scale: 2 },
  };
}

async function draw(div, fig, name) {
  await Plotly.react(div, fig.data, fig.layout, plotConfig(name));
  div.dataset.drawn = "true";
  div.closest(".card")?.classList.remove("loading");
}

// -- plotly.js, served by the API from the plotly wheel under a versioned URL --------------------

/** Wait for a script element to load; false if it failed. */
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

function describeSystem(sys) {
  if (!sys) return "system unknown";
  const gs = sys.lgs_altitude_m === null || sys.lgs_altitude_m === undefined
    ? `${sys.n_lgs} NGS`
    : `${sys.n_lgs} LGS at ${fmt(sys.lgs_altitude_m / 1000)} km`;
  return `${gs} · noise ${fmt(sys.noise_rad2)} rad² · D ${fmt(sys.telescope_diameter_m)} m`;
}

function systemKey(baseDb, sys) {
  return JSON.stringify([baseDb, sys ?? null]);
}

/** Define `obj[name]` as `compute()`, evaluated once on first read. */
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

/** Load (or take from the cache) the table and comparisons of one database. */
async function loadBundle(key, dbId, summary) {
  if (app.bundles.has(key)) return app.bundles.get(key);
  setStatus(`loading the table of ${summary?.name ?? dbId}…`, true);
  const enc = encodeURIComponent(dbId);
  const [rawTable, rawComparisons] = await Promise.all([
    request(`/databases/${enc}/table`),
    request(`/databases/${enc}/comparisons`).catch((err) => {
      showError(`comparison profiles of ${dbId} (plots are drawn without them)`, err);
      return [];
    }),
  ]);
  performance.mark("tomoscope:table-fetched");
  const table = adaptTable(rawTable);
  if (table.asterisms.length === 0) throw new ApiError(`database ${dbId} has no error table yet`);
  const comparisons = adaptComparisons(rawComparisons, table.asterisms);
  const bundle = {
    key,
    dbId,
    summary,
    table,
    comparisons,
    tag: describeSystem(summary?.system),
  };
  // Percentile ranks (a sort per column) are computed on first use: the histograms of the
  // first paint do not need them.
  lazy(bundle, "pct", () => table.total.map((col) => percentileRanks(col)));
  lazy(bundle, "pctR0", () => percentileRanks(table.r0_m));
  lazy(bundle, "pctTheta0", () => percentileRanks(table.theta0_arcsec));
  app.bundles.set(key, bundle);
  performance.mark("tomoscope:table-ready");
  return bundle;
}

async function refreshDatabases() {
  app.databases = await request("/databases");
  return app.databases;
}

/** Show the base database as built (system null) or recomputed for another system. */
async function showSystem(system) {
  const base = app.databases.find((d) => d.id === app.baseDb);
  const key = systemKey(app.baseDb, system);
  let bundle = app.bundles.get(key);
  if (!bundle) {
    let dbId = app.baseDb;
    let summary = base;
    if (system) {
      const overrides = {};
      if (system.n_lgs !== null && system.n_lgs !== undefined) overrides.n_lgs = system.n_lgs;
      if (system.noise_rad2 !== null && system.noise_rad2 !== undefined) overrides.noise_rad2 = system.noise_rad2;
      if (system.lgs_altitude_m !== undefined) overrides.lgs_altitude_m = system.lgs_altitude_m;
      const body = { database: app.baseDb, system: overrides };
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
    bundle = await loadBundle(key, dbId, summary);
  }
  app.current = bundle;
  app.state.system = system;
  document.body.dataset.systemKey = key;
  document.body.dataset.database = bundle.dbId;
  await drawAll();
  renderHistory();
  fillSystemForm(bundle);
  setStatus(`${bundle.table.n} profiles · ${bundle.tag} · Θ = ${bundle.table.asterisms.map(fmt).join(", ")}′`);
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

// -- drawing ---------------------------------------------------------------------------------------

function asterismIndex(t, value, fallback) {
  if (value !== null && value !== undefined) {
    const i = t.asterisms.findIndex((a) => Math.abs(a - value) < 1e-9);
    if (i >= 0) return i;
  }
  return fallback;
}

function fillAsterismSelect(sel, t, k) {
  sel.replaceChildren(...t.asterisms.map((a, i) => {
    const o = document.createElement("option");
    o.value = String(a);
    o.textContent = `${fmt(a)}′`;
    o.selected = i === k;
    return o;
  }));
}

function systemTagText(b) {
  return `${b.tag} · database ${b.summary?.name ?? b.dbId}`;
}

async function drawAll() {
  const b = app.current;
  const t = b.table;
  // Histograms, one card per asterism.
  const holder = $("#histograms");
  const cards = [];
  t.asterisms.forEach((a, k) => {
    let card = holder.children[k];
    if (!card) {
      card = $("#tpl-hist").content.firstElementChild.cloneNode(true);
      holder.append(card);
    }
    card.dataset.asterism = String(a);
    card.querySelector("h2").textContent = `Error distribution, Θ = ${fmt(a)}′`;
    card.querySelector(".system-tag").textContent = systemTagText(b);
    cards.push(card);
  });
  while (holder.children.length > t.asterisms.length) holder.lastElementChild.remove();
  const mid = Math.floor((t.asterisms.length - 1) / 2);
  const kd = asterismIndex(t, app.state.a, mid);
  const ka = asterismIndex(t, app.state.pa, 0);
  const kb = asterismIndex(t, app.state.pb, t.asterisms.length - 1);
  app.state.a = t.asterisms[kd];
  app.state.pa = t.asterisms[ka];
  app.state.pb = t.asterisms[kb];
  fillAsterismSelect($("#density-asterism"), t, kd);
  fillAsterismSelect($("#pick-asterism"), t, kd);
  fillAsterismSelect($("#pct-a"), t, ka);
  fillAsterismSelect($("#pct-b"), t, kb);
  for (const el of document.querySelectorAll(".card .system-tag")) el.textContent = systemTagText(b);

  await Promise.all(cards.map((card, k) => {
    const div = card.querySelector(".plot");
    div.dataset.kind = "histogram";
    div.dataset.asterismIndex = String(k);
    return draw(div, histogramFigure(t, k, b.comparisons, b.tag, div.clientWidth || 400), `histogram-${fmt(t.asterisms[k])}arcmin`);
  }));
  performance.mark("tomoscope:histograms-drawn");
  writeHash();
  if (!app.firstPaintDone) {
    // First meaningful paint: the error distribution of every asterism is on the screen.
    await nextFrame();
    app.firstPaintDone = true;
    performance.mark("tomoscope:first-meaningful-paint");
  }
  updatePicker();
  // The two 10 000-point plots take longest; draw them after the histograms have been painted.
  await drawDensity();
  await drawPercentiles();
  bindPlotClicks();
  if (app.state.profile) await selectProfile(app.state.profile, { quiet: true });
  else placeMarkers(null);
  performance.mark("tomoscope:all-plots-drawn");
  document.body.dataset.ready = "true";
}

function drawDensity() {
  const b = app.current;
  const k = asterismIndex(b.table, app.state.a, 0);
  const div = $("#plot-density");
  div.dataset.kind = "density";
  return draw(div, densityFigure(b.table, k, b.comparisons, b.tag, app.gl), `error-vs-r0-${fmt(b.table.asterisms[k])}arcmin`);
}

function drawPercentiles() {
  const b = app.current;
  const ka = asterismIndex(b.table, app.state.pa, 0);
  const kb = asterismIndex(b.table, app.state.pb, b.table.asterisms.length - 1);
  const div = $("#plot-percentiles");
  div.dataset.kind = "percentiles";
  return draw(div, percentileFigure(b.table, b.pct, ka, kb, b.tag, app.gl), "percentile-vs-percentile");
}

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
  if (kind === "histogram" && pt.curveNumber === 0) row = pt.customdata;
  else if ((kind === "density" || kind === "percentiles") && pt.curveNumber === 0) row = pt.pointNumber;
  else if (kind === "percentiles" && pt.customdata !== undefined) row = pt.customdata;
  else if (kind === "density" && pt.curveNumber >= 3 && pt.text) {
    // a comparison profile: overlay it on the profile plot rather than select it
    app.state.overlay = pt.text;
    $("#overlay-select").value = pt.text;
    writeHash();
    drawProfile();
    return;
  }
  if (row === null || row === undefined || row < 0 || row >= t.n) return;
  selectProfile(t.ids[row]);
}

// -- selection --------------------------------------------------------------------------------------

/** Select a profile everywhere: rings and lines on every plot, the profile plot, the URL. */
export async function selectProfile(id, { quiet = false } = {}) {
  const seq = ++app.selectSeq;
  performance.mark("tomoscope:select-start");
  const b = app.current;
  const row = b.table.index.get(String(id));
  if (row === undefined) {
    if (!quiet || app.state.profile === id) {
      showError("selection", new ApiError(`profile ${id} is not in database ${b.dbId}`));
    }
    app.state.profile = null;
    writeHash();
    return;
  }
  app.state.profile = String(id);
  writeHash();
  placeMarkers(row);
  const updates = [];
  renderSelectionInfo(row);
  updates.push(drawProfile());
  await Promise.all(updates);
  if (seq !== app.selectSeq) return; // a newer selection took over
  await nextFrame();
  performance.mark("tomoscope:select-end");
  performance.measure("tomoscope:selection", "tomoscope:select-start", "tomoscope:select-end");
  document.body.dataset.selected = String(id);
  for (const li of document.querySelectorAll("#pick-results li")) li.classList.toggle("current", li.dataset.id === String(id));
}

/** The selection marker on every distribution plot, for table row `row` (null: none). */
function placeMarkers(row) {
  const b = app.current;
  const t = b.table;
  const id = row === null ? "" : t.ids[row];
  for (const div of document.querySelectorAll("#histograms .plot[data-drawn]")) {
    const k = Number(div.dataset.asterismIndex);
    setMarker(div, row === null ? null : { kind: "line", x: t.total[k][row], label: id });
  }
  const density = $("#plot-density");
  if (density.dataset.drawn) {
    const kd = asterismIndex(t, app.state.a, 0);
    setMarker(density, row === null ? null : { kind: "ring", x: t.r0_m[row] * 100, y: t.total[kd][row], label: id });
  }
  const pp = $("#plot-percentiles");
  if (pp.dataset.drawn) {
    const ka = asterismIndex(t, app.state.pa, 0);
    const kb = asterismIndex(t, app.state.pb, t.asterisms.length - 1);
    setMarker(pp, row === null ? null : { kind: "ring", x: b.pct[ka][row], y: b.pct[kb][row], label: id });
  }
}

async function profileDetail(dbId, id) {
  const key = `${dbId}/${id}`;
  if (!app.profiles.has(key)) {
    app.profiles.set(key, request(`/databases/${encodeURIComponent(dbId)}/profiles/${encodeURIComponent(id)}`));
  }
  try {
    return await app.profiles.get(key);
  } catch (err) {
    app.profiles.delete(key);
    throw err;
  }
}

async function medianProfile(dbId) {
  if (!app.median.has(dbId)) app.median.set(dbId, request(`/databases/${encodeURIComponent(dbId)}/median-profile`));
  try {
    return await app.median.get(dbId);
  } catch (err) {
    app.median.delete(dbId);
    throw err;
  }
}

async function drawProfile() {
  const b = app.current;
  const id = app.state.profile;
  const div = $("#plot-profile");
  div.dataset.kind = "profile";
  const traces = [];
  let title = "Select a profile in any plot";
  if (id) {
    try {
      const p = await profileDetail(b.dbId, id);
      if (app.state.profile !== id) return; // superseded while loading
      traces.push({ label: `profile ${id}`, heights_m: p.heights_m, cn2dh: p.cn2dh, colour: COLOURS.selected, width: 2.5 });
      title = `Profile ${id}${p.time ? " · " + p.time : ""}`;
    } catch (err) {
      showError(`profile ${id}`, err);
    }
  }
  const overlay = b.comparisons.find((c) => c.name === app.state.overlay);
  if (overlay) traces.push({ label: overlay.name, heights_m: overlay.heights_m, cn2dh: overlay.cn2dh, colour: COLOURS[overlay.kind] ?? COLOURS.other, dash: "dot", markerSize: 6 });
  if (app.state.median) {
    try {
      const m = await medianProfile(b.dbId);
      traces.push({ label: "database median profile", heights_m: m.heights_m, cn2dh: m.cn2dh, colour: COLOURS.median, dash: "dash", width: 1.5 });
    } catch (err) {
      showError("median profile", err);
    }
  }
  await draw(div, profileFigure(traces, title), id ? `profile-${id}` : "profile");
}

function renderSelectionInfo(row) {
  const b = app.current;
  const t = b.table;
  const id = t.ids[row];
  $("#selection-empty").hidden = true;
  $("#selection-body").hidden = false;
  $("#sel-id").textContent = id;
  $("#sel-when").textContent = [t.night[row] && `night ${t.night[row]}`, t.time[row]].filter(Boolean).join(" · ");
  const params = [
    ["r0 (500 nm)", `${(t.r0_m[row] * 100).toFixed(1)} cm`, b.pctR0[row]],
    ["θ0", `${t.theta0_arcsec[row].toFixed(2)}″`, b.pctTheta0[row]],
    ["h̄", `${(t.heff_m[row] / 1000).toFixed(2)} km`, null],
    ["ground fraction (<1 km)", `${(100 * t.gl_fraction[row]).toFixed(0)} %`, null],
  ];
  const tbody = $("#sel-params");
  tbody.replaceChildren(...params.map(([name, value, pct]) => row3(name, value, pct === null ? "" : `${pct.toFixed(0)} %`)));
  const errs = $("#sel-errors");
  errs.replaceChildren(...t.asterisms.map((a, k) => {
    const tr = document.createElement("tr");
    const cells = [
      `${fmt(a)}′`,
      `${t.total[k][row].toFixed(0)}`,
      t.tomography ? `${t.tomography[k][row].toFixed(0)}` : "",
      t.noise ? `${t.noise[k][row].toFixed(0)}` : "",
      `${b.pct[k][row].toFixed(1)} %`,
    ];
    for (const c of cells) {
      const td = document.createElement("td");
      td.textContent = c;
      tr.append(td);
    }
    return tr;
  }));
  for (const a of document.querySelectorAll("#sel-downloads a")) {
    a.href = `/api/v1/databases/${encodeURIComponent(b.dbId)}/profiles/${encodeURIComponent(id)}/download?format=${a.dataset.format}`;
  }
}

function row3(a, b, c) {
  const tr = document.createElement("tr");
  for (const v of [a, b, c]) {
    const td = document.createElement("td");
    td.textContent = v;
    tr.append(td);
  }
  return tr;
}

// -- representative-profile picker ----------------------------------------------------------------

function updatePicker() {
  const b = app.current;
  if (!b) return;
  const t = b.table;
  const k = asterismIndex(t, Number($("#pick-asterism").value), 0);
  const targets = ["#pick-error", "#pick-r0", "#pick-theta0"].map((s) => Number($(s).value));
  for (const s of ["error", "r0", "theta0"]) $(`#pick-${s}-value`).textContent = `${$(`#pick-${s}`).value} %`;
  const best = nearestToPercentiles([b.pct[k], b.pctR0, b.pctTheta0], targets, undefined, 5);
  const list = $("#pick-results");
  list.replaceChildren(...best.map(({ row, distance }) => {
    const li = document.createElement("li");
    li.dataset.id = t.ids[row];
    li.classList.toggle("current", t.ids[row] === app.state.profile);
    const btn = document.createElement("button");
    btn.type = "button";
    btn.textContent = t.ids[row];
    btn.addEventListener("click", () => selectProfile(t.ids[row]));
    const info = document.createElement("span");
    info.textContent = ` error ${b.pct[k][row].toFixed(0)} %, r0 ${b.pctR0[row].toFixed(0)} %, θ0 ${b.pctTheta0[row].toFixed(0)} % (off by ${distance.toFixed(1)})`;
    li.append(btn, info);
    return li;
  }));
  list.dataset.asterism = String(t.asterisms[k]);
}

// -- the "another system" form ----------------------------------------------------------------------

function fillSystemForm(bundle) {
  const sys = bundle.summary?.system;
  $("#sys-shown").textContent = `${bundle.tag} · Θ = ${bundle.table.asterisms.map(fmt).join(", ")}′ · database ${bundle.summary?.name ?? bundle.dbId}`;
  if (!sys) return;
}

async function switchSystem(sys) {
  try {
    await showSystem(sys);
  } catch (err) {
    showError("another system", err);
    setStatus("the new system could not be computed; the plots still show the previous one");
  }
}

function renderHistory() {
  const list = $("#sys-history");
  list.replaceChildren(...[...app.bundles.values()].filter((b) => b.key.startsWith(JSON.stringify([app.baseDb]).slice(0, -1))).map((b) => {
    const li = document.createElement("li");
    const btn = document.createElement("button");
    btn.type = "button";
    const [, sys] = JSON.parse(b.key);
    btn.textContent = `${sys ? "" : "as built: "}Θ = ${b.table.asterisms.map(fmt).join(", ")}′ · ${b.tag}`;
    btn.disabled = b === app.current;
    btn.addEventListener("click", () => switchSystem(sys));
    li.append(btn);
    return li;
  }));
}

// -- wiring -----------------------------------------------------------------------------------------

function bindUI() {
  $("#density-asterism").addEventListener("change", async (ev) => {
    app.state.a = Number(ev.target.value);
    $("#pick-asterism").value = ev.target.value;
    writeHash();
    await drawDensity();
    updatePicker();
    if (app.state.profile) selectProfile(app.state.profile, { quiet: true });
  });
  for (const which of ["a", "b"]) {
    $(`#pct-${which}`).addEventListener("change", async (ev) => {
      app.state[`p${which}`] = Number(ev.target.value);
      writeHash();
      await drawPercentiles();
      if (app.state.profile) selectProfile(app.state.profile, { quiet: true });
    });
  }
  for (const s of ["#pick-asterism", "#pick-error", "#pick-r0", "#pick-theta0"]) $(s).addEventListener("input", updatePicker);
  $("#pick-best").addEventListener("click", () => {
    const first = $("#pick-results li");
    if (first) selectProfile(first.dataset.id);
  });
  $("#overlay-select").addEventListener("change", (ev) => {
    app.state.overlay = ev.target.value;
    writeHash();
    drawProfile();
  });
  $("#overlay-median").addEventListener("change", (ev) => {
    app.state.median = ev.target.checked;
    writeHash();
    drawProfile();
  });
  $("#db-select").addEventListener("change", async (ev) => {
    app.baseDb = ev.target.value;
    app.state.db = ev.target.value;
    app.state.profile = null;
    await switchSystem(null);
  });
  for (const btn of document.querySelectorAll("[data-png]")) {
    btn.addEventListener("click", () => {
      const div = btn.closest(".card").querySelector(".plot");
      if (div?.dataset.drawn) Plotly.downloadImage(div, { format: "png", filename: `tomoscope-${btn.dataset.png}`, scale: 2 });
    });
  }
  document.body.addEventListener("click", (ev) => {
    const btn = ev.target.closest("#histograms [data-png-hist]");
    if (!btn) return;
    const card = btn.closest(".card");
    Plotly.downloadImage(card.querySelector(".plot"), { format: "png", filename: `tomoscope-histogram-${card.dataset.asterism}arcmin`, scale: 2 });
  });
  window.addEventListener("hashchange", onHashChange);
}

/** A pasted or edited link: apply what changed. */
async function onHashChange() {
  const next = parseHash(location.hash);
  const sysChanged = JSON.stringify(next.system) !== JSON.stringify(app.state.system);
  const viewChanged = next.view !== app.state.view;
  Object.assign(app.state, next);
  if (viewChanged) showView(app.state.view);
  if (sysChanged) await switchSystem(next.system);
  else {
    await Promise.all([drawDensity(), drawPercentiles()]);
    if (next.profile) await selectProfile(next.profile);
  }
}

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
  sel.value = app.state.overlay;
  $("#overlay-median").checked = app.state.median;
}

async function main() {
  bindUI();
  setStatus("loading plotly.js and the list of databases…", true);
  try {
    // plotly.js (a few MB to parse) loads while the table travels.
    const plotly = loadPlotly().then(() => performance.mark("tomoscope:plotly-loaded"));
    const dbs = await refreshDatabases();
    if (!dbs.length) throw new ApiError("the server has no database");
    const wanted = app.state.db && dbs.find((d) => d.id === app.state.db);
    if (app.state.db && !wanted) showError("database", new ApiError(`no database ${app.state.db}; showing the default one`));
    const base = wanted || dbs.find((d) => d.is_default) || dbs[0];
    app.baseDb = base.id;
    app.state.db = base.is_default ? null : base.id;
    $("#db-select").replaceChildren(...dbs.filter((d) => d.has_errors !== false).map((d) => {
      const o = document.createElement("option");
      o.value = d.id;
      o.textContent = `${d.name} (${d.n_profiles} profiles)`;
      o.selected = d.id === base.id;
      return o;
    }));
    await Promise.all([plotly, loadBundle(systemKey(base.id, null), base.id, base)]);
    initViews(app, { showError, selectProfile });
    showView(app.state.view);
    // The database as built first, so that "as built" is one click away even when the link asks
    // for another system.
    const system = app.state.system;
    app.current = app.bundles.get(systemKey(base.id, null));
    fillOverlaySelect();
    initWhatIf(app, { showError, showSystem: switchSystem });
    await showSystem(null);
    if (system) await switchSystem(system);
    if (!app.state.profile) await drawProfile();
  } catch (err) {
    showError("loading the dashboard", err);
    setStatus("could not load the data: see the message above");
  }
}

window.tomoscopeDashboard = { app, selectProfile };
main();
