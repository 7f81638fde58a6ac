// The live what-if: sliders for the AO system (asterism diameter, noise, guide stars, LGS
// altitude, zenith angle, outer scale). While a slider moves, the error histogram, the error
// against r0 and the selected profile's percentile come from a stratified sample of the
// database (POST …/whatif/sample, labelled as a sample with its standard error); when it is
// released the whole database is computed by a job (cancellable, with progress and a time
// estimate; a newer release cancels the job under way) and those plots show every profile.
// The percentile track (POST …/whatif/track) draws the selected profile's percentile against
// the asterism diameter over the whole database.

import { ApiError, adaptTable, request } from "./api.js";
import { cancelJob, runJob } from "./jobs.js";
import { COLOURS, baseLayout, fmt } from "./plots.js";
import { histogram, quantile } from "./stats.js";

const $ = (sel) => document.querySelector(sel);

const SLIDERS = [
  // key, label, min, max, step, unit, system field, to-system factor
  { key: "theta", label: "asterism diameter Θ", min: 0.5, max: 6, step: 0.01, unit: "′", digits: 2 },
  { key: "noise", label: "WFS noise", min: 0, max: 10, step: 0.05, unit: " rad²", digits: 2, field: "noise_rad2" },
  { key: "nlgs", label: "guide stars", min: 1, max: 12, step: 1, unit: "", digits: 0, field: "n_lgs" },
  { key: "hlgs", label: "LGS altitude", min: 60, max: 150, step: 1, unit: " km", digits: 0, field: "lgs_altitude_m", scale: 1000 },
  { key: "zenith", label: "zenith angle", min: 0, max: 60, step: 1, unit: "°", digits: 0, field: "zenith_deg" },
  { key: "l0", label: "outer scale L0", min: 5, max: 100, step: 1, unit: " m", digits: 0, field: "outer_scale_m" },
];

const w = {
  app: null,
  hooks: null,
  values: {},
  ngs: false,
  inflight: false, // a sample request is on its way
  pending: false, // the sliders moved since it was sent
  sampleSeq: 0,
  job: null, // {controller, id, started}
  exact: null, // {key, table, k} of the last whole-database answer
  shown: null, // what is drawn: {kind: "sample"|"database", ...}
  trackSeq: 0,
};

function sliderValue(key) {
  return Number($(`#wi-${key}`).value);
}

/** The system overrides and Θ the sliders say. */
function current() {
  const system = {};
  for (const s of SLIDERS) {
    if (!s.field) continue;
    if (s.key === "hlgs") {
      system.lgs_altitude_m = w.ngs ? null : sliderValue("hlgs") * 1000;
      continue;
    }
    system[s.field] = sliderValue(s.key) * (s.scale ?? 1);
  }
  return { system, theta: sliderValue("theta") };
}

function keyOf(c) {
  return JSON.stringify([w.app.baseDb, c.system, c.theta]);
}

function describe(c) {
  const s = c.system;
  const gs = s.lgs_altitude_m === null ? `${s.n_lgs} NGS` : `${s.n_lgs} LGS at ${fmt(s.lgs_altitude_m / 1000)} km`;
  return `${gs}, Θ = ${c.theta.toFixed(2)}′, noise ${s.noise_rad2} rad², z = ${s.zenith_deg}°, L0 = ${s.outer_scale_m} m`;
}

function setOutputs() {
  for (const s of SLIDERS) {
    const v = sliderValue(s.key);
    $(`#wi-${s.key}-value`).textContent = `${v.toFixed(s.digits)}${s.unit}`;
  }
  $("#wi-hlgs").disabled = w.ngs;
}

/** Build the controls into #whatif-controls and bind them. */
export function initWhatIf(app, hooks) {
  w.app = app;
  w.hooks = hooks;
  const host = $("#whatif-controls");
  host.replaceChildren();
  for (const s of SLIDERS) {
    const label = document.createElement("label");
    label.className = "wi-slider";
    label.innerHTML = `<span>${s.label} <output id="wi-${s.key}-value"></output></span>`;
    const input = document.createElement("input");
    Object.assign(input, { type: "range", id: `wi-${s.key}`, min: s.min, max: s.max, step: s.step });
    input.dataset.key = s.key;
    input.addEventListener("input", onMove);
    input.addEventListener("change", onRelease);
    label.append(input);
    host.append(label);
  }
  const ngs = document.createElement("label");
  ngs.className = "check";
  ngs.innerHTML = '<input id="wi-ngs" type="checkbox"> natural guide stars';
  host.append(ngs);
  $("#wi-ngs").addEventListener("change", (ev) => {
    w.ngs = ev.target.checked;
    onMove();
    onRelease();
  });
  const row = document.createElement("div");
  row.className = "row";
  row.innerHTML = '<button id="wi-cancel" type="button" hidden>Cancel</button>'
    + '<button id="wi-apply" type="button" disabled title="redraw every plot of the dashboard for this system">Show in every plot</button>'
    + '<button id="wi-reset" type="button">As built</button>'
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
  $("#wi-cancel").addEventListener("click", () => cancelRunning("cancelled"));
  $("#wi-apply").addEventListener("click", applyToDashboard);
  $("#wi-reset").addEventListener("click", () => {
    resetSliders();
    onMove();
    hooks.showSystem(null);
  });
  $("#wi-track").addEventListener("click", drawTrack);
  resetSliders();
  // after the dashboard's own plots, while the page is idle
  const idle = window.requestIdleCallback || ((fn) => setTimeout(fn, 200));
  idle(() => prewarm(), { timeout: 2000 });
}

/** The what-if's two plots drawn once out of sight, with a few made-up points, before the first
 * move: a plot's first drawing with a legend, axis titles and its traces costs ~200 ms more
 * than an update (the first sample after a move took 252-333 ms to be drawn, the later ones
 * 113-232 ms; 125 ms with this). The card is then hidden again until the first what-if. */
async function prewarm() {
  if (w.shown) return;
  const card = $("#whatif-card");
  const plots = $("#wi-plots");
  card.classList.add("wi-prewarm");
  card.style.width = `${$("#histograms").clientWidth || 1000}px`;
  card.hidden = false;
  plots.hidden = false;
  try {
    await Plotly.newPlot($("#wi-plot-hist"), [
      { type: "bar", x: [100, 120, 140], y: [0.2, 0.5, 0.2], name: "profiles" },
      { type: "scatter", mode: "lines", x: [120, 120], y: [0, 0.5], name: "selected" },
    ], histLayout("Error distribution"), PLOT_CONFIG);
    if (!w.shown) {
      await Plotly.newPlot($("#wi-plot-density"), [
        { type: w.app.gl ? "scattergl" : "scatter", mode: "markers", x: [10, 15, 20], y: [100, 130, 160], name: "profiles" },
        { type: "scatter", mode: "markers", x: [15], y: [130], name: "selected" },
      ], densityLayout("Error against r0"), PLOT_CONFIG);
    }
  } catch (err) {
    console.warn("what-if plots not drawn ahead:", err);
  } finally {
    card.classList.remove("wi-prewarm");
    card.style.width = "";
    if (w.shown) draw(w.shown); // a what-if came meanwhile: its answer over the made-up points
    else {
      card.hidden = true;
      plots.hidden = true;
    }
  }
}

/** Set the sliders to the shown database's system (and its middle asterism). */
export function resetSliders() {
  const b = w.app?.current;
  const sys = b?.summary?.system;
  if (!sys) return;
  const ast = b.table.asterisms;
  $("#wi-theta").value = String(Math.min(6, Math.max(0.5, ast[Math.floor((ast.length - 1) / 2)] ?? 2)));
  $("#wi-noise").value = String(sys.noise_rad2);
  $("#wi-nlgs").value = String(sys.n_lgs);
  w.ngs = sys.lgs_altitude_m === null || sys.lgs_altitude_m === undefined;
  $("#wi-ngs").checked = w.ngs;
  if (!w.ngs) $("#wi-hlgs").value = String(sys.lgs_altitude_m / 1000);
  $("#wi-zenith").value = String(sys.zenith_deg ?? 0);
  $("#wi-l0").value = String(sys.outer_scale_m ?? 25);
  setOutputs();
}

// -- while dragging: the sample -------------------------------------------------------------------

function onMove() {
  setOutputs();
  document.body.dataset.whatifMoved = String(performance.now());
  if (w.inflight) {
    w.pending = true;
    return;
  }
  sendSample();
}

async function sendSample() {
  const c = current();
  const seq = ++w.sampleSeq;
  w.inflight = true;
  w.pending = false;
  const sentAt = performance.now();
  try {
    const body = { system: c.system, asterism_arcmin: c.theta };
    if (w.app.state.profile) body.profile = w.app.state.profile;
    const s = await request(`/databases/${encodeURIComponent(w.app.baseDb)}/whatif/sample`, { json: body });
    // an exact answer for these same sliders already shown stays
    if (!(w.shown?.kind === "database" && w.shown.key === keyOf(c))) drawSample(s, c, sentAt, seq);
  } catch (err) {
    w.hooks.showError("what-if sample", err);
  } finally {
    w.inflight = false;
    if (w.pending) sendSample();
  }
}

function drawSample(s, c, sentAt, seq) {
  const sel = s.selected;
  const label = s.n_sample >= s.n_database
    ? `all ${s.n_database} profiles (the sample is the whole database)`
    : `stratified sample of ${s.n_sample} of ${s.n_database} profiles (an estimate)`;
  const summary = sel
    ? `${sel.id}: ${sel.total_nm.toFixed(1)} nm, percentile ≈ ${sel.percentile.toFixed(1)} ± ${sel.percentile_se.toFixed(1)} (sample)`
    : "select a profile to see its percentile";
  draw({
    kind: "sample",
    key: keyOf(c),
    c,
    errors: s.total_nm,
    r0: s.r0_m,
    label,
    median: `median ≈ ${s.median_nm.toFixed(1)} ± ${s.median_se_nm.toFixed(1)} nm (sample)`,
    selected: sel ? { id: sel.id, nm: sel.total_nm, r0: selectedR0(sel.id) } : null,
    summary,
  });
  const el = $("#whatif-card");
  el.dataset.sampleSeq = String(seq);
  el.dataset.sampleMs = (performance.now() - sentAt).toFixed(0);
  document.body.dataset.whatifSampleAt = String(performance.now());
}

function selectedR0(id) {
  const t = w.app.current?.table;
  const i = t?.index.get(id);
  return i === undefined ? NaN : t.r0_m[i];
}

// -- on release: the whole database -----------------------------------------------------------------

function onRelease() {
  const c = current();
  const key = keyOf(c);
  if (w.job?.key === key) return; // that computation is under way
  cancelRunning("superseded");
  if (w.exact?.key === key) {
    drawExact(w.exact, c);
    return;
  }
  runWhole(c, key);
}

function cancelRunning(reason) {
  if (!w.job) return;
  w.job.reason = reason;
  w.job.controller.abort();
  w.job = null;
  if (reason === "cancelled") {
    $("#wi-cancel").hidden = true;
    hideProgress();
  }
}

async function runWhole(c, key) {
  const controller = new AbortController();
  const job = { controller, key, id: null, started: performance.now(), reason: null };
  w.job = job;
  $("#wi-cancel").hidden = false;
  $("#wi-apply").disabled = true;
  $("#wi-note").textContent = "";
  showProgress(0, "queued", null);
  try {
    const dbId = await runJob(
      { database: w.app.baseDb, system: c.system, asterisms_arcmin: [c.theta] },
      (fraction, status, eta) => { if (w.job === job) showProgress(fraction, status, eta); },
      { signal: controller.signal, onStart: (j) => { job.id = j.id; } },
    );
    const raw = await request(`/databases/${encodeURIComponent(dbId)}/table`);
    if (w.job !== job) return; // superseded while the table travelled
    const table = adaptTable(raw);
    w.exact = { key, table, dbId, c };
    drawExact(w.exact, c);
    const el = $("#whatif-card");
    el.dataset.exactMs = (performance.now() - job.started).toFixed(0);
    document.body.dataset.whatifExactAt = String(performance.now());
    $("#wi-apply").disabled = false;
  } catch (err) {
    if (err?.name === "AbortError") {
      if (job.reason === "cancelled") $("#wi-note").textContent = "whole-database computation cancelled; the plots show the last answer";
    } else {
      w.hooks.showError("what-if over the whole database", err);
    }
  } finally {
    if (w.job === job) {
      w.job = null;
      $("#wi-cancel").hidden = true;
      hideProgress();
    }
  }
}

function drawExact(ex, c) {
  const t = ex.table;
  const errors = t.total[0];
  const sel = w.app.state.profile;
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
  draw({
    kind: "database",
    key: ex.key,
    c,
    errors,
    r0: t.r0_m,
    label: `whole database, ${t.n} profiles (computed)`,
    median: `median ${quantile(errors, 0.5).toFixed(1)} nm`,
    selected,
    summary,
  });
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

async function applyToDashboard() {
  const ex = w.exact;
  if (!ex) return;
  const s = ex.c.system;
  await w.hooks.showSystem({
    asterisms_arcmin: [ex.c.theta],
    n_lgs: s.n_lgs,
    noise_rad2: s.noise_rad2,
    lgs_altitude_m: s.lgs_altitude_m,
    zenith_deg: s.zenith_deg,
    outer_scale_m: s.outer_scale_m,
  });
}

// -- drawing ------------------------------------------------------------------------------------------

const PLOT_CONFIG = { displaylogo: false, responsive: true };

/** Layout of the card's two plots (drawn ahead in prewarm, then by draw). */
function cardLayout(title, x, y) {
  return {
    ...baseLayout(title),
    xaxis: { title: { text: x } },
    yaxis: { title: { text: y } },
    margin: { l: 60, r: 20, t: 40, b: 70 },
    legend: { orientation: "h", y: -0.25 },
  };
}

function histLayout(title) {
  return { ...cardLayout(title, "total tomographic error (nm)", "fraction of profiles"), showlegend: true };
}

function densityLayout(title) {
  return cardLayout(title, "r0 at 500 nm (cm)", "total tomographic error (nm)");
}

function draw(d) {
  w.shown = d;
  const card = $("#whatif-card");
  card.hidden = false; // shown from the first what-if on: until then the figures stay in view
  card.dataset.kind = d.kind;
  $("#whatif-label").textContent = `${d.label} · ${describe(d.c)}`;
  $("#whatif-label").className = d.kind === "sample" ? "wi-label sample" : "wi-label exact";
  $("#whatif-status").textContent = `${d.summary} · ${d.median}`;
  const finite = d.errors.filter(Number.isFinite);
  const h = histogram(finite, d.kind === "sample" ? 24 : 60);
  const sampleNote = d.kind === "sample" ? " (sample)" : "";
  const hist = {
    data: [{
      type: "bar", x: Array.from(h.centres), y: Array.from(h.counts, (n) => n / finite.length),
      width: h.edges.length > 1 ? h.edges[1] - h.edges[0] : undefined, name: `profiles${sampleNote}`, marker: { color: d.kind === "sample" ? "#9bb7d4" : COLOURS.points },
      hovertemplate: "%{x:.0f} nm: %{y:.3f}<extra></extra>",
    }],
    layout: histLayout(`Error distribution${sampleNote}, Θ = ${d.c.theta.toFixed(2)}′`),
  };
  // One trace type for the sample and the whole database: a switch between SVG and WebGL
  // rebuilds the plot (~350 ms in Chromium without a GPU), an update of the WebGL one takes
  // ~110 ms for the 10 691 profiles of the default database and ~45 ms for a sample.
  const dens = {
    data: [{
      type: w.app.gl ? "scattergl" : "scatter", mode: "markers",
      x: d.r0.map((r) => r * 100), y: d.errors, name: `profiles${sampleNote}`,
      marker: { size: d.kind === "sample" ? 5 : 3, color: COLOURS.points, opacity: d.kind === "sample" ? 0.8 : 0.35 },
      hovertemplate: "r0 %{x:.1f} cm: %{y:.0f} nm<extra></extra>",
    }],
    layout: densityLayout(`Error against r0${sampleNote}`),
  };
  if (d.selected) {
    const top = Math.max(...hist.data[0].y, 0) * 1.05;
    hist.data.push({ type: "scatter", mode: "lines", x: [d.selected.nm, d.selected.nm], y: [0, top],
      name: `selected ${d.selected.id}`, line: { color: COLOURS.selected, width: 2 } });
    if (Number.isFinite(d.selected.r0)) {
      dens.data.push({ type: "scatter", mode: "markers", x: [d.selected.r0 * 100], y: [d.selected.nm],
        name: `selected ${d.selected.id}`, marker: { size: 12, symbol: "x", color: COLOURS.selected } });
    }
  }
  $("#wi-plots").hidden = false; // empty until the first sample or database (not for a track alone)
  Plotly.react($("#wi-plot-hist"), hist.data, hist.layout, PLOT_CONFIG);
  Plotly.react($("#wi-plot-density"), dens.data, dens.layout, PLOT_CONFIG);
  card.classList.remove("loading");
}

async function drawTrack() {
  const id = w.app.state.profile;
  const note = $("#wi-track-note");
  $("#whatif-card").hidden = false;
  if (!id) {
    note.textContent = "select a profile first";
    return;
  }
  const c = current();
  const seq = ++w.trackSeq;
  const btn = $("#wi-track");
  btn.disabled = true;
  note.textContent = `computing ${id}'s percentile at 12 diameters over the whole database…`;
  const t0 = performance.now();
  try {
    const t = await request(`/databases/${encodeURIComponent(w.app.baseDb)}/whatif/track`,
      { json: { profile: id, system: c.system } });
    if (seq !== w.trackSeq) return;
    const div = $("#wi-plot-track");
    Plotly.react(div, [
      { type: "scatter", mode: "lines+markers", x: t.diameters_arcmin, y: t.percentile, name: `${t.profile} percentile`,
        line: { color: COLOURS.selected }, hovertemplate: "Θ = %{x:.2f}′: %{y:.1f} %<extra></extra>" },
    ], {
      ...baseLayout(`Percentile of ${t.profile} against asterism diameter (whole database, ${t.n_database} profiles)`, describe({ ...c, theta: NaN }).replace(/, Θ = NaN′/, "")),
      xaxis: { title: { text: "asterism diameter Θ (arcmin)" } },
      yaxis: { title: { text: "percentile of the error (%)" }, range: [0, 100] },
      margin: { l: 60, r: 20, t: 58, b: 60 },
      showlegend: false,
    }, PLOT_CONFIG);
    div.dataset.drawn = "true";
    const moved = Math.max(...t.percentile) - Math.min(...t.percentile);
    note.textContent = `from ${t.percentile[0].toFixed(0)} % at ${fmt(t.diameters_arcmin[0])}′ to ${t.percentile.at(-1).toFixed(0)} % at ${fmt(t.diameters_arcmin.at(-1))}′ (moves ${moved.toFixed(0)} points) · computed in ${((performance.now() - t0) / 1000).toFixed(1)} s`;
  } catch (err) {
    if (seq === w.trackSeq) {
      note.textContent = "";
      w.hooks.showError("percentile track", err instanceof ApiError ? err : new ApiError(String(err)));
    }
  } finally {
    if (seq === w.trackSeq) btn.disabled = false;
  }
}

/** The job in flight, for the page's own tests and the benchmark. */
export function whatIfState() {
  return { job: w.job?.id ?? null, shown: w.shown?.kind ?? null, key: w.shown?.key ?? null };
}

