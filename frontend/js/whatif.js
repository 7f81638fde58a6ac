// The live what-if: sliders for the AO system (asterism diameter, noise, guide stars, LGS
// altitude, zenith angle, outer scale), in the page's state like every other view: the sliders
// write `state.whatif` (the address's `wi.*` keys, the API's field names) through commit(), and
// renderWhatIf(), called by the dashboard's render(), brings the card to that state. While a
// slider moves (one history entry per drag, replaced as it moves), the error histogram, the
// error against r0 and the selected profile's percentile come from a stratified sample of the
// database (POST …/whatif/sample, labelled as a sample with its standard error); when it is
// released, or when a link or Back/Forward brings a what-if, the whole database is computed by
// a job (cancellable, with progress and a time estimate; a newer state cancels the job under
// way) and those plots show every profile. The percentile track (`state.track`, POST
// …/whatif/track, read as server-sent events) draws a profile's percentile and error against
// the asterism diameter over the whole database, beside the database's p10, median and p90,
// point by point as the diameters are computed; closing the stream stops the server's work.

import { API, ApiError, adaptTable, request } from "./api.js";
import { commit, requestSystem } from "./app.js";
import { systemKey } from "./bundles.js";
import { showError } from "./dom.js";
import { draw } from "./draw.js";
import { app } from "./page.js";
import { runJob } from "./jobs.js";
import { COLOURS, baseLayout, fmt } from "./figure.js";
import { SYSTEM_FIELDS } from "./state.js";
import { histogram, quantile } from "./stats.js";

const $ = (sel) => document.querySelector(sel);

// One slider per field of the API's what-if request (`asterism_arcmin`, then `system.*`).
const SLIDERS = [
  { field: "asterism_arcmin", label: "asterism diameter Θ", min: 0.5, max: 6, step: 0.01, unit: "′" },
  { field: "noise_rad2", label: "WFS noise", min: 0, max: 10, step: 0.05, unit: " rad²" },
  { field: "n_lgs", label: "guide stars", min: 1, max: 12, step: 1, unit: "" },
  { field: "lgs_altitude_m", label: "LGS altitude", min: 60000, max: 150000, step: 1000, unit: " km", shown: 1e-3 },
  { field: "zenith_deg", label: "zenith angle", min: 0, max: 60, step: 1, unit: "°" },
  { field: "outer_scale_m", label: "outer scale L0", min: 5, max: 100, step: 1, unit: " m" },
];
const AS_BUILT_DEFAULTS = { zenith_deg: 0, outer_scale_m: 25, lgs_altitude_m: 90000 };

const w = {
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

const idOf = (field) => `wi-${field}`;

/** Θ as a short number: 3.2 reads 3.2, not 3.20. */
const short = (v, step) => String(Number(v.toFixed(step < 1 ? 2 : 0)));

/** The bundle of the shown database as built: the sliders' "as built" values. */
function built() {
  return app.bundles.get(systemKey(app.baseDb, null)) ?? null;
}

/** Θ and system the state asks for, the database's own values filling what it leaves out. */
function wanted() {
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

function keyOf(want) {
  return JSON.stringify([app.baseDb, want.system, want.theta]);
}

function describe(system, theta) {
  const s = system;
  const gs = s.lgs_altitude_m === null ? `${s.n_lgs} NGS` : `${s.n_lgs} LGS at ${fmt(s.lgs_altitude_m / 1000)} km`;
  const ast = theta === undefined ? "" : `, Θ = ${short(theta, 0.01)}′`;
  return `${gs}${ast}, noise ${s.noise_rad2} rad², z = ${s.zenith_deg}°, L0 = ${s.outer_scale_m} m`;
}

/** The state the sliders say (every field, so that a link reproduces it whatever is built). */
function fromSliders() {
  const system = {};
  for (const s of SLIDERS) {
    if (s.field !== "asterism_arcmin") system[s.field] = Number($(`#${idOf(s.field)}`).value);
  }
  if ($("#wi-ngs").checked) system.lgs_altitude_m = null;
  return { asterism_arcmin: Number($(`#${idOf("asterism_arcmin")}`).value), system };
}

function setOutputs() {
  for (const s of SLIDERS) {
    const v = Number($(`#${idOf(s.field)}`).value) * (s.shown ?? 1);
    $(`#${idOf(s.field)}-value`).textContent = `${short(v, s.step)}${s.unit}`;
  }
  $(`#${idOf("lgs_altitude_m")}`).disabled = $("#wi-ngs").checked;
}

/** The sliders at the state's values. */
function setSliders(want) {
  $(`#${idOf("asterism_arcmin")}`).value = String(want.theta);
  for (const f of SYSTEM_FIELDS) {
    const v = want.system[f];
    if (f === "lgs_altitude_m" && v === null) continue; // the altitude slider keeps its place
    $(`#${idOf(f)}`).value = String(v);
  }
  $("#wi-ngs").checked = want.system.lgs_altitude_m === null;
  setOutputs();
}

/** Build the controls into #whatif-controls and bind them (once, before the first render). */
export function initWhatIf() {
  const host = $("#whatif-controls");
  host.replaceChildren();
  for (const s of SLIDERS) {
    const label = document.createElement("label");
    label.className = "wi-slider";
    label.innerHTML = `<span>${s.label} <output id="${idOf(s.field)}-value"></output></span>`;
    const input = document.createElement("input");
    Object.assign(input, { type: "range", id: idOf(s.field), min: s.min, max: s.max, step: s.step });
    input.dataset.field = s.field;
    input.addEventListener("input", onMove);
    input.addEventListener("change", onRelease);
    label.append(input);
    host.append(label);
  }
  const ngs = document.createElement("label");
  ngs.className = "check";
  ngs.innerHTML = '<input id="wi-ngs" type="checkbox"> natural guide stars';
  host.append(ngs);
  $("#wi-ngs").addEventListener("change", onRelease);
  const row = document.createElement("div");
  row.className = "row";
  row.innerHTML = '<button id="wi-cancel" type="button" hidden>Cancel</button>'
    + '<button id="wi-apply" type="button" disabled title="redraw every plot of the dashboard for this system">Show in every plot</button>'
    + '<button id="wi-reset" type="button" title="no what-if: the sliders back at the database\'s own system">As built</button>'
    + '<button id="wi-track" type="button" title="the selected profile\'s percentile over the whole database against the asterism diameter, 0.5′-6′">Percentile track</button>';
  host.append(row);
  const prog = document.createElement("div");
  prog.id = "wi-progress";
  prog.hidden = true;
  prog.innerHTML = '<progress max="1" value="0"></progress> <span></span>';
  host.append(prog);
  const note = document.createElement("p");
  note.id = "wi-note";
  note.className = "hint";
  note.setAttribute("aria-live", "polite");
  host.append(note);
  $("#wi-cancel").addEventListener("click", cancelWhole);
  $("#wi-apply").addEventListener("click", applyToDashboard);
  $("#wi-reset").addEventListener("click", () => commit({ whatif: null, system: null }));
  $("#wi-track").addEventListener("click", askTrack);
  $("#wi-track-cancel").addEventListener("click", cancelTrack);
  w.ready = true;
  // after the dashboard's own plots, while the page is idle
  const idle = window.requestIdleCallback || ((fn) => setTimeout(fn, 200));
  idle(() => prewarm(), { timeout: 2000 });
}

function onMove() {
  w.moving = true;
  setOutputs();
  document.body.dataset.whatifMoved = String(performance.now());
  commit({ whatif: fromSliders() }, { history: "transient" });
}

function onRelease() {
  w.moving = false;
  w.cancelled = null; // a release asks again, even for a computation cancelled before
  setOutputs();
  commit({ whatif: fromSliders() });
}

// -- the render path's part: the card brought to the state --------------------------------------

/** Bring the sliders, the what-if plots and the percentile track to `app.state`. */
export function renderWhatIf() {
  if (!w.ready) return;
  const want = wanted();
  if (!want) return;
  if (!w.moving) setSliders(want);
  if (app.state.profile !== w.profile) {
    w.profile = app.state.profile;
    selectionChanged();
  }
  const wi = app.state.whatif;
  const card = $("#whatif-card");
  if (!wi) {
    if (w.job) stopJob("superseded");
    w.shown = null;
    w.drawn = null;
    $("#wi-plots").hidden = true;
  } else {
    const key = keyOf(want);
    if (w.moving) {
      requestSample();
    } else if (w.exact?.key === key) {
      if (w.shown?.key !== key || w.shown.kind !== "database") showExact(w.exact);
    } else if (w.job?.key !== key && w.cancelled !== key) {
      if (w.job) stopJob("superseded");
      if (w.shown?.key !== key) requestSample(); // an answer at once (a link, Back): then the whole
      runWhole(want, key);
    }
  }
  $("#wi-apply").disabled = !(wi && w.exact && w.exact.key === keyOf(want));
  renderTrack(want);
  const show = Boolean(wi || app.state.track);
  if (card.classList.contains("wi-prewarm")) card.dataset.wanted = String(show);
  else card.hidden = !show;
  $("#whatif-label").hidden = !wi;
  $("#whatif-status").hidden = !wi;
  paint();
}

const visible = () => app.state.view === "distributions";

/** Draw what the state asks for, if the card is in view (a hidden plot would be drawn 0 px wide). */
function paint() {
  if (!visible()) return;
  if (w.shown && w.drawn !== w.shown) drawWhatIf(w.shown);
  const t = w.track?.result;
  if (t && w.trackDrawn !== w.track) drawTrack(w.track);
}

// -- while dragging: the sample ---------------------------------------------------------------------

function requestSample() {
  if (w.inflight) {
    w.pending = true;
    return;
  }
  sendSample();
}

async function sendSample() {
  const want = wanted();
  if (!want || !app.state.whatif) return;
  const key = keyOf(want);
  const seq = ++w.sampleSeq;
  w.inflight = true;
  w.pending = false;
  const sentAt = performance.now();
  try {
    const body = { system: want.system, asterism_arcmin: want.theta };
    if (app.state.profile) body.profile = app.state.profile;
    const s = await request(`/databases/${encodeURIComponent(app.baseDb)}/whatif/sample`, { json: body });
    // drawn unless the state has left it, or an exact answer for these same sliders is shown
    const now = wanted();
    if (app.state.whatif && now && keyOf(now) === key && !(w.shown?.kind === "database" && w.shown.key === key)) {
      showSample(s, want, key, sentAt, seq);
    }
  } catch (err) {
    showError("what-if sample", err);
  } finally {
    w.inflight = false;
    if (w.pending) sendSample();
  }
}

function showSample(s, want, key, sentAt, seq) {
  const sel = s.selected;
  const label = s.n_sample >= s.n_database
    ? `all ${s.n_database} profiles (the sample is the whole database)`
    : `stratified sample of ${s.n_sample} of ${s.n_database} profiles (an estimate)`;
  const summary = sel
    ? `${sel.id}: ${sel.total_nm.toFixed(1)} nm, percentile ≈ ${sel.percentile.toFixed(1)} ± ${sel.percentile_se.toFixed(1)} (sample)`
    : "select a profile to see its percentile";
  w.shown = {
    kind: "sample",
    key,
    want,
    errors: s.total_nm,
    r0: s.r0_m,
    ids: s.ids,
    label,
    median: `median ≈ ${s.median_nm.toFixed(1)} ± ${s.median_se_nm.toFixed(1)} nm (sample)`,
    selected: sel ? { id: sel.id, nm: sel.total_nm, r0: selectedR0(sel.id) } : null,
    summary,
  };
  paint();
  const el = $("#whatif-card");
  el.dataset.sampleSeq = String(seq);
  el.dataset.sampleMs = (performance.now() - sentAt).toFixed(0);
  document.body.dataset.whatifSampleAt = String(performance.now());
}

function selectedR0(id) {
  const t = built()?.table;
  const i = t?.index.get(id);
  return i === undefined ? NaN : t.r0_m[i];
}

// -- released: the whole database ---------------------------------------------------------------------

function stopJob(reason) {
  if (!w.job) return;
  w.job.reason = reason;
  w.job.controller.abort();
  w.job = null;
  $("#wi-cancel").hidden = true;
  hideProgress();
}

function cancelWhole() {
  if (!w.job) return;
  w.cancelled = w.job.key;
  stopJob("cancelled");
}

async function runWhole(want, key) {
  const controller = new AbortController();
  const job = { controller, key, id: null, started: performance.now(), reason: null };
  w.job = job;
  $("#wi-cancel").hidden = false;
  $("#wi-note").textContent = "";
  showProgress(0, "queued", null);
  try {
    const dbId = await runJob(
      { database: app.baseDb, system: want.system, asterisms_arcmin: [want.theta] },
      (fraction, status, eta) => { if (w.job === job) showProgress(fraction, status, eta); },
      { signal: controller.signal, onStart: (j) => { job.id = j.id; } },
    );
    const raw = await request(`/databases/${encodeURIComponent(dbId)}/table`);
    if (w.job !== job) return; // superseded while the table travelled
    w.exact = { key, table: adaptTable(raw), dbId, want };
    showExact(w.exact);
    $("#wi-apply").disabled = false;
    $("#whatif-card").dataset.exactMs = (performance.now() - job.started).toFixed(0);
    document.body.dataset.whatifExactAt = String(performance.now());
  } catch (err) {
    if (err?.name === "AbortError") {
      if (job.reason === "cancelled") $("#wi-note").textContent = "whole-database computation cancelled; the plots show the last answer";
    } else {
      showError("what-if over the whole database", err);
    }
  } finally {
    if (w.job === job) {
      w.job = null;
      $("#wi-cancel").hidden = true;
      hideProgress();
    }
  }
}

function showExact(ex) {
  const t = ex.table;
  const errors = t.total[0];
  const sel = app.state.profile;
  const i = sel ? t.index.get(sel) : undefined;
  let summary = "select a profile to see its percentile";
  let selected = null;
  if (i !== undefined) {
    const v = errors[i];
    let below = 0;
    let equal = 0;
    for (const e of errors) {
      if (e < v) below += 1;
      else if (e === v) equal += 1;
    }
    const pct = (100 * (below + 0.5 * equal)) / errors.length;
    summary = `${sel}: ${v.toFixed(1)} nm, percentile ${pct.toFixed(1)} (whole database)`;
    selected = { id: sel, nm: v, r0: t.r0_m[i] };
  }
  w.shown = {
    kind: "database",
    key: ex.key,
    want: ex.want,
    errors,
    r0: t.r0_m,
    ids: t.ids,
    label: `whole database, ${t.n} profiles (computed)`,
    median: `median ${quantile(errors, 0.5).toFixed(1)} nm`,
    selected,
    summary,
    profile: sel,
  };
  paint();
}

function showProgress(fraction, status, eta) {
  const wrap = $("#wi-progress");
  wrap.hidden = false;
  const bar = wrap.querySelector("progress");
  bar.value = Math.max(0, Math.min(1, fraction));
  const left = eta === null || eta === undefined ? "" : ` · about ${eta < 1 ? "<1" : eta.toFixed(0)} s left`;
  wrap.querySelector("span").textContent = `whole database: ${status} ${(100 * bar.value).toFixed(0)} %${left}`;
}

function hideProgress() {
  $("#wi-progress").hidden = true;
}

function applyToDashboard() {
  const ex = w.exact;
  if (!ex) return;
  requestSystem({ asterisms_arcmin: [ex.want.theta], ...ex.want.system });
}

// -- drawing ------------------------------------------------------------------------------------------

/** Layout of the card's two plots (drawn ahead in prewarm, then by drawWhatIf). */
function cardLayout(title, x, y) {
  return {
    ...baseLayout(title),
    xaxis: { title: { text: x }, automargin: true },
    yaxis: { title: { text: y }, automargin: true },
    margin: { l: 60, r: 20, t: 40, b: 70 },
    legend: { orientation: "h", x: 0, y: -0.25, font: { size: 11 } },
    showlegend: true,
  };
}

function histLayout(title) {
  return cardLayout(title, "total tomographic error (nm)", "fraction of profiles");
}

/** The r0 plot: its points may be WebGL, stacked under the SVG (the page's `.gl-under`), so its
 * backgrounds are transparent and the selected profile's × (an SVG trace) lies above them. */
function densityLayout(title) {
  const layout = cardLayout(title, "r0 at 500 nm (cm)", "total tomographic error (nm)");
  return app.gl ? { ...layout, paper_bgcolor: "rgba(0,0,0,0)", plot_bgcolor: "rgba(0,0,0,0)" } : layout;
}

/** The what-if's two plots drawn once out of sight, with a few made-up points, before the first
 * move: a plot's first drawing with a legend, axis titles and its traces costs ~200 ms more
 * than an update. The card is then hidden again until the first what-if. */
async function prewarm() {
  if (w.shown) return;
  const card = $("#whatif-card");
  const plots = $("#wi-plots");
  card.dataset.wanted = String(!card.hidden);
  card.classList.add("wi-prewarm");
  card.style.width = `${$("#histograms").clientWidth || 1000}px`;
  card.hidden = false;
  const plotsHidden = plots.hidden;
  plots.hidden = false;
  try {
    await draw($("#wi-plot-hist"), { data: [
      { type: "bar", x: [100, 120, 140], y: [0.2, 0.5, 0.2], name: "profiles" },
      { type: "scatter", mode: "lines", x: [120, 120], y: [0, 0.5], name: "selected" },
    ], layout: histLayout("Error distribution") });
    if (!w.shown) {
      await draw($("#wi-plot-density"), { data: [
        { type: app.gl ? "scattergl" : "scatter", mode: "markers", x: [10, 15, 20], y: [100, 130, 160], name: "profiles" },
        { type: "scatter", mode: "markers", x: [15], y: [130], name: "selected" },
      ], layout: densityLayout("Error against r0"), meta: { gl: app.gl } });
    }
  } catch (err) {
    console.warn("what-if plots not drawn ahead:", err);
  } finally {
    card.classList.remove("wi-prewarm");
    card.style.width = "";
    card.hidden = card.dataset.wanted !== "true";
    plots.hidden = plotsHidden;
    w.drawn = null; // the made-up points: what the state asks for is drawn over them
    paint();
  }
}

function drawWhatIf(d) {
  w.drawn = d;
  const card = $("#whatif-card");
  card.dataset.kind = d.kind;
  $("#whatif-label").textContent = `${d.label} · ${describe(d.want.system, d.want.theta)}`;
  $("#whatif-label").className = d.kind === "sample" ? "wi-label sample" : "wi-label exact";
  $("#whatif-status").textContent = `${d.summary} · ${d.median}`;
  const finite = d.errors.filter(Number.isFinite);
  const h = histogram(finite, d.kind === "sample" ? 24 : 60);
  const sampleNote = d.kind === "sample" ? " (sample)" : "";
  const theta = `Θ = ${short(d.want.theta, 0.01)}′`;
  const hist = {
    data: [{
      type: "bar", x: Array.from(h.centres), y: Array.from(h.counts, (n) => n / finite.length),
      width: h.edges.length > 1 ? h.edges[1] - h.edges[0] : undefined, name: `profiles${sampleNote}`, marker: { color: d.kind === "sample" ? "#9bb7d4" : COLOURS.points },
      hovertemplate: "%{x:.0f} nm: %{y:.3f}<extra></extra>",
    }],
    layout: histLayout(`Error distribution${sampleNote}, ${theta}`),
  };
  // One trace type for the sample and the whole database: a switch between SVG and WebGL
  // rebuilds the plot (~350 ms in Chromium without a GPU).
  const dens = {
    data: [{
      type: app.gl ? "scattergl" : "scatter", mode: "markers",
      x: Array.from(d.r0, (r) => r * 100), y: Array.from(d.errors), customdata: d.ids, name: `profiles${sampleNote}`,
      marker: { size: d.kind === "sample" ? 5 : 3, color: COLOURS.points, opacity: d.kind === "sample" ? 0.8 : 0.35 },
      hovertemplate: "%{customdata}: r0 %{x:.1f} cm, %{y:.0f} nm<extra></extra>",
    }],
    layout: densityLayout(`Error against r0${sampleNote}, ${theta}`),
    meta: { gl: app.gl, kind: "whatif" },
  };
  if (d.selected) {
    const top = Math.max(...hist.data[0].y, 0) * 1.05;
    hist.data.push({ type: "scatter", mode: "lines", x: [d.selected.nm, d.selected.nm], y: [0, top],
      name: `selected ${d.selected.id}`, line: { color: COLOURS.selected, width: 2 } });
    if (Number.isFinite(d.selected.r0)) {
      // an SVG trace after the points: above them (the WebGL canvas is stacked under the SVG)
      dens.data.push({ type: "scatter", mode: "markers", x: [d.selected.r0 * 100], y: [d.selected.nm],
        name: `selected ${d.selected.id}`, customdata: [d.selected.id],
        marker: { size: 13, symbol: "x", color: COLOURS.selected, line: { color: "#fff", width: 1 } },
        hovertemplate: "%{customdata}: r0 %{x:.1f} cm, %{y:.0f} nm<extra></extra>" });
    }
  }
  $("#wi-plots").hidden = false;
  for (const id of ["wi-plot-hist", "wi-plot-density"]) $(`#${id}`).dataset.kind = "whatif";
  draw($("#wi-plot-hist"), hist).catch((err) => showError("what-if histogram", err));
  draw($("#wi-plot-density"), dens).catch((err) => showError("what-if against r0", err));
  card.classList.remove("loading");
}

/** Another selection: the exact answer names the new profile; the sample is asked anew. */
function selectionChanged() {
  if (w.shown?.kind === "database" && w.exact?.key === w.shown.key) showExact(w.exact);
  else if (w.shown?.kind === "sample" && app.state.whatif && !w.moving) requestSample();
}

// -- the percentile track ---------------------------------------------------------------------------

function askTrack() {
  const id = app.state.profile;
  if (!id) {
    $("#wi-note").textContent = "select a profile first: the track is that of the selected profile";
    return;
  }
  w.trackCancelled = null;
  commit({ track: id });
}

function trackKey(want) {
  return JSON.stringify([app.baseDb, app.state.track, want.system]);
}

function renderTrack(want) {
  const id = app.state.track;
  const section = $("#wi-track-section");
  if (!id) {
    if (w.track && !w.track.result) abortTrack();
    section.hidden = true;
    return;
  }
  section.hidden = false;
  if (w.moving) return; // the system is on the move: the track follows when it is released
  const key = trackKey(want);
  if (w.track?.key === key || w.trackCancelled === key) return;
  if (w.track && !w.track.result) abortTrack();
  startTrack(id, want, key);
}

function abortTrack() {
  const tr = w.track;
  if (!tr) return;
  tr.controller.abort();
  clearInterval(tr.timer);
  $("#wi-track-progress").hidden = true;
  $("#wi-track-cancel").hidden = true;
}

function cancelTrack() {
  const tr = w.track;
  if (!tr || tr.result) return;
  w.trackCancelled = tr.key;
  abortTrack();
  w.track = null;
  $("#wi-track-note").textContent = "";
  $("#wi-note").textContent = `percentile track of ${tr.id} cancelled`;
  // no track in the state any more (a reload does not start it again); no history entry
  commit({ track: null }, { history: "replace" });
}

async function startTrack(id, want, key) {
  const controller = new AbortController();
  const n = built()?.table.n ?? 0;
  const tr = { key, id, want, controller, started: performance.now(), result: null, timer: null, points: [], total: 12 };
  w.track = tr;
  $("#wi-track-title").textContent = `Percentile track of ${id} · ${describe(want.system)}`;
  const prog = $("#wi-track-progress");
  prog.hidden = false;
  $("#wi-track-cancel").hidden = false;
  const tick = () => {
    const s = (performance.now() - tr.started) / 1000;
    const got = tr.points.filter(Boolean).length;
    prog.querySelector("span").textContent = `computing ${n} profiles × ${tr.total} diameters over the whole database: ${got} of ${tr.total} diameters done… ${s.toFixed(0)} s`;
  };
  tick();
  tr.timer = setInterval(tick, 1000);
  $("#wi-track-note").textContent = "";
  const div = $("#wi-plot-track");
  if (w.trackDrawn?.key !== key) {
    div.hidden = true; // no empty plot, nor another's track, while it is computed
    delete div.dataset.drawn;
  }
  delete div.dataset.points;
  div.closest(".card").dataset.track = "computing";
  const onPoint = (pt) => {
    if (w.track !== tr) return;
    tr.points[pt.index] = pt;
    tick();
    if (tr.drawPending) return;
    tr.drawPending = true; // the points of one group come together: one drawing per frame
    requestAnimationFrame(() => {
      tr.drawPending = false;
      if (w.track === tr && !tr.result) drawTrack(tr, partialTrack(tr));
    });
  };
  try {
    const path = `/databases/${encodeURIComponent(app.baseDb)}/whatif/track`;
    const t = await streamTrack(path, { profile: id, system: want.system }, controller.signal, onPoint);
    if (w.track !== tr) return;
    tr.result = t;
    tr.seconds = (performance.now() - tr.started) / 1000;
    paint();
  } catch (err) {
    if (w.track === tr && !controller.signal.aborted) {
      w.track = { ...tr, result: null, failed: true };
      showError("percentile track", err);
    }
  } finally {
    clearInterval(tr.timer);
    if (w.track === tr || w.track?.failed) {
      prog.hidden = true;
      $("#wi-track-cancel").hidden = true;
      div.closest(".card").dataset.track = tr.result ? "drawn" : "none";
    }
  }
}

/**
 * POST the track asking for its server-sent events: `onPoint(point)` for each diameter as it
 * is computed, the whole answer returned at the end. Aborting `signal` closes the stream,
 * and the server stops the work at the engine's next chunk.
 */
async function streamTrack(path, body, signal, onPoint) {
  let resp;
  try {
    resp = await fetch(API + path, {
      method: "POST", signal, body: JSON.stringify(body),
      headers: { Accept: "text/event-stream", "Content-Type": "application/json" },
    });
  } catch (err) {
    if (signal.aborted) throw err;
    throw new ApiError(`cannot reach the server for ${path} (${err.message})`);
  }
  if (!resp.ok) {
    let reason = resp.statusText || "no reason given";
    try {
      const b = await resp.json();
      reason = typeof b.detail === "string" ? b.detail : (b.detail ?? []).map((d) => d.msg ?? JSON.stringify(d)).join("; ") || reason;
    } catch { /* no JSON body: the status text */ }
    throw new ApiError(`${path}: HTTP ${resp.status}: ${reason}`, resp.status, resp.headers.get("Retry-After"));
  }
  if (!(resp.headers.get("Content-Type") || "").includes("text/event-stream")) return resp.json();
  const reader = resp.body.pipeThrough(new TextDecoderStream()).getReader();
  let buf = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    buf += value.replace(/\r\n?/g, "\n");
    let cut;
    while ((cut = buf.indexOf("\n\n")) >= 0) {
      const block = buf.slice(0, cut);
      buf = buf.slice(cut + 2);
      let name = "message";
      const data = [];
      for (const line of block.split("\n")) {
        if (line.startsWith("event:")) name = line.slice(6).trim();
        else if (line.startsWith("data:")) data.push(line.slice(5).trimStart());
      }
      if (!data.length) continue; // a keep-alive comment
      const msg = JSON.parse(data.join("\n"));
      if (name === "point") onPoint(msg);
      else if (name === "result") {
        reader.cancel().catch(() => {});
        return msg;
      } else if (name === "error") {
        throw new ApiError(`${path}: HTTP ${msg.status}: ${msg.detail}`, msg.status, msg.retry_after ?? null);
      }
    }
  }
  throw new ApiError(`${path}: the stream ended before the track's answer`);
}

/** The track so far: the diameters computed, in ascending order, as the answer holds them. */
function partialTrack(tr) {
  const pts = tr.points.filter(Boolean).sort((a, b) => a.diameter_arcmin - b.diameter_arcmin);
  const col = (f) => pts.map((p) => p[f]);
  return {
    partial: true, profile: tr.id, n_database: built()?.table.n ?? 0,
    diameters_arcmin: col("diameter_arcmin"), total_nm: col("total_nm"), percentile: col("percentile"),
    database_p10_nm: col("database_p10_nm"), database_median_nm: col("database_median_nm"),
    database_p90_nm: col("database_p90_nm"),
  };
}

function drawTrack(tr, t = tr.result) {
  if (!t.partial) w.trackDrawn = tr;
  const x = t.diameters_arcmin;
  const hover = (what) => `Θ = %{x:.2f}′: ${what}<extra></extra>`;
  const data = [
    { type: "scatter", mode: "lines", x, y: t.database_p10_nm, name: "database p10", line: { color: "#9bb7d4", width: 1 },
      legendgroup: "band", showlegend: false, hovertemplate: hover("p10 %{y:.0f} nm") },
    { type: "scatter", mode: "lines", x, y: t.database_p90_nm, name: "database p10–p90", fill: "tonexty",
      fillcolor: "rgba(59,110,168,0.15)", line: { color: "#9bb7d4", width: 1 }, legendgroup: "band",
      hovertemplate: hover("p90 %{y:.0f} nm") },
    { type: "scatter", mode: "lines", x, y: t.database_median_nm, name: "database median", line: { color: COLOURS.median, width: 1.5, dash: "dash" },
      hovertemplate: hover("median %{y:.0f} nm") },
    { type: "scatter", mode: "lines+markers", x, y: t.total_nm, name: `${t.profile} error`, line: { color: COLOURS.selected, width: 2 },
      hovertemplate: hover(`${t.profile} %{y:.0f} nm`) },
    { type: "scatter", mode: "lines+markers", x, y: t.percentile, yaxis: "y2", name: `${t.profile} percentile`,
      line: { color: COLOURS.selected, width: 2, dash: "dot" }, marker: { symbol: "diamond" },
      hovertemplate: hover(`${t.profile} at %{y:.1f} %`) },
  ];
  const layout = {
    ...baseLayout(),
    margin: { l: 64, r: 20, t: 10, b: 40 },
    xaxis: { title: { text: "asterism diameter Θ (arcmin)" }, anchor: "y2", automargin: true },
    yaxis: { title: { text: "total error (nm)" }, domain: [0.5, 1], automargin: true, rangemode: "tozero" },
    // ticks at the band's edges and median: where the profile stands against them
    yaxis2: { title: { text: "percentile (%)" }, domain: [0, 0.38], range: [0, 100], tickvals: [10, 50, 90], automargin: true },
    showlegend: true,
    legend: { orientation: "h", x: 0, y: -0.2, font: { size: 11 } },
  };
  const div = $("#wi-plot-track");
  div.dataset.kind = "track";
  div.hidden = false;
  const count = x.length;
  draw(div, { data, layout, meta: { kind: "track" } })
    .then(() => {
      // the points on the screen (the dashboard's tests and the benchmark read it)
      if (w.track === tr || w.trackDrawn === tr) div.dataset.points = String(Math.max(count, Number(div.dataset.points || 0)));
    })
    .catch((err) => showError("percentile track", err));
  $("#wi-track-title").textContent = `Percentile track of ${t.profile} · ${describe(tr.want.system)}`;
  if (t.partial) {
    $("#wi-track-note").textContent = `${count} of ${tr.total} diameters so far (smallest first), over the whole database (${t.n_database} profiles); the band is the database's p10–p90`;
    return;
  }
  const moved = Math.max(...t.percentile) - Math.min(...t.percentile);
  $("#wi-track-note").textContent = `over the whole database (${t.n_database} profiles) its percentile goes from ${t.percentile[0].toFixed(0)} % at ${fmt(x[0])}′ to ${t.percentile.at(-1).toFixed(0)} % at ${fmt(x.at(-1))}′ (moves ${moved.toFixed(0)} points); the band is the database's p10–p90 · computed in ${tr.seconds.toFixed(1)} s`;
}

/** The job in flight and what is drawn, for the page's own tests and the benchmark. */
export function whatIfState() {
  return { job: w.job?.id ?? null, shown: w.shown?.kind ?? null, key: w.shown?.key ?? null, track: w.track?.key ?? null };
}
