// The study views behind the tabs: asterism scaling, the averaging study and layer compression.
// They need the engine on the server, so each is fetched when its tab is first opened (and again
// when the selection or the system changes), never on page load.

import { request } from "./api.js";
import { COLOURS, baseLayout, fmt } from "./plots.js";

let ctx = null;
const loaded = new Map(); // view -> key of what is drawn

/** @param {object} app  the dashboard's state; @param {{showError, selectProfile}} hooks */
export function initViews(app, hooks) {
  ctx = { app, ...hooks };
  for (const a of document.querySelectorAll(".tabs a[data-view]")) {
    a.addEventListener("click", (ev) => {
      ev.preventDefault();
      app.state.view = a.dataset.view;
      const h = new URLSearchParams(location.hash.replace(/^#/, ""));
      if (a.dataset.view === "distributions") h.delete("view");
      else h.set("view", a.dataset.view);
      history.replaceState(null, "", "#" + h.toString().replace(/%2C/g, ","));
      showView(a.dataset.view);
    });
  }
}

export function showView(view) {
  const known = ["distributions", "scaling", "averaging", "compression"];
  const v = known.includes(view) ? view : "distributions";
  for (const name of known) {
    document.getElementById(`view-${name}`).hidden = name !== v;
    const tab = document.querySelector(`.tabs a[data-view="${name}"]`);
    if (name === v) tab.setAttribute("aria-current", "page");
    else tab.removeAttribute("aria-current");
  }
  if (v !== "distributions") refreshView(v);
  else window.dispatchEvent(new Event("resize")); // plots drawn while hidden need their size
}

/** Redraw a study view if what it depends on (database, asterism, selection) changed. */
export async function refreshView(view) {
  if (!ctx?.app.current) return;
  const { app } = ctx;
  const db = app.current.dbId;
  const key = JSON.stringify([view, db, app.state.a, view === "scaling" ? app.state.profile : null]);
  if (loaded.get(view) === key) return;
  loaded.set(view, key);
  const div = document.getElementById(`plot-${view}`);
  const card = div.closest(".card");
  card.classList.add("loading");
  const enc = encodeURIComponent(db);
  try {
    if (view === "scaling") await drawScaling(div, enc);
    else if (view === "averaging") await drawAveraging(div, enc);
    else await drawCompression(div, enc);
    div.dataset.drawn = "true";
  } catch (err) {
    loaded.delete(view);
    ctx.showError(`${view} view`, err);
  } finally {
    card.classList.remove("loading");
  }
}

const config = (name) => ({ responsive: true, displaylogo: false, toImageButtonOptions: { format: "png", filename: `tomoscope-${name}`, scale: 2 } });
const tag = () => ctx.app.current.tag;

async function drawScaling(div, enc) {
  const { app } = ctx;
  const ids = app.state.profile ? `?ids=${encodeURIComponent(app.state.profile)}` : "";
  const r = await request(`/databases/${enc}/scaling${ids}`);
  const x = r.asterisms_arcmin ?? r.diameters_arcmin;
  const series = r.items ?? r.profiles ?? [];
  const data = [];
  const rows = [];
  series.forEach((s, i) => {
    const colour = s.id === app.state.profile ? COLOURS.selected : COLOURS[s.kind] ?? ["#3b6ea8", "#1b9e77", "#7b3294", "#a6761d", "#666"][i % 5];
    data.push({ type: "scatter", mode: "markers", name: s.name ?? s.id, x, y: s.total_nm, marker: { color: colour, size: 6 } });
    const f = s.fit ?? {};
    if (Array.isArray(f.model_nm)) {
      data.push({ type: "scatter", mode: "lines", name: `${s.name ?? s.id} fit`, x, y: f.model_nm, line: { color: colour, dash: "dot" }, showlegend: false });
    }
    rows.push([s.name ?? s.id, f.alpha, f.beta, f.sigma0_nm2 ?? f.sigma0_2_nm2, f.max_abs_residual ?? f.max_residual, f.flagged ?? f.flag]);
  });
  const layout = baseLayout(`Error against asterism diameter`, tag());
  layout.shapes = [];
  layout.annotations = [];
  layout.xaxis = { title: { text: "asterism diameter Θ (arcmin)" } };
  layout.yaxis = { title: { text: "total tomographic error (nm)" } };
  await Plotly.react(div, data, layout, config("scaling"));
  const table = document.getElementById("scaling-table");
  const head = ["profile", "α (nm²/arcmin^β)", "β", "σ0² (nm²)", "max |residual|", "model fails"];
  const num = (v, d = 3) => (typeof v === "number" ? (Math.abs(v) >= 1000 ? v.toExponential(2) : v.toPrecision(d)) : v === true ? "yes" : v === false ? "no" : "");
  table.replaceChildren(
    tr(head, "th"),
    ...rows.map((r) => tr([r[0], num(r[1]), num(r[2]), num(r[3]), num(r[4]), num(r[5])], "td")),
  );
}

function tr(cells, tagName) {
  const row = document.createElement("tr");
  for (const c of cells) {
    const el = document.createElement(tagName);
    el.textContent = c ?? "";
    row.append(el);
  }
  return row;
}

async function drawAveraging(div, enc) {
  const { app } = ctx;
  const r = await request(`/databases/${enc}/averaging?asterism=${encodeURIComponent(app.state.a)}`);
  // One panel per quantity (error, r0, θ0, ground fraction), the mean and the normalised median
  // profile of the N nearest profiles in each, N on every x axis.
  const panels = [
    ["total_nm", "total error (nm)", 1, ".0f"],
    ["r0_m", "r0 at 500 nm (cm)", 100, ".2f"],
    ["theta0_arcsec", "θ0 (″)", 1, ".2f"],
    ["gl_fraction", "ground fraction (< 1 km)", 1, ".2f"],
  ];
  const data = [];
  panels.forEach(([key, , scale, f], i) => {
    const ax = i === 0 ? "" : String(i + 1);
    for (const [which, colour] of [["mean", COLOURS.eso35], ["median", COLOURS.category]]) {
      data.push({
        type: "scatter", mode: "lines+markers", name: `${which} of the N profiles`, legendgroup: which, showlegend: i === 0,
        x: r.n, y: r[which][key].map((v) => (v == null ? null : v * scale)), xaxis: `x${ax}`, yaxis: `y${ax}`,
        line: { color: colour }, marker: { size: 3, color: colour },
        hovertemplate: `N = %{x}: %{y:${f}}<extra>${which}</extra>`,
      });
    }
  });
  data.push({
    type: "scatter", mode: "lines", name: "median of the members' own errors", x: r.n, y: r.member_median_error_nm,
    xaxis: "x", yaxis: "y", line: { color: "#999", dash: "dash" }, hovertemplate: "N = %{x}: %{y:.0f} nm<extra>members</extra>",
  });
  const layout = baseLayout(`Averaging study, Θ = ${fmt(app.state.a)}′`, tag());
  layout.shapes = [];
  layout.annotations = [];
  layout.grid = { rows: 2, columns: 2, pattern: "independent", xgap: 0.15, ygap: 0.3 };
  layout.legend = { ...layout.legend, y: -0.16 };
  panels.forEach(([, label], i) => {
    const ax = i === 0 ? "" : String(i + 1);
    layout[`xaxis${ax}`] = { title: { text: i >= 2 ? "profiles averaged N" : "" } };
    layout[`yaxis${ax}`] = { title: { text: label } };
  });
  await Plotly.react(div, data, layout, config("averaging"));
}

async function drawCompression(div, enc) {
  const { app } = ctx;
  const r = await request(`/databases/${enc}/compression?asterism=${encodeURIComponent(app.state.a)}`);
  const n = r.n_layers;
  const pct = r.percentiles_nm ?? r.percentiles ?? {};
  const data = Object.entries(pct).map(([q, y], i) => ({
    type: "scatter", mode: "lines+markers", name: `${q} % of profiles`, x: n, y,
    line: { color: ["#9ecae1", "#3b6ea8", "#08306b"][i % 3] }, marker: { size: 5 },
  }));
  if (Array.isArray(r.full_nm ?? r.reference_nm)) {
    const full = r.full_nm ?? r.reference_nm;
    full.forEach((v, i) => data.push({ type: "scatter", mode: "lines", name: `uncompressed ${Object.keys(pct)[i] ?? ""} %`, x: [Math.min(...n), Math.max(...n)], y: [v, v], line: { color: "#999", dash: "dash" } }));
  }
  const layout = baseLayout(`Layer compression, Θ = ${fmt(app.state.a)}′`, tag());
  layout.shapes = [];
  layout.annotations = [];
  // N on a log axis, ticked at the N computed (plotly's own log ticks would label 0.9 and skip
  // most of them)
  layout.xaxis = {
    title: { text: "number of equivalent layers N" }, type: "log", tickvals: n, ticktext: n.map(String),
    range: [Math.log10(Math.min(...n)) - 0.05, Math.log10(Math.max(...n)) + 0.05],
  };
  layout.legend = { ...layout.legend, y: -0.22 };
  layout.yaxis = { title: { text: "total tomographic error (nm)" } };
  await Plotly.react(div, data, layout, config("compression"));
}
