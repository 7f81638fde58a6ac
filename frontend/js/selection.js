// The selected profile on the distributions view: where it sits on each plot (the markers), its
// profile plot with the overlays, and its card of parameters and errors.

import { request } from "./api.js";
import { $, setStatus, showError, tableRow } from "./dom.js";
import { draw } from "./draw.js";
import { COLOURS, fmt } from "./figure.js";
import { setMarker } from "./marker.js";
import { app, asterismIndex } from "./page.js";
import { DENSITY_PARAMS, profileFigure, relabel } from "./plots.js";
import { BANDS, inUnits } from "./stats.js";
import { tiptopSelection } from "./tiptop.js";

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
export function placeMarkers() {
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

export async function renderProfile() {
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

export function renderSelectionInfo() {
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
  $("#sel-params").replaceChildren(...params.map(([name, value, pct]) => tableRow([name, value, `${pct.toFixed(0)} %`])));
  const band = app.state.units in BANDS ? app.state.units : null;
  $("#sel-errors-head").replaceChildren(tableRow(["Θ", "total nm", "tomo nm", "noise nm", "pct", ...(band ? [`Strehl ${band}`] : [])], "th"));
  $("#sel-errors").replaceChildren(...t.asterisms.map((a, k) => tableRow([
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
