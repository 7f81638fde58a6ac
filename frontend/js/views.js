// The views behind the tabs (cumulative distribution, reference table, similar pairs, asterism
// scaling, averaging, layer compression) and the "explain this profile" card. Each is drawn from
// the API's analyses when its tab is open, and again only when what it depends on changed.

import { request } from "./api.js";
import { setMarker } from "./marker.js";
import { COLOURS, KIND_LABEL, baseLayout, cumulativeFigure, errorAxisTitle, fmt, shortName } from "./plots.js";
import { BANDS, inUnits } from "./stats.js";

export const STUDY_VIEWS = ["cumulative", "table", "pairs", "scaling", "averaging", "compression"];

const drawnKeys = new Map(); // view -> key of what it shows
const enc = encodeURIComponent;

/** Draw the study view `view` if its inputs changed. */
export async function drawStudy(view, ctx) {
  const { app } = ctx;
  const b = app.current;
  const s = app.state;
  const deps = {
    cumulative: [s.units],
    table: [s.units],
    pairs: [s.a],
    scaling: [s.profile],
    averaging: [s.a],
    compression: [s.a],
  }[view];
  const key = JSON.stringify([b.key, ...deps]);
  const card = document.querySelector(`#view-${view} .card`);
  document.querySelector(`#view-${view} .study-asterism-slot`)?.append(document.getElementById("study-asterism-label"));
  if (drawnKeys.get(view) === key) {
    if (view === "cumulative") placeCumulativeMarker(ctx);
    return;
  }
  card.classList.add("loading");
  try {
    if (view === "cumulative") await drawCumulative(ctx);
    else if (view === "table") await drawTable(ctx);
    else if (view === "pairs") await drawPairs(ctx);
    else if (view === "scaling") await drawScaling(ctx);
    else if (view === "averaging") await drawAveraging(ctx);
    else await drawCompression(ctx);
    drawnKeys.set(view, key);
  } catch (err) {
    ctx.showError(`${view} view`, err);
  } finally {
    card.classList.remove("loading");
  }
}

function table(el, head, rows) {
  const thead = document.createElement("thead");
  thead.append(tr(head, "th"));
  const tbody = document.createElement("tbody");
  tbody.append(...rows.map((r) => tr(r, "td")));
  el.replaceChildren(thead, tbody);
}

function tr(cells, tagName) {
  const row = document.createElement("tr");
  for (const c of cells) {
    const el = document.createElement(tagName);
    if (c instanceof Node) el.append(c);
    else el.textContent = c ?? "";
    row.append(el);
  }
  return row;
}

function profileButton(ctx, id) {
  const btn = document.createElement("button");
  btn.type = "button";
  btn.className = "link";
  btn.textContent = id;
  btn.addEventListener("click", () => ctx.selectProfile(id));
  return btn;
}

// -- cumulative distribution ---------------------------------------------------------------------

async function drawCumulative(ctx) {
  const { app } = ctx;
  const b = app.current;
  const r = await ctx.analysis(`/databases/${enc(b.dbId)}/distribution`);
  const fits = b.table.asterisms.map((a) => r.distributions.find((d) => Math.abs(d.asterism_arcmin - a) < 1e-9)?.lognormal ?? null);
  const div = document.getElementById("plot-cumulative");
  div.dataset.kind = "cumulative";
  await ctx.draw(div, cumulativeFigure(b.table, b.comparisons, fits, { units: app.state.units }));
  placeCumulativeMarker(ctx);
}

function placeCumulativeMarker(ctx) {
  const div = document.getElementById("plot-cumulative");
  if (div.dataset.drawn) setMarker(div, ctx.selectedSpec(div));
}

// -- the comparison table (Farley et al. 2019, Table 2) and the log-normal fits --------------------

async function drawTable(ctx) {
  const { app } = ctx;
  const b = app.current;
  const units = app.state.units;
  const band = units in BANDS ? units : null;
  const [ct, dist] = await Promise.all([
    ctx.analysis(`/databases/${enc(b.dbId)}/comparison-table`),
    ctx.analysis(`/databases/${enc(b.dbId)}/distribution`),
  ]);
  const ast = ct.asterisms_arcmin;
  const nm = (v) => (v === null || v === undefined ? "" : v.toFixed(0));
  const st = (v) => (v === null || v === undefined || !band ? "" : ` (S ${inUnits(v, band).toFixed(2)})`);
  // database quartiles with their bootstrap intervals, and the log-normal fit
  const dRows = [];
  const per = ast.map((a) => dist.distributions.find((d) => Math.abs(d.asterism_arcmin - a) < 1e-9));
  const ci = (d, i) => `${nm(d.quartiles_nm[i])} [${nm(d.quartile_ci_nm[i][0])}–${nm(d.quartile_ci_nm[i][1])}]${st(d.quartiles_nm[i])}`;
  dRows.push(["25 % (95 % interval)", ...per.map((d) => (d ? ci(d, 0) : ""))]);
  dRows.push(["median (95 % interval)", ...per.map((d) => (d ? ci(d, 1) : ""))]);
  dRows.push(["75 % (95 % interval)", ...per.map((d) => (d ? ci(d, 2) : ""))]);
  dRows.push(["log-normal median exp(μ)", ...per.map((d) => (d ? `${nm(d.lognormal.median_nm)}${st(d.lognormal.median_nm)}` : ""))]);
  dRows.push(["log-normal σ of ln(error)", ...per.map((d) => (d ? d.lognormal.sigma.toFixed(3) : ""))]);
  dRows.push(["log-normal 68 % range exp(μ ± σ)", ...per.map((d) => (d ? `${nm(Math.exp(d.lognormal.mu - d.lognormal.sigma))}–${nm(Math.exp(d.lognormal.mu + d.lognormal.sigma))}` : ""))]);
  dRows.push(["log-normal 95 % range exp(μ ± 1.96σ)", ...per.map((d) => (d ? `${nm(Math.exp(d.lognormal.mu - 1.96 * d.lognormal.sigma))}–${nm(Math.exp(d.lognormal.mu + 1.96 * d.lognormal.sigma))}` : ""))]);
  dRows.push(["KS distance to the fit", ...per.map((d) => (d ? d.lognormal.ks_statistic.toFixed(3) : ""))]);
  table(document.getElementById("fit-table"), ["database", ...ast.map((a) => `Θ = ${fmt(a)}′ (nm)`)], dRows);
  const n = per[0]?.n_boot;
  document.getElementById("fit-note").textContent = `Quartiles of the ${per[0]?.n ?? ""} profiles with ${per[0] ? Math.round(per[0].ci_level * 100) : 95} % bootstrap intervals (${n ?? "?"} resamples); log-normal fitted by maximum likelihood (location 0); the KS distance is the largest gap between the data's and the fit's cumulative distributions.${band ? ` Strehl ratios in ${band} (Maréchal) in brackets.` : ""}`;
  const rows = ct.rows.filter((r) => r.kind !== "database").map((r) => {
    const name = r.n_profiles > 1 ? `${r.name} (${r.n_profiles} profiles, median [quartiles])` : r.name;
    return [
      name, KIND_LABEL[r.kind] ?? r.kind,
      ...ast.map((_, i) => {
        const v = r.median_nm[i];
        const q = r.n_profiles > 1 ? ` [${nm(r.q1_nm[i])}–${nm(r.q3_nm[i])}]` : "";
        return `${nm(v)}${q}${st(v)} · ${r.percentile[i] === null ? "" : r.percentile[i].toFixed(0)} %`;
      }),
    ];
  });
  table(document.getElementById("comparison-table"), ["profile", "set", ...ast.map((a) => `Θ = ${fmt(a)}′: nm · percentile`)], rows);
}

// -- pairs of similar r0 and θ0 with different errors --------------------------------------------

async function drawPairs(ctx) {
  const { app } = ctx;
  const b = app.current;
  const a = app.state.a;
  const r = await ctx.analysis(`/databases/${enc(b.dbId)}/pairs?asterism=${a}&n_pairs=20`);
  document.getElementById("pairs-note").textContent = `${r.n_similar} pairs of profiles have r0 within ${(100 * r.r0_rtol).toFixed(0)} % and θ0 within ${(100 * r.theta0_rtol).toFixed(0)} % of each other; the ${r.i.length} below differ most in total error at Θ = ${fmt(a)}′.`;
  const rows = r.i.map((_, k) => {
    const cmp = document.createElement("button");
    cmp.type = "button";
    cmp.textContent = "compare profiles";
    cmp.addEventListener("click", () => ctx.commit({ profile: r.ids_i[k], overlay: `profile:${r.ids_j[k]}`, view: "distributions" }));
    return [
      String(k + 1), profileButton(ctx, r.ids_i[k]), `${(100 * r.r0_i_m[k]).toFixed(1)} cm`, `${r.theta0_i_arcsec[k].toFixed(2)}″`, r.error_i_nm[k].toFixed(0),
      profileButton(ctx, r.ids_j[k]), `${(100 * r.r0_j_m[k]).toFixed(1)} cm`, `${r.theta0_j_arcsec[k].toFixed(2)}″`, r.error_j_nm[k].toFixed(0),
      `${r.delta_nm[k].toFixed(0)} (×${(r.error_i_nm[k] / r.error_j_nm[k]).toFixed(2)})`, cmp,
    ];
  });
  table(document.getElementById("pairs-table"), ["#", "profile A", "r0", "θ0", "error nm", "profile B", "r0", "θ0", "error nm", "difference nm", ""], rows);
  // dumbbells: the two errors of each pair at its mean r0
  const div = document.getElementById("plot-pairs");
  div.dataset.kind = "pairs";
  const x = [];
  const y = [];
  r.i.forEach((_, k) => {
    const r0 = 50 * (r.r0_i_m[k] + r.r0_j_m[k]);
    x.push(r0, r0, null);
    y.push(r.error_i_nm[k], r.error_j_nm[k], null);
  });
  const data = [
    { type: "scatter", mode: "lines", name: "pair", x, y, line: { color: "#999", width: 1.5 }, hoverinfo: "skip" },
    { type: "scatter", mode: "markers", name: "profile A (higher error)", x: r.i.map((_, k) => 100 * r.r0_i_m[k]), y: r.error_i_nm, text: r.ids_i, customdata: r.ids_i, marker: { color: COLOURS.selected, size: 8 }, hovertemplate: "%{text}<br>r0 %{x:.1f} cm<br>%{y:.0f} nm<extra></extra>" },
    { type: "scatter", mode: "markers", name: "profile B (lower error)", x: r.j.map((_, k) => 100 * r.r0_j_m[k]), y: r.error_j_nm, text: r.ids_j, customdata: r.ids_j, marker: { color: COLOURS.points, size: 8 }, hovertemplate: "%{text}<br>r0 %{x:.1f} cm<br>%{y:.0f} nm<extra></extra>" },
  ];
  const layout = baseLayout();
  layout.showlegend = true;
  layout.margin = { ...layout.margin, b: 80 };
  layout.legend = { orientation: "h", y: -0.2, x: 0 };
  layout.xaxis = { title: { text: "r0 at 500 nm (cm)", standoff: 4 } };
  layout.yaxis = { title: { text: `error at Θ = ${fmt(a)}′ (nm)` } };
  await ctx.draw(div, { data, layout, meta: { kind: "pairs" } });
}

// -- asterism scaling, fitted the paper's way -----------------------------------------------------

async function drawScaling(ctx) {
  const { app } = ctx;
  const b = app.current;
  const refs = ["eso35-median", "category-good", "category-high", "category-low", "category-all"]
    .filter((n) => b.comparisons.some((c) => c.name === n));
  const ids = [...(app.state.profile ? [app.state.profile] : []), ...refs].slice(0, 8);
  const r = await ctx.analysis(`/databases/${enc(b.dbId)}/scaling-fit?ids=${ids.map(enc).join(",")}`);
  const x = r.asterisms_arcmin;
  const data = [];
  const rows = [];
  const palette = ["#1b9e77", "#7b3294", "#66a61e", "#a6761d", "#666666", "#3b6ea8"];
  r.items.forEach((s, i) => {
    const colour = s.id === app.state.profile ? COLOURS.selected : s.kind === "eso35" ? COLOURS.eso35 : palette[i % palette.length];
    const name = s.kind === "profile" ? `profile ${s.name}` : shortName(s.name);
    data.push({ type: "scatter", mode: "markers", name, legendgroup: s.id, x, y: s.total_nm, marker: { color: colour, size: 6 }, hovertemplate: `${name}: %{y:.0f} nm at %{x}′<extra></extra>` });
    data.push({ type: "scatter", mode: "lines", name: `${name} fit`, legendgroup: s.id, showlegend: false, x, y: s.model_nm, line: { color: colour, dash: "dot", width: 1.5 }, hoverinfo: "skip" });
    const num = (v, d = 3) => (typeof v === "number" ? (Math.abs(v) >= 1000 ? v.toExponential(2) : v.toPrecision(d)) : "");
    rows.push([name, num(s.alpha), num(s.beta), num(s.sigma0_nm2), `${(100 * s.misfit).toFixed(1)} %`, s.fails ? "no" : "yes"]);
  });
  const layout = baseLayout();
  layout.showlegend = true;
  layout.margin = { ...layout.margin, b: 80 };
  layout.legend = { orientation: "h", y: -0.16, x: 0 };
  layout.xaxis = { title: { text: "asterism diameter Θ (arcmin)", standoff: 4 } };
  layout.yaxis = { title: { text: "total tomographic error (nm)" } };
  const div = document.getElementById("plot-scaling");
  div.dataset.kind = "scaling";
  await ctx.draw(div, { data, layout, meta: { kind: "scaling" } });
  table(document.getElementById("scaling-table"), ["profile", "α (nm² arcmin^-β)", "β", "σ0² (nm²)", "largest misfit", "model describes it"], rows);
  const [lo, hi] = r.fit_range_arcmin;
  document.getElementById("scaling-note").textContent = `σ²(Θ) = α Θ^β + σ0² in nm², as Farley et al. (2019, §4.1) fit it: σ0² is the error at Θ = 0 (all guide stars on axis: the propagated noise alone), α and β are fitted by least squares in nm² over ${fmt(lo)}–${fmt(hi)}′. The largest misfit is max |σ²_data − σ²_model| over that range as a share of σ² at ${fmt(hi)}′; the model is said not to describe a profile when it exceeds ${(100 * r.tolerance).toFixed(0)} %. Shown: the selected profile (if any) and reference profiles.`;
}

// -- averaging and compression studies -------------------------------------------------------------

async function drawAveraging(ctx) {
  const { app } = ctx;
  const r = await ctx.analysis(`/databases/${enc(app.current.dbId)}/averaging?asterism=${app.state.a}`);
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
        type: "scatter", mode: "lines+markers", name: `${which} profile of the N nearest`, legendgroup: which, showlegend: i === 0,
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
  const layout = baseLayout();
  layout.showlegend = true;
  layout.grid = { rows: 2, columns: 2, pattern: "independent", xgap: 0.15, ygap: 0.3 };
  layout.margin = { ...layout.margin, b: 80 };
  layout.legend = { orientation: "h", y: -0.14, x: 0 };
  panels.forEach(([, label], i) => {
    const ax = i === 0 ? "" : String(i + 1);
    layout[`xaxis${ax}`] = { title: { text: i >= 2 ? "profiles averaged N" : "", standoff: 4 } };
    layout[`yaxis${ax}`] = { title: { text: label } };
  });
  const div = document.getElementById("plot-averaging");
  div.dataset.kind = "averaging";
  await ctx.draw(div, { data, layout, meta: { kind: "averaging" } });
  document.getElementById("averaging-note").textContent = `The ${r.ids.length} profiles nearest the joint medians of r0, θ0 and error at Θ = ${fmt(r.asterism_arcmin)}′, averaged cumulatively: the mean profile of the first N, and the median of the first N each normalised by its own ΣJ (rescaled to ΣJ = ${r.reference_total_cn2dh.toExponential(2)} m^1/3).`;
}

async function drawCompression(ctx) {
  const { app } = ctx;
  const r = await ctx.analysis(`/databases/${enc(app.current.dbId)}/compression?asterism=${app.state.a}`);
  const n = r.n_layers;
  const pct = r.percentiles_nm ?? {};
  const shades = ["#6baed6", "#2171b5", "#08306b"];
  const keys = Object.keys(pct);
  const data = keys.map((q, i) => ({
    type: "scatter", mode: "lines+markers", name: `${q} % of the sample, compressed`, legendgroup: q, x: n, y: pct[q],
    line: { color: shades[i % 3], width: 2 }, marker: { size: 6 },
  }));
  (r.full_nm ?? []).forEach((v, i) => data.push({
    type: "scatter", mode: "lines", name: `${keys[i] ?? ""} % uncompressed`, legendgroup: keys[i], x: [Math.min(...n), Math.max(...n)], y: [v, v],
    line: { color: shades[i % 3], dash: "dash", width: 1.2 }, hovertemplate: `uncompressed ${keys[i]} %: %{y:.0f} nm<extra></extra>`,
  }));
  const layout = baseLayout();
  layout.showlegend = true;
  layout.margin = { ...layout.margin, b: 86 };
  layout.legend = { orientation: "h", y: -0.16, x: 0 };
  // N on a log axis, ticked at the N computed
  layout.xaxis = {
    title: { text: "number of equivalent layers N", standoff: 4 }, type: "log", tickvals: n, ticktext: n.map(String),
    range: [Math.log10(Math.min(...n)) - 0.05, Math.log10(Math.max(...n)) + 0.05],
  };
  layout.yaxis = { title: { text: "total tomographic error (nm)" } };
  const div = document.getElementById("plot-compression");
  div.dataset.kind = "compression";
  await ctx.draw(div, { data, layout, meta: { kind: "compression" } });
  document.getElementById("compression-note").textContent = `10, 50 and 90 % of the error at Θ = ${fmt(r.asterism_arcmin)}′ over a seeded random sample of ${r.sample_size} of the ${r.n_database} profiles (seed ${r.seed}), each compressed to N equivalent layers (Fusco et al. 1999, ${r.method}; r0 and θ0 kept exact), with the same percentiles of the uncompressed sample dashed in the same colour.`;
}

// -- explain the selected profile ------------------------------------------------------------------

let explainKey = null;

/** What each altitude range costs the selected profile: the error with it removed and alone. */
export async function drawExplain(ctx, id) {
  const { app } = ctx;
  const b = app.current;
  const div = document.getElementById("plot-explain");
  div.dataset.kind = "explain";
  const note = document.getElementById("explain-note");
  const key = JSON.stringify([b.key, id]);
  if (explainKey === key) return;
  explainKey = key;
  const card = div.closest(".card");
  if (!id) {
    note.textContent = "Select a profile: its error is split by altitude range here.";
    document.getElementById("explain-table").replaceChildren();
    await ctx.draw(div, { data: [], layout: { ...baseLayout(), xaxis: { visible: false }, yaxis: { visible: false } }, meta: { kind: "explain" } });
    return;
  }
  card.classList.add("loading");
  card.dataset.loadingText = `computing profile ${id} without each altitude range…`;
  try {
    const r = await request(`/databases/${enc(b.dbId)}/profiles/${enc(id)}/explain`);
    if (explainKey !== key) return;
    const data = r.asterisms_arcmin.map((a, k) => ({
      type: "bar", orientation: "h", name: `Θ = ${fmt(a)}′`,
      y: r.groups.map((g) => g.label),
      x: r.groups.map((g) => (g.cost_nm2[k] === null ? null : (100 * g.cost_nm2[k]) / r.full_nm[k] ** 2)),
      customdata: r.groups.map((g) => [g.without_nm[k], g.alone_nm[k], 100 * g.cn2_share]),
      hovertemplate: `Θ = ${fmt(a)}′, %{y}: %{x:.0f} % of σ²<br>without it %{customdata[0]:.0f} nm, alone %{customdata[1]:.0f} nm<br>%{customdata[2]:.0f} % of the Cn²<extra></extra>`,
      marker: { color: ["#9ecae1", "#3b6ea8", "#08306b", "#666"][k % 4] },
    }));
    data.push({
      type: "scatter", mode: "markers", name: "share of the Cn² (%)", y: r.groups.map((g) => g.label), x: r.groups.map((g) => 100 * g.cn2_share),
      marker: { symbol: "line-ns-open", size: 18, line: { width: 2.5, color: COLOURS.selected } }, hovertemplate: "%{y}: %{x:.0f} % of the Cn²<extra></extra>",
    });
    const layout = baseLayout();
    layout.showlegend = true;
    layout.barmode = "group";
    layout.margin = { l: 78, r: 14, t: 10, b: 80 };
    layout.legend = { orientation: "h", y: -0.22, x: 0 };
    layout.xaxis = { title: { text: "σ²(full) − σ²(without the range), % of σ²(full)", standoff: 4 }, zeroline: true };
    layout.yaxis = { title: { text: "" }, autorange: "reversed" };
    await ctx.draw(div, { data, layout, meta: { kind: "explain" } });
    const ast = r.asterisms_arcmin;
    table(document.getElementById("explain-table"), ["altitudes", "Cn² share", ...ast.map((a) => `Θ = ${fmt(a)}′ without · alone (nm)`)],
      [["all", "100 %", ...r.full_nm.map((v) => `${v.toFixed(0)}`)],
        ...r.groups.map((g) => [g.label, `${(100 * g.cn2_share).toFixed(0)} %`, ...ast.map((_, k) => `${g.without_nm[k].toFixed(0)} · ${g.alone_nm[k].toFixed(0)}`)])]);
    note.textContent = `Total error of ${id} with each altitude range removed (the reconstructor knows the profile that is left) and with that range alone. The costs need not add up to 100 %: tomography couples the layers, and the noise is part of every error.`;
  } catch (err) {
    explainKey = null;
    throw err;
  } finally {
    card.classList.remove("loading");
  }
}

export { errorAxisTitle };
