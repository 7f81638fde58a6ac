// The tomoscope dashboard. One render path: the state lives in location.hash (state.js), every
// change goes through commit() (the only writer of the hash), a pasted link (hashchange) or
// Back/Forward (popstate), and render() brings the screen to the state, the live what-if's card
// included, redrawing only the parts whose inputs changed.
// Distributions are drawn from the database's columnar table; densities, percentile shifts, the
// representative-profile search, fits and tables come from the API's analyses.

import { ApiError, request } from "./api.js";
import { addPoints, ensureBundle, loadBundle, refreshDatabases, systemKey } from "./bundles.js";
import { $, fillSelect, setStatus, showError } from "./dom.js";
import { loadPlotly, nextFrame, size } from "./draw.js";
import { STREHL_NOTE, exportFigure, fmt } from "./figure.js";
import { analysis, app, asterismIndex, part, systemTagText } from "./page.js";
import { renderPicker } from "./picker.js";
import { DENSITY_PARAMS, bindWindowPoints, densityFigure, histogramFigure, percentileFigure } from "./plots.js";
import { placeMarkers, renderProfile, renderSelectionInfo, selectedSpec } from "./selection.js";
import { formatHash, parseHash } from "./state.js";
import { BANDS } from "./stats.js";
import { drawExplain, drawStudy } from "./views.js";
import { initWhatIf, renderWhatIf } from "./whatif.js";

// the page's state, for the tests (window has no handle on a module's bindings)
export { app };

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
  if (s.profile && !t.index.has(s.profile) && t.decimated && !(bundle.asked ??= new Set()).has(s.profile)) {
    // a large database: the profile of a link may be outside the subset of points sent; its
    // point is asked of the server once, and drawn by the render after (no wait here, between
    // the state's normalisation and the address written)
    bundle.asked.add(s.profile);
    addPoints(bundle, [s.profile]).catch(() => false).then(() => scheduleRender());
  } else if (s.profile && !t.index.has(s.profile)) {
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
  renderPicker(selectProfile, scheduleRender);
  bindPlotClicks();
  const drawn = t.decimated ? ` (${t.n} of them drawn as points; statistics of all)` : "";
  setStatus(`${t.nTotal ?? t.n} profiles${drawn} · ${bundle.tag} · Θ = ${t.asterisms.map(fmt).join(", ")}′`);
  if (!document.body.dataset.ready) performance.mark("tomoscope:all-plots-drawn");
  document.body.dataset.ready = "true";
  document.body.dataset.view = s.view;
  if (s.profile) document.body.dataset.selected = s.profile;
  else delete document.body.dataset.selected;
}

function showTabs(view) {
  for (const sec of document.querySelectorAll("main > .view")) sec.hidden = sec.id !== `view-${view}`;
  for (const tab of document.querySelectorAll(".tabs a[data-view]")) {
    if (tab.dataset.view === view) tab.setAttribute("aria-current", "page");
    else tab.removeAttribute("aria-current");
  }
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
  const key = JSON.stringify([b.key, t.n, k, s.x, s.units, w, h]);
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
  const key = JSON.stringify([b.key, b.table.n, s.pa, s.pb, w, h]);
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
  const b = app.current;
  if (b?.table.decimated && !b.table.index.has(String(id))) {
    // a large database: the profile's point asked of the server, to be drawn in every plot
    try {
      await addPoints(b, [String(id)]);
    } catch (err) {
      showError("selection", err);
      return;
    }
  }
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

function renderExplain() {
  const card = $("#card-explain");
  const id = app.state.profile;
  card.hidden = false;
  drawExplain(id).catch((err) => showError(`explaining profile ${id}`, err));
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
  for (const s of ["#pick-error", "#pick-r0", "#pick-theta0"]) $(s).addEventListener("input", () => renderPicker(selectProfile, scheduleRender));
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
