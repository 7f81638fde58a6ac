// The study views' figures, from the API's answers (the dashboard's tabs and the report draw
// them alike): similar pairs, asterism scaling, averaging, compression, the explained profile.

import { COLOURS, baseLayout, fmt, keyBelow, shortName } from "./figure.js";

/** Pairs of similar r0 and θ0: the two errors of each pair at its mean r0 (GET /pairs). */
export function pairsFigure(r, a, opt = {}) {
  const x = [];
  const y = [];
  r.i.forEach((_, k) => {
    const r0 = 50 * (r.r0_i_m[k] + r.r0_j_m[k]);
    x.push(r0, r0, null);
    y.push(r.error_i_nm[k], r.error_j_nm[k], null);
  });
  const data = [
    { type: "scatter", mode: "lines", name: "pair (at their mean r0)", x, y, line: { color: "#999", width: 1.5 }, hoverinfo: "skip" },
    { type: "scatter", mode: "markers", name: "profile A (higher error)", x: r.i.map((_, k) => 100 * r.r0_i_m[k]), y: r.error_i_nm, text: r.ids_i, customdata: r.ids_i, marker: { color: COLOURS.selected, size: 8 }, hovertemplate: "%{text}<br>r0 %{x:.1f} cm<br>%{y:.0f} nm<extra></extra>" },
    { type: "scatter", mode: "markers", name: "profile B (lower error)", x: r.j.map((_, k) => 100 * r.r0_j_m[k]), y: r.error_j_nm, text: r.ids_j, customdata: r.ids_j, marker: { color: COLOURS.points, size: 8 }, hovertemplate: "%{text}<br>r0 %{x:.1f} cm<br>%{y:.0f} nm<extra></extra>" },
  ];
  const layout = baseLayout();
  layout.xaxis = { title: { text: "r0 at 500 nm (cm)", standoff: 4 } };
  layout.yaxis = { title: { text: `total tomographic error at Θ = ${fmt(a)}′ (nm)` } };
  keyBelow(layout, data, opt.width);
  return { data, layout, meta: { kind: "pairs" } };
}

const SCALING_PALETTE = ["#1b9e77", "#7b3294", "#66a61e", "#a6761d", "#666666", "#3b6ea8"];

/**
 * Error against asterism diameter with the fitted σ² = α Θ^β + σ0² dotted (GET /scaling-fit),
 * and the database's quartiles at the diameters it was built at.
 * @param {{selected?: string|null, quartiles?: {asterisms: number[], q: number[][]}}} opt
 *   q[k] = [Q1, median, Q3] at asterisms[k]
 */
export function scalingFigure(r, opt = {}) {
  const x = r.asterisms_arcmin;
  const data = [];
  const q = opt.quartiles;
  if (q && q.asterisms.length) {
    data.push({
      type: "scatter", mode: "markers", name: "database median and quartiles (Θ built)",
      x: q.asterisms, y: q.q.map((v) => v[1]),
      error_y: { type: "data", symmetric: false, array: q.q.map((v) => v[2] - v[1]), arrayminus: q.q.map((v) => v[1] - v[0]), color: "#222", thickness: 1.5, width: 6 },
      marker: { symbol: "line-ew-open", size: 14, color: "#222", line: { width: 2, color: "#222" } },
      hovertemplate: "database at %{x}′: median %{y:.0f} nm<extra></extra>",
    });
  }
  r.items.forEach((s, i) => {
    const colour = s.id === opt.selected ? COLOURS.selected : s.kind === "eso35" ? COLOURS.eso35 : SCALING_PALETTE[i % SCALING_PALETTE.length];
    const name = s.kind === "profile" ? `profile ${s.name}` : shortName(s.name);
    data.push({ type: "scatter", mode: "markers", name, legendgroup: s.id, x, y: s.total_nm, marker: { color: colour, size: 6 }, hovertemplate: `${name}: %{y:.0f} nm at %{x}′<extra></extra>` });
    data.push({ type: "scatter", mode: "lines", name: `${name} fit`, legendgroup: s.id, showlegend: false, x, y: s.model_nm, line: { color: colour, dash: "dot", width: 1.5 }, hoverinfo: "skip" });
  });
  // one key entry for the dotted lines of every profile
  data.push({ type: "scatter", mode: "lines", name: "dotted: fit σ² = α Θ^β + σ0²", x: [null], y: [null], line: { color: "#555", dash: "dot", width: 1.5 }, hoverinfo: "skip" });
  const layout = baseLayout();
  layout.xaxis = { title: { text: "asterism diameter Θ (arcmin)", standoff: 4 } };
  layout.yaxis = { title: { text: "total tomographic error (nm)" } };
  keyBelow(layout, data, opt.width);
  return { data, layout, meta: { kind: "scaling" } };
}

/** The averaging study (GET /averaging): four panels against the number of profiles averaged. */
export function averagingFigure(r, opt = {}) {
  const panels = [
    ["total_nm", "total error (nm)", 1, ".0f"],
    ["r0_m", "r0 at 500 nm (cm)", 100, ".2f"],
    ["theta0_arcsec", "θ0 at 500 nm (″)", 1, ".2f"],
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
  layout.grid = { rows: 2, columns: 2, pattern: "independent", xgap: 0.15, ygap: 0.3 };
  panels.forEach(([, label], i) => {
    const ax = i === 0 ? "" : String(i + 1);
    layout[`xaxis${ax}`] = { title: { text: "profiles averaged N", standoff: 4 } };
    layout[`yaxis${ax}`] = { title: { text: label } };
  });
  keyBelow(layout, data, opt.width);
  return { data, layout, meta: { kind: "averaging" } };
}

/**
 * Error percentiles of a sample compressed to N equivalent layers (GET /compression), the
 * uncompressed percentiles dashed, and the selected profile's own error when the answer has it.
 */
export function compressionFigure(r, opt = {}) {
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
  if (r.profile) {
    const p = r.profile;
    data.push({
      type: "scatter", mode: "lines+markers", name: `profile ${p.id}, compressed`, x: n, y: p.error_nm,
      line: { color: COLOURS.selected, width: 2.5 }, marker: { size: 7, color: COLOURS.selected },
      hovertemplate: `${p.id}, N = %{x}: %{y:.0f} nm<extra></extra>`,
    });
    data.push({
      type: "scatter", mode: "lines", name: `profile ${p.id}, uncompressed`, x: [Math.min(...n), Math.max(...n)], y: [p.full_nm, p.full_nm],
      line: { color: COLOURS.selected, dash: "dash", width: 1.2 }, hovertemplate: `${p.id} uncompressed: %{y:.0f} nm<extra></extra>`,
    });
  }
  const layout = baseLayout();
  // N on a log axis, ticked at the N computed
  layout.xaxis = {
    title: { text: "number of equivalent layers N", standoff: 4 }, type: "log", tickvals: n, ticktext: n.map(String),
    range: [Math.log10(Math.min(...n)) - 0.05, Math.log10(Math.max(...n)) + 0.05],
  };
  layout.yaxis = { title: { text: "total tomographic error (nm)" } };
  keyBelow(layout, data, opt.width);
  return { data, layout, meta: { kind: "compression" } };
}

/**
 * What each altitude range costs a profile (GET /profiles/{id}/explain): bars of σ² lost without
 * the range, the range's share of the Cn², ground at the bottom whatever the answer's order.
 */
export function explainFigure(r, opt = {}) {
  // the ranges from the ground up, by their lowest altitude
  const groups = [...r.groups].sort((g, h) => lowest(g) - lowest(h));
  const labels = groups.map((g) => g.label);
  const data = r.asterisms_arcmin.map((a, k) => ({
    type: "bar", orientation: "h", name: `Θ = ${fmt(a)}′`,
    y: labels,
    x: groups.map((g) => (g.cost_nm2[k] === null ? null : (100 * g.cost_nm2[k]) / r.full_nm[k] ** 2)),
    customdata: groups.map((g) => [g.without_nm[k], g.alone_nm[k], 100 * g.cn2_share]),
    hovertemplate: `Θ = ${fmt(a)}′, %{y}: %{x:.0f} % of σ²<br>without it %{customdata[0]:.0f} nm, alone %{customdata[1]:.0f} nm<br>%{customdata[2]:.0f} % of the Cn²<extra></extra>`,
    marker: { color: ["#9ecae1", "#3b6ea8", "#08306b", "#666"][k % 4] },
  }));
  data.push({
    type: "scatter", mode: "markers", name: "share of the Cn² (%)", y: labels, x: groups.map((g) => 100 * g.cn2_share),
    marker: { symbol: "line-ns-open", size: 18, line: { width: 2.5, color: COLOURS.selected } }, hovertemplate: "%{y}: %{x:.0f} % of the Cn²<extra></extra>",
  });
  const layout = baseLayout();
  layout.barmode = "group";
  layout.margin = { l: 78, r: 14, t: 10, b: 46 };
  layout.xaxis = { title: { text: "σ² lost without the range, % of σ²(full)", standoff: 4 }, zeroline: true };
  // categories in this order, the ground at the bottom, on every redraw
  layout.yaxis = { title: { text: "altitude range" }, type: "category", categoryorder: "array", categoryarray: labels, autorange: false, range: [-0.5, labels.length - 0.5] };
  layout.uirevision = undefined;
  keyBelow(layout, data, opt.width);
  return { data, layout, meta: { kind: "explain" } };
}

function lowest(g) {
  return Number.isFinite(g.lo_m) ? g.lo_m : 0;
}
