// Plotly figure builders. Each returns {data, layout}. On screen the card's header carries the
// title and the system; exportFigure() adds both, a key and the selected profile for a PNG.
// Layering: the 10 000 points are the first trace and SVG, so that every later trace (contour
// lines, medians, comparison markers) is drawn above them; labels are annotations, placed by
// layout.js so that none overlaps another.

import { isoLines, laneLabels, placeLabels } from "./layout.js";
import { BANDS, binCount, histogram, inUnits, quantileSorted, sortedFinite } from "./stats.js";

export const COLOURS = {
  points: "#3b6ea8",
  selected: "#e4572e",
  median: "#222222",
  eso35: "#7b3294",
  category: "#1b9e77",
  "cluster-mean": "#8c8c8c",
  "cluster-medoid": "#b08fc7",
  other: "#a6761d",
  fit: "#d95f02",
};

export const KIND_LABEL = {
  eso35: "ESO 35-layer",
  category: "category means",
  "cluster-mean": "cluster means",
  "cluster-medoid": "cluster medoids",
  other: "other",
};

/** Comparison kinds whose lines and markers carry a text label; 36 cluster labels would be clutter. */
export const LABELLED = new Set(["eso35", "category"]);

const FONT = { family: "system-ui, -apple-system, Segoe UI, Roboto, sans-serif", size: 12 };
const LABEL_SIZE = 10;
const LANE_PX = 15; // a label box is 14 px high (10 px text and its padding)

/** Short label of a comparison profile ("eso35-q1" → "ESO Q1", "category-good" → "good"). */
export function shortName(name) {
  return String(name)
    .replace(/^eso35[-_ ]?median$/i, "ESO median")
    .replace(/^eso35[-_ ]?/i, "ESO ")
    .replace(/^category[-_ ]?/i, "")
    .replace(/\bq(\d)\b/i, "Q$1");
}

/** Axis title of an error axis in the units shown. */
export function errorAxisTitle(units, what = "total tomographic error") {
  // The Strehl ratio of the tomographic error alone (Maréchal): short enough for a narrow card;
  // STREHL_NOTE says what it leaves out.
  return units in BANDS ? `Strehl in ${units}, tomography only` : `${what} (nm)`;
}

/** What a Strehl ratio of this dashboard is, and the error-budget terms it leaves out. */
export const STREHL_NOTE = "Strehl ratios are exp(−(2π σ/λ)²) (Maréchal) of the tomographic error σ alone "
  + "(its WFS-noise propagation included); fitting, aliasing, temporal (servo-lag) and the other "
  + "terms of an AO error budget are not in it, so a real system's Strehl is lower.";

/**
 * Layout of a plot whose points are WebGL (scattergl) drawn *under* its SVG layers: plotly puts
 * its WebGL canvas above the SVG, so the page's style sheet stacks the canvas below (the graph
 * div has the class "gl-under") and the SVG backgrounds are transparent, letting the points show
 * through under the grid, contour lines, markers and labels.
 */
function glUnder(layout, gl) {
  if (!gl) return layout;
  return { ...layout, paper_bgcolor: "rgba(0,0,0,0)", plot_bgcolor: "rgba(0,0,0,0)" };
}

/** The layout every figure starts from; `title` (optional) is drawn in the plot, left-aligned. */
export function baseLayout(title) {
  return {
    font: FONT,
    margin: { l: 58, r: 14, t: title ? 36 : 10, b: 46 },
    ...(title ? { title: { text: title, x: 0, xref: "paper", xanchor: "left", y: 0.98, yref: "container", font: { size: 13 } } } : {}),
    hovermode: "closest",
    showlegend: false,
    legend: { orientation: "h", yanchor: "top", y: -0.18, x: 0, font: { size: 11 } },
    paper_bgcolor: "#fff",
    plot_bgcolor: "#fbfbfd",
    uirevision: "keep", // zoom survives re-selection and redraws of the same view
    shapes: [],
    annotations: [],
  };
}

/**
 * A key at the foot of the figure (below the x-axis title) with the room it needs: its entries
 * packed into rows as plotly packs them (symbol, text and gap), counted from the names shown.
 * @param {number} width  the figure's width in px
 */
function keyBelow(layout, data, width, size = 11) {
  const names = data.filter((t) => t.showlegend !== false && t.name).map((t) => String(t.name));
  const avail = Math.max(120, (width || 700) - (layout.margin?.l ?? 58) - 10);
  let rows = names.length ? 1 : 0;
  let x = 0;
  for (const n of names) {
    // plotly's entry: a 40 px symbol, the text (wider than textBox's label estimate) and a gap
    const w = 56 + Math.ceil(n.length * size * 0.75);
    if (x > 0 && x + w > avail) {
      rows += 1;
      x = 0;
    }
    x += w;
  }
  layout.showlegend = true;
  layout.legend = { orientation: "h", yref: "container", y: 0, yanchor: "bottom", x: 0, font: { size } };
  layout.margin = { ...layout.margin, b: 52 + rows * 21 };
}

function groupByKind(comparisons) {
  const order = ["eso35", "category", "cluster-mean", "cluster-medoid"];
  const m = new Map();
  for (const c of comparisons) {
    if (!m.has(c.kind)) m.set(c.kind, []);
    m.get(c.kind).push(c);
  }
  return [...m.entries()].sort((a, b) => {
    const ia = order.indexOf(a[0]);
    const ib = order.indexOf(b[0]);
    return (ia < 0 ? 99 : ia) - (ib < 0 ? 99 : ib);
  });
}

/** Vertical lines at x = values, as one scatter trace (x, x, null, ...) from 0 to `top`. */
function verticalLines(values, names, top, style, unitText) {
  const x = [];
  const y = [];
  const text = [];
  values.forEach((v, i) => {
    if (!Number.isFinite(v)) return;
    x.push(v, v, null);
    y.push(0, top, null);
    text.push(names[i], names[i], null);
  });
  return { type: "scatter", mode: "lines", x, y, text, hovertemplate: `%{text}: %{x:${unitText}}<extra></extra>`, ...style };
}

const padRange = (lo, hi, f = 0.04) => {
  const d = (hi - lo || Math.abs(hi) || 1) * f;
  return [lo - d, hi + d];
};

function minMax(values) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const v of values) {
    if (Number.isFinite(v)) {
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
  }
  return [lo, hi];
}

/**
 * Histogram of total tomographic error (or Strehl) at one asterism, with the database median,
 * the comparison profiles as vertical lines labelled in lanes above the plot, and the log-normal
 * fit of /distribution when it is known.
 * @param {object} t  adapted table
 * @param {number} k  asterism index
 * @param {object[]} comparisons  adapted comparison profiles
 * @param {{units: string, width: number, height: number, fit?: {mu: number, sigma: number},
 *   aggregate?: object}} opt  aggregate: the server's histogram of every profile at this
 *   asterism and in these units (GET …/histograms), drawn instead of binning the table's points
 */
export function histogramFigure(t, k, comparisons, opt) {
  const units = opt.units ?? "nm";
  const values = units === "nm" ? t.total[k] : Float64Array.from(t.total[k], (v) => inUnits(v, units));
  const agg = opt.aggregate ?? null;
  const sorted = agg ? null : sortedFinite(values); // one sort for the bin count and the median
  const h = agg ? aggregateHistogram(agg) : histogram(values, binCount(sorted, true));
  const nAll = agg ? agg.n : sorted.length;
  const fmtv = units === "nm" ? ".0f" : ".3f";
  // A click on a bar selects the member whose error is nearest the bar's centre.
  const representative = agg ? agg.representative.map((id) => (id === null ? -1 : t.index.get(id) ?? -1)) : h.members.map((rows, b) => {
    let best = -1;
    let dist = Infinity;
    for (const r of rows) {
      const d = Math.abs(values[r] - h.centres[b]);
      if (d < dist) {
        dist = d;
        best = r;
      }
    }
    return best;
  });
  const top = Math.max(1, ...h.counts) * 1.1;
  const width = h.edges.length > 1 ? h.edges[1] - h.edges[0] : 1;
  const data = [{
    type: "bar",
    name: `${t.nTotal ?? t.n} profiles`,
    x: Array.from(h.centres),
    y: Array.from(h.counts),
    width: width * 0.98,
    customdata: representative,
    marker: { color: COLOURS.points, opacity: 0.75 },
    hovertemplate: `%{x:${fmtv}}: %{y} profiles<br>click to select one<extra></extra>`,
  }];
  if (opt.fit && units === "nm" && Number.isFinite(opt.fit.mu)) {
    // expected counts per bin of the fitted log-normal: n · width · pdf(x)
    const { mu, sigma } = opt.fit;
    const xs = Array.from({ length: 120 }, (_, i) => h.edges[0] + ((h.edges[h.edges.length - 1] - h.edges[0]) * i) / 119);
    const n = nAll;
    data.push({
      type: "scatter", mode: "lines", name: `log-normal fit (median ${Math.exp(mu).toFixed(0)} nm, σ_ln ${sigma.toFixed(2)})`,
      x: xs, y: xs.map((x) => (x > 0 ? (n * width * Math.exp(-((Math.log(x) - mu) ** 2) / (2 * sigma * sigma))) / (x * sigma * Math.sqrt(2 * Math.PI)) : 0)),
      line: { color: COLOURS.fit, width: 1.6 }, hoverinfo: "skip",
    });
  }
  const med = agg ? agg.median : quantileSorted(sorted, 0.5);
  data.push(verticalLines([med], [`database median ${med.toFixed(units === "nm" ? 0 : 3)}`], top, {
    name: `database median (${med.toFixed(units === "nm" ? 0 : 3)}${units === "nm" ? " nm" : ""})`,
    line: { color: COLOURS.median, width: 2, dash: "dash" },
  }, fmtv));
  const labels = [];
  for (const [kind, list] of groupByKind(comparisons)) {
    const xs = list.map((c) => inUnits(c.total[k], units));
    data.push(verticalLines(xs, list.map((c) => c.name), top, {
      name: KIND_LABEL[kind] ?? kind,
      legendgroup: kind,
      line: { color: COLOURS[kind] ?? COLOURS.other, width: LABELLED.has(kind) ? 1.6 : 1, dash: LABELLED.has(kind) ? "solid" : "dot" },
    }, fmtv));
    if (LABELLED.has(kind)) list.forEach((c, i) => Number.isFinite(xs[i]) && labels.push({ x: xs[i], text: shortName(c.name), kind }));
  }
  const layout = baseLayout();
  const [lo, hi] = minMax([h.edges[0], h.edges[h.edges.length - 1], ...labels.map((l) => l.x)]);
  const range = padRange(lo, hi, 0.03);
  const m = layout.margin;
  const plotW = Math.max(50, (opt.width || 400) - m.l - m.r);
  // Each label starts at its line, in the lowest lane above the plot where it overlaps none.
  const items = labels.map((l) => ({ px: ((l.x - range[0]) / (range[1] - range[0])) * plotW, text: l.text }));
  const lanes = laneLabels(items, LABEL_SIZE);
  const nLanes = labels.length ? Math.max(...lanes) + 1 : 0;
  layout.margin = { ...m, t: 8 + nLanes * LANE_PX };
  labels.forEach((l, i) => {
    const lift = lanes[i] * LANE_PX;
    layout.annotations.push({
      x: l.x, xref: "x", y: 1, yref: "paper", yanchor: "bottom", xanchor: "left", xshift: -1, yshift: lift,
      text: l.text, showarrow: false, font: { size: LABEL_SIZE, color: COLOURS[l.kind] },
      captureevents: false, name: `label:${l.text}`,
    });
    if (lift > 0) {
      // the line carried up to its label: sized in pixels above the plot's top, so that it ends
      // at the label's foot at any figure size (an exported PNG is taller than the card)
      layout.shapes.push({
        type: "line", xref: "x", yref: "paper", ysizemode: "pixel", yanchor: 1, x0: l.x, x1: l.x, y0: 0, y1: lift,
        line: { color: COLOURS[l.kind], width: 1 }, layer: "above", name: `leader:${l.text}`,
      });
    }
  });
  layout.xaxis = { title: { text: errorAxisTitle(units), standoff: 4 }, zeroline: false, range };
  layout.yaxis = { title: { text: "profiles" }, range: [0, top], fixedrange: true };
  layout.bargap = 0;
  return { data, layout, meta: { kind: "histogram", k, values } };
}

/** A histogram of the server (edges, counts) in the shape of stats.histogram (no members). */
function aggregateHistogram(agg) {
  const edges = Float64Array.from(agg.edges);
  const counts = Int32Array.from(agg.counts);
  const centres = Float64Array.from(counts, (_, i) => (edges[i] + edges[i + 1]) / 2);
  return { edges, centres, counts, members: [] };
}

export const DENSITY_PARAMS = {
  r0: { column: "r0_m", api: "r0_m", scale: 100, title: "r0 at 500 nm (cm)", fmt: ".1f", unit: "cm" },
  theta0: { column: "theta0_arcsec", api: "theta0_arcsec", scale: 1, title: "θ0 at 500 nm (″)", fmt: ".2f", unit: "″" },
  heff: { column: "heff_m", api: "heff_m", scale: 1 / 1000, title: "mean turbulence height h̄ (km)", fmt: ".2f", unit: "km" },
  gl: { column: "gl_fraction", api: "gl_fraction", scale: 100, title: "ground fraction below 1 km (%)", fmt: ".0f", unit: "%" },
};

/** Pixel mapping of a plot with fixed ranges (plot area w × h, y down). */
function mapper(xr, yr, w, h) {
  return {
    px: (x) => ((x - xr[0]) / (xr[1] - xr[0])) * w,
    py: (y) => (1 - (y - yr[0]) / (yr[1] - yr[0])) * h,
  };
}

/** Annotations with leader lines for labelled markers, placed by layout.placeLabels. */
function labelAnnotations(anchors, w, h, avoid = []) {
  const placed = placeLabels(anchors, { w, h, avoid });
  return anchors.map((a, i) => ({
    x: a.x, y: a.y, xref: "x", yref: "y", text: a.text, showarrow: true, arrowhead: 0, arrowwidth: 0.8,
    arrowcolor: a.colour, ax: placed[i].dx, ay: placed[i].dy, standoff: 5,
    font: { size: a.size ?? LABEL_SIZE, color: a.colour }, bgcolor: "rgba(255,255,255,0.85)", borderpad: 1,
    name: `label:${a.text}`, captureevents: false,
  }));
}

/**
 * Error against one integrated parameter at one asterism: every profile (SVG points, drawn
 * first), the 25/50/75 % highest-density contours and the medians of the API's /density, the
 * comparison profiles with labels that overlap nothing.
 * @param {object} dens  the `density` object of GET /density
 */
export function densityFigure(t, k, comparisons, dens, opt) {
  const units = opt.units ?? "nm";
  const par = DENSITY_PARAMS[opt.x] ?? DENSITY_PARAMS.r0;
  const x = Array.from(t[par.column], (v) => v * par.scale);
  const y = Array.from(t.total[k], (v) => inUnits(v, units));
  const fy = units === "nm" ? ".0f" : ".3f";
  const data = [{
    type: opt.gl ? "scattergl" : "scatter",
    mode: "markers",
    name: t.decimated ? `${t.n} of ${t.nTotal} profiles` : `${t.n} profiles`,
    x,
    y,
    hovertext: t.ids,
    marker: { size: 3.5, color: COLOURS.points, opacity: 0.35 },
    hovertemplate: `%{hovertext}<br>${par.title.split(" (")[0]} %{x:${par.fmt}} ${par.unit}<br>%{y:${fy}}<extra></extra>`,
  }];
  const layout = baseLayout();
  // the key of the marker shapes at the foot of the figure, clear of the x-axis title
  layout.showlegend = true;
  // In columns of equal width (two, or three where the plot is wide), the rows counted here:
  // the points, the contours and medians, one entry per kind of comparison profile.
  const nKeys = 1 + (dens ? 2 : 0) + new Set(comparisons.map((c) => c.kind)).size;
  const keyW = Math.max(60, (opt.width || 600) - layout.margin.l - layout.margin.r);
  const cols = keyW >= 480 ? 3 : 2;
  const keyRows = Math.ceil(nKeys / cols);
  layout.legend = {
    orientation: "h", yref: "container", y: 0, yanchor: "bottom", x: 0, font: { size: 10 },
    // plotly adds the symbol (40 px) and a gap to entrywidth
    entrywidth: Math.floor(keyW / cols) - 48, entrywidthmode: "pixels", tracegroupgap: 0,
  };
  layout.margin = { ...layout.margin, t: 12, b: 50 + keyRows * 20 };
  const comps = comparisons.map((c) => ({ c, x: c[par.column] * par.scale, y: inUnits(c.total[k], units) }))
    .filter((p) => Number.isFinite(p.x) && Number.isFinite(p.y));
  const [xlo, xhi] = minMax([...x, ...comps.map((p) => p.x)]);
  const [ylo, yhi] = minMax([...y, ...comps.map((p) => p.y)]);
  const xr = padRange(xlo, xhi);
  const yr = padRange(ylo, yhi, 0.06);
  const m = layout.margin;
  const w = Math.max(60, (opt.width || 600) - m.l - m.r);
  const h = Math.max(60, (opt.height || 400) - m.t - m.b);
  const map = mapper(xr, yr, w, h);
  const avoid = [];
  const contourLabels = [];
  if (dens) {
    // Grid nodes at the bin centres of the API's smoothed histogram; the contour at fraction f
    // bounds the region {density ≥ levels[f]}, which holds the fraction f of the profiles.
    const cx = dens.x_edges.slice(1).map((e, i) => ((e + dens.x_edges[i]) / 2) * par.scale);
    const cyNm = dens.y_edges_nm.slice(1).map((e, i) => (e + dens.y_edges_nm[i]) / 2);
    // solid lines (a dash pattern would break them up where the points are dense), told apart
    // by their labels and widths
    const styles = { 0.25: [2.2, "solid"], 0.5: [1.7, "solid"], 0.75: [1.3, "solid"] };
    for (const [f, level] of Object.entries(dens.levels).sort((a, b) => Number(a[0]) - Number(b[0]))) {
      const line = isoLines(cx, cyNm, dens.density, level);
      const ly = line.y.map((v) => (v === null ? null : inUnits(v, units)));
      const pct = Math.round(Number(f) * 100);
      const [wdt, dash] = styles[f] ?? [1.3, "solid"];
      data.push({
        type: "scatter", mode: "lines", name: `${pct} % of profiles (highest density)`, legendgroup: "contours",
        x: line.x, y: ly, line: { color: "#222", width: wdt, dash }, hoverinfo: "skip", showlegend: false,
      });
      // label at the line's rightmost point
      let best = -1;
      line.x.forEach((v, i) => { if (v !== null && (best < 0 || v > line.x[best])) best = i; });
      if (best >= 0) contourLabels.push({ x: line.x[best], y: ly[best], text: `${pct} %` });
    }
    // one key entry for the three contours (their labels tell them apart)
    data.push({
      type: "scatter", mode: "lines", name: "contours 25/50/75 %", legendgroup: "contours-key", x: [null], y: [null],
      line: { color: "#222", width: 1.7 }, hoverinfo: "skip",
    });
    data.push({
      type: "scatter", mode: "markers", name: "database medians", x: [dens.x_median * par.scale], y: [inUnits(dens.y_median_nm, units)],
      marker: { symbol: "x-thin", size: 14, line: { width: 2.5, color: COLOURS.median } },
      hovertemplate: `median ${par.title.split(" (")[0]} %{x:${par.fmt}} ${par.unit}, median error %{y:${fy}}<extra></extra>`,
    });
    const mx = map.px(dens.x_median * par.scale);
    const my = map.py(inUnits(dens.y_median_nm, units));
    avoid.push({ x0: mx - 8, y0: my - 8, x1: mx + 8, y1: my + 8 });
  }
  const anchors = [];
  for (const [kind, list] of groupByKind(comps.map((p) => p.c))) {
    const pts = comps.filter((p) => p.c.kind === kind);
    data.push({
      type: "scatter",
      mode: "markers",
      name: KIND_LABEL[kind] ?? kind,
      x: pts.map((p) => p.x),
      y: pts.map((p) => p.y),
      text: list.map((c) => c.name),
      customdata: list.map((c) => c.name),
      marker: { size: LABELLED.has(kind) ? 10 : 7, color: COLOURS[kind] ?? COLOURS.other, symbol: kind === "eso35" ? "diamond" : kind === "category" ? "square" : kind === "cluster-medoid" ? "triangle-up" : "circle", line: { width: 1, color: "#fff" } },
      hovertemplate: `%{text}<br>%{x:${par.fmt}} ${par.unit}<br>%{y:${fy}}<br>click to overlay on the profile plot<extra></extra>`,
    });
    if (LABELLED.has(kind)) {
      for (const p of pts) anchors.push({ x: p.x, y: p.y, px: map.px(p.x), py: map.py(p.y), text: shortName(p.c.name), colour: COLOURS[kind] });
    } else {
      // no label covers an unlabelled marker either
      for (const p of pts) avoid.push({ x0: map.px(p.x) - 5, y0: map.py(p.y) - 5, x1: map.px(p.x) + 5, y1: map.py(p.y) + 5 });
    }
  }
  if (opt.colourScale && dens) {
    // the API's smoothed density as a colour scale: each point coloured by the density of its cell
    const ix = (v) => binIndex(dens.x_edges, v / par.scale);
    const iy = (v) => binIndex(dens.y_edges_nm, v);
    data[0].marker = {
      ...data[0].marker, opacity: 0.8, size: 5,
      color: x.map((xv, i) => { const a = ix(xv); const b = iy(t.total[k][i]); return a < 0 || b < 0 ? 0 : dens.density[a][b]; }),
      colorscale: "Viridis", showscale: true,
      colorbar: { title: { text: "smoothed density<br>(profiles per bin)", side: "right" }, thickness: 12, len: 0.9 },
    };
    layout.margin.r = 90;
  }
  // the contour labels first: nearest their line's right end
  const contourAnchors = contourLabels.map((l) => ({ ...l, px: map.px(l.x), py: map.py(l.y), colour: "#222" }));
  const labelled = [...contourAnchors, ...anchors];
  layout.annotations.push(...labelAnnotations(labelled, w, h, avoid));
  layout.xaxis = { title: { text: par.title, standoff: 4 }, zeroline: false, range: xr };
  layout.yaxis = { title: { text: errorAxisTitle(units) }, zeroline: false, range: yr };
  // what relabel() needs to place the labels again clear of the selected profile's ring
  const labels = { anchors: labelled, w, h, avoid, xr, yr, annotations: JSON.parse(JSON.stringify(layout.annotations)) };
  return { data, layout: glUnder(layout, opt.gl), meta: { kind: "density", k, x: par, gl: Boolean(opt.gl), labels } };
}

function binIndex(edges, v) {
  if (!(v >= edges[0] && v <= edges[edges.length - 1])) return -1;
  let lo = 0;
  let hi = edges.length - 1;
  while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (edges[mid] <= v) lo = mid; else hi = mid; }
  return lo;
}

/**
 * The annotations of a figure with its marker labels placed again so that none sits under the
 * selected profile's ring (the ring is HTML over the plot: a label under it could not be read).
 * @param {object} fig  {layout, meta} of a figure with meta.labels (densityFigure)
 * @param {{x: number, y: number}|null} sel  the selected profile in data coordinates
 * @returns {object[]|null} the new annotations, or null when nothing needs to move
 */
export function relabel(fig, sel) {
  const L = fig.meta?.labels;
  if (!L || !sel || !Number.isFinite(sel.x) || !Number.isFinite(sel.y)) return null;
  const map = mapper(L.xr, L.yr, L.w, L.h);
  const px = map.px(sel.x);
  const py = map.py(sel.y);
  const ring = { x0: px - 14, y0: py - 14, x1: px + 14, y1: py + 14 };
  const others = L.annotations.filter((a) => !String(a.name ?? "").startsWith("label:"));
  return [...others, ...labelAnnotations(L.anchors, L.w, L.h, [...L.avoid, ring])];
}

/**
 * Percentile of each profile at asterism a against b (the API's /percentiles), with the diagonal
 * and the profiles that move most (the API's movers) named by labels that overlap nothing.
 */
export function percentileFigure(t, shift, opt) {
  const x = shift.percentile_a;
  const y = shift.percentile_b;
  const a = shift.asterism_a_arcmin;
  const b = shift.asterism_b_arcmin;
  const data = [
    {
      type: opt.gl ? "scattergl" : "scatter", mode: "markers", name: `${t.n} profiles`, x, y, hovertext: t.ids,
      marker: { size: 3.5, color: COLOURS.points, opacity: 0.4 },
      hovertemplate: `%{hovertext}<br>%{x:.1f} % at ${fmt(a)}′<br>%{y:.1f} % at ${fmt(b)}′<extra></extra>`,
    },
    { type: "scatter", mode: "lines", name: "same percentile", x: [0, 100], y: [0, 100], line: { color: "#777", dash: "dash", width: 1 }, hoverinfo: "skip" },
  ];
  const mv = shift.movers ?? { index: [], id: [] };
  // Profiles that moved by less than half a percentile point are not named: with the same
  // asterism on both axes nothing moves.
  const named = mv.index.map((row, i) => ({ row, id: mv.id?.[i] ?? t.ids[row], pa: mv.percentile_a[i], pb: mv.percentile_b[i] }))
    .filter((p) => Math.abs(p.pb - p.pa) >= 0.5);
  data.push({
    type: "scatter", mode: "markers", name: "moved most", x: named.map((p) => p.pa), y: named.map((p) => p.pb),
    text: named.map((p) => p.id), customdata: named.map((p) => p.row),
    marker: { size: 8, color: COLOURS.other, line: { width: 1, color: "#fff" } },
    hovertemplate: "%{text}: %{x:.1f} % → %{y:.1f} %<extra></extra>",
  });
  const layout = baseLayout();
  const m = layout.margin;
  const side = Math.max(60, Math.min((opt.width || 500) - m.l - m.r, (opt.height || 400) - m.t - m.b));
  const map = mapper([-2, 102], [-2, 102], side, side);
  const anchors = named.map((p) => ({ x: p.pa, y: p.pb, px: map.px(p.pa), py: map.py(p.pb), text: p.id, colour: "#6b4a12" }));
  layout.annotations.push(...labelAnnotations(anchors, side, side));
  layout.xaxis = { title: { text: `percentile of error at Θ = ${fmt(a)}′`, standoff: 4 }, range: [-2, 102], constrain: "domain", zeroline: false };
  layout.yaxis = { title: { text: `percentile of error at Θ = ${fmt(b)}′` }, range: [-2, 102], scaleanchor: "x", scaleratio: 1, constrain: "domain", zeroline: false };
  if (Math.abs(a - b) < 1e-9) {
    const why = opt.nAsterisms > 1 ? "choose two different asterisms to compare" : "this system has one asterism:<br>nothing to compare";
    layout.annotations.push({ text: `Same asterism on both axes:<br>${why}`, x: 50, y: 8, showarrow: false, font: { size: 12, color: "#555" }, bgcolor: "rgba(255,255,255,0.9)", name: "note" });
  } else if (!named.length) {
    layout.annotations.push({ text: "no profile moves by half<br>a percentile point or more", x: 50, y: 8, showarrow: false, font: { size: 12, color: "#555" }, name: "note" });
  }
  return { data, layout: glUnder(layout, opt.gl), meta: { kind: "percentiles", gl: Boolean(opt.gl) } };
}

/**
 * Thickness of each layer of a profile: half the distance to its neighbours (one neighbour at
 * either end). A profile of 35 layers and one of 100 have layers of different thickness, so their
 * Cn²dh cannot be compared: their Cn² per unit altitude, Cn²dh / Δh, can.
 */
export function layerThickness(heights) {
  const n = heights.length;
  if (n < 2) return heights.map(() => NaN);
  return heights.map((h, i) => {
    const lo = i > 0 ? heights[i - 1] : h - (heights[1] - h);
    const hi = i < n - 1 ? heights[i + 1] : h + (h - heights[n - 2]);
    return Math.abs(hi - lo) / 2;
  });
}

/**
 * Cn² per unit altitude (Cn²dh over each layer's thickness, log x) against altitude of the
 * selected profile, with optional overlays on their own layer grids.
 * @param {{label: string, heights_m: number[], cn2dh: number[], colour: string, dash?: string}[]} profiles
 */
export function profileFigure(profiles, opt = {}) {
  const perMetre = profiles.map((p) => {
    const dh = layerThickness(p.heights_m);
    return p.cn2dh.map((v, i) => (v > 0 && dh[i] > 0 ? v / dh[i] : null));
  });
  const data = profiles.map((p, k) => ({
    type: "scatter",
    mode: "lines+markers",
    name: `${p.label} (${p.heights_m.length} layers)`,
    // Empty bins cannot sit on a log axis: leave gaps rather than invent a floor.
    x: perMetre[k],
    y: p.heights_m.map((h) => h / 1000),
    customdata: p.cn2dh,
    line: { color: p.colour, width: p.width ?? 2, dash: p.dash ?? "solid", shape: "linear" },
    marker: { size: p.markerSize ?? 4, color: p.colour },
    connectgaps: false,
    hovertemplate: "%{y:.2f} km: Cn² %{x:.2e} m^-2/3 (Cn²dh %{customdata:.2e} m^1/3)<extra>" + p.label + "</extra>",
  }));
  const layout = baseLayout();
  keyBelow(layout, data, opt.width);
  // Every layer of the shown profiles on the axis, down to nine decades below the strongest
  // (weaker bins carry nothing that matters for the error).
  const positive = perMetre.flatMap((v) => v.filter((x) => x > 0));
  const peak = Math.max(0, ...positive);
  const floor = positive.length ? Math.max(Math.min(...positive), peak * 1e-9) : 0;
  // With nothing to draw yet, the span of a typical measured profile rather than plotly's
  // default of seven empty decades.
  const range = peak > 0 ? [Math.log10(floor) - 0.3, Math.log10(peak) + 0.3] : [-20, -15];
  layout.xaxis = { type: "log", title: { text: "Cn² per unit altitude, Cn²dh / Δh (m^-2/3)", standoff: 4 }, exponentformat: "power", range };
  layout.yaxis = { title: { text: "altitude above the telescope (km)" }, rangemode: "tozero", range: peak > 0 ? undefined : [0, 25] };
  layout.uirevision = undefined;
  return { data, layout, meta: { kind: "profile" } };
}

// Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7): the normal CDF of the log-normal fit.
function erf(x) {
  const s = Math.sign(x);
  const a = Math.abs(x);
  const t = 1 / (1 + 0.3275911 * a);
  const y = 1 - ((((1.061405429 * t - 1.453152027) * t + 1.421413741) * t - 0.284496736) * t + 0.254829592) * t * Math.exp(-a * a);
  return s * y;
}

const DASHES = ["solid", "dash", "dot", "dashdot"];
// asterism colours clear of the ESO (purple) and category (green) markers
const AST_COLOURS = ["#3b6ea8", "#d95f02", "#444444", "#a6761d", "#66a61e"];

/**
 * Cumulative distribution of the error at every asterism (the share of profiles at or below a
 * value), the log-normal fits of /distribution dashed, the ESO and category profiles marked.
 */
export function cumulativeFigure(t, comparisons, fits, opt) {
  const units = opt.units ?? "nm";
  const data = [];
  t.asterisms.forEach((a, k) => {
    const v = sortedFinite(units === "nm" ? t.total[k] : Float64Array.from(t.total[k], (e) => inUnits(e, units)));
    const n = v.length;
    const colour = AST_COLOURS[k % AST_COLOURS.length];
    data.push({
      type: "scatter", mode: "lines", name: `Θ = ${fmt(a)}′ (${n} profiles)`, legendgroup: `a${k}`,
      x: Array.from(v), y: Array.from(v, (_, i) => (100 * (i + 0.5)) / n), line: { color: colour, width: 2, shape: "hv" },
      hovertemplate: `Θ = ${fmt(a)}′: %{y:.1f} % at or below %{x:${units === "nm" ? ".0f" : ".3f"}}<extra></extra>`,
    });
    const f = fits?.[k];
    if (f && Number.isFinite(f.mu) && n > 1) {
      const xs = Array.from({ length: 100 }, (_, i) => v[0] + ((v[n - 1] - v[0]) * i) / 99);
      const cdfNm = (e) => 50 * (1 + erf((Math.log(e) - f.mu) / (f.sigma * Math.SQRT2)));
      // in Strehl units the share at or below S is the share of errors at or above σ(S)
      const lam = BANDS[units];
      const y = units === "nm" ? xs.map(cdfNm)
        : xs.map((st) => (st > 0 && st < 1 ? 100 - cdfNm((lam / (2 * Math.PI)) * Math.sqrt(-Math.log(st))) : null));
      data.push({
        type: "scatter", mode: "lines", name: "log-normal fits (dashed)", legendgroup: `a${k}`, showlegend: k === 0,
        x: xs, y, line: { color: colour, width: 1.2, dash: "dash" }, hoverinfo: "skip",
      });
    }
    for (const [kind, list] of groupByKind(comparisons.filter((c) => LABELLED.has(c.kind)))) {
      const xs = list.map((c) => inUnits(c.total[k], units));
      const ys = xs.map((x) => {
        let lo = 0;
        let hi = n;
        while (lo < hi) { const mid = (lo + hi) >> 1; if (v[mid] <= x) lo = mid + 1; else hi = mid; }
        return (100 * lo) / n;
      });
      data.push({
        type: "scatter", mode: "markers", name: KIND_LABEL[kind], legendgroup: kind, showlegend: k === 0,
        x: xs, y: ys, text: list.map((c) => c.name),
        marker: { size: 8, color: COLOURS[kind], symbol: kind === "eso35" ? "diamond" : "square", line: { width: 1, color: "#fff" } },
        hovertemplate: `%{text} at Θ = ${fmt(a)}′: %{x:${units === "nm" ? ".0f" : ".3f"}}, %{y:.0f} % of profiles below<extra></extra>`,
      });
    }
  });
  const layout = baseLayout();
  keyBelow(layout, data, opt.width);
  layout.xaxis = { title: { text: errorAxisTitle(units), standoff: 4 }, zeroline: false };
  layout.yaxis = { title: { text: "profiles at or below (%)" }, range: [0, 100] };
  return { data, layout, meta: { kind: "cumulative" } };
}

/**
 * A figure as a PNG or the report wants it: the title and system line as a plotly title with
 * room above the plot, a key of every trace at the foot of the figure, and the selected profile
 * as a trace (on screen it is an HTML marker).
 * @param {{data: object[], layout: object}} fig
 * @param {{title: string, subtitle?: string, width?: number, selected?: {kind: string, x: number, y?: number, label: string}}} what  width: of the image (1100 px)
 */
export function titledFigure(fig, what) {
  const data = fig.data.map((tr) => ({ ...tr }));
  const layout = JSON.parse(JSON.stringify(fig.layout));
  const s = what.selected;
  if (s && Number.isFinite(s.x)) {
    if (s.kind === "line") {
      const top = layout.yaxis?.range?.[1] ?? Math.max(...(data[0].y ?? [1]));
      data.push({ type: "scatter", mode: "lines", name: `selected: ${s.label}`, x: [s.x, s.x], y: [0, top], line: { color: COLOURS.selected, width: 2.5 } });
    } else {
      data.push({ type: "scatter", mode: "markers", name: `selected: ${s.label}`, x: [s.x], y: [s.y], marker: { symbol: "circle-open", size: 16, color: COLOURS.selected, line: { width: 3, color: COLOURS.selected } } });
    }
  }
  layout.paper_bgcolor = "#fff";
  layout.plot_bgcolor = "#fbfbfd";
  const extraTop = 66;
  // the title's top 14 px below the image's edge (two lines: plotly anchors the first baseline)
  const sub = what.subtitle ? `<br><sup>${what.subtitle}</sup>` : "";
  layout.title = { text: `${what.title}${sub}`, x: 0.01, xanchor: "left", y: 1, yanchor: "top", yref: "container", pad: { t: 32 }, font: { size: 15 } };
  layout.margin = { ...(layout.margin ?? {}), t: (layout.margin?.t ?? 10) + extraTop };
  // the key at the foot of the image, below the x-axis title, for the image's width
  keyBelow(layout, data, what.width ?? 1100);
  return { data, layout };
}

/** The figure of a drawn graph div as a PNG wants it (see titledFigure). */
export function exportFigure(div, what) {
  return titledFigure({ data: div.data, layout: div.layout }, what);
}

// -- the study views' figures, from the API's answers (the report draws them too) --------------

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

export function fmt(a) {
  return Number(a).toLocaleString("en", { maximumFractionDigits: 3 });
}

export const WINDOW_TRACE = "every profile in this window";

/**
 * Of a large database, whose density plot shows a subset of the points: on a zoom, every
 * profile inside the window (GET …/points) drawn as one more trace; removed on a reset.
 * @param {HTMLElement} div  the density plot
 * @param {() => ({t: object, k: number, x: string, units: string,
 *   points: (query: string) => Promise<object>} | null)} context  what the plot shows now
 */
export function bindWindowPoints(div, context) {
  if (div.dataset.windowBound) return;
  div.dataset.windowBound = "true";
  div.on("plotly_relayout", async (ev) => {
    const ctx = context();
    if (!ctx || !ctx.t.decimated) return;
    const old = () => (div.data ?? []).findIndex((tr) => String(tr.name ?? "").startsWith(WINDOW_TRACE));
    const xr = ev["xaxis.range[0]"] !== undefined ? [ev["xaxis.range[0]"], ev["xaxis.range[1]"]] : ev["xaxis.range"];
    const yr = ev["yaxis.range[0]"] !== undefined ? [ev["yaxis.range[0]"], ev["yaxis.range[1]"]] : ev["yaxis.range"];
    if (!xr || !yr) {
      if (ev["xaxis.autorange"] && old() >= 0) await Plotly.deleteTraces(div, old());
      return;
    }
    const par = DENSITY_PARAMS[ctx.x] ?? DENSITY_PARAMS.r0;
    // the error axis in nm: a Strehl ratio S is exp(-(2π σ/λ)²), decreasing in σ
    const toNm = (v) => (ctx.units in BANDS ? (BANDS[ctx.units] / (2 * Math.PI)) * Math.sqrt(-Math.log(Math.min(1, Math.max(1e-300, v)))) : v);
    const [e0, e1] = [toNm(yr[0]), toNm(yr[1])].sort((a, b) => a - b);
    const a = ctx.t.asterisms[ctx.k];
    const q = `asterism=${a}&x=${par.api}&x_min=${Math.min(...xr) / par.scale}&x_max=${Math.max(...xr) / par.scale}&y_min=${e0}&y_max=${e1}`;
    const r = await ctx.points(q);
    const key = Object.keys(r.total_nm).find((s) => Math.abs(Number(s) - a) < 1e-9);
    const trace = {
      type: "scattergl", mode: "markers",
      name: `${WINDOW_TRACE} (${r.n_points}${r.decimated ? ", a stratified subset" : ""})`,
      x: r[par.column].map((v) => v * par.scale),
      y: r.total_nm[key].map((v) => inUnits(v, ctx.units)),
      hovertext: r.ids,
      marker: { size: 4, color: COLOURS.points, opacity: 0.6 },
      hovertemplate: "%{hovertext}<extra></extra>",
    };
    if (old() >= 0) await Plotly.deleteTraces(div, old());
    await Plotly.addTraces(div, trace);
  });
}
