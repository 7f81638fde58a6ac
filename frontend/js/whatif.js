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

import { adaptTable, request } from "./api.js";
// app.js imports this module too: what is taken from it is used only when the user acts
import { commit, requestSystem } from "./app.js";
import { $, showError } from "./dom.js";
import { draw } from "./draw.js";
import { COLOURS, baseLayout } from "./figure.js";
import { runJob } from "./jobs.js";
import { app } from "./page.js";
import { SYSTEM_FIELDS } from "./state.js";
import { histogram, percentileOf, quantile } from "./stats.js";
import { abortTrack, drawTrack, renderTrack } from "./track.js";
import { SLIDERS, built, describe, idOf, keyOf, short, w, wanted } from "./whatifstate.js";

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
  renderTrack(want, paint);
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
    const pct = percentileOf(errors, v);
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

/** The job in flight and what is drawn, for the page's own tests and the benchmark. */
export function whatIfState() {
  return { job: w.job?.id ?? null, shown: w.shown?.kind ?? null, key: w.shown?.key ?? null, track: w.track?.key ?? null };
}
