// The distributions' Plotly figure builders (histograms, density, percentiles, profile,
// cumulative). Each returns {data, layout}. On screen the card's header carries the title and
// the system; exportFigure() (figure.js) adds both, a key and the selected profile for a PNG.
// Layering: the 10 000 points are the first trace and SVG, so that every later trace (contour
// lines, medians, comparison markers) is drawn above them; labels are annotations, placed by
// layout.js so that none overlaps another.
// What every figure shares (colours, the base layout, the key, the export) is figure.js; the
// study views' figures are studyfigures.js.

import {
  COLOURS, KIND_LABEL, LABELLED, LABEL_SIZE, LANE_PX, baseLayout, errorAxisTitle, fmt, glUnder, groupByKind, keyBelow,
  padRange, shortName, verticalLines,
} from "./figure.js";
import { isoLines, laneLabels, placeLabels } from "./layout.js";
import { BANDS, binCount, finiteRange, histogram, inUnits, quantileSorted, sortedFinite } from "./stats.js";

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
  const [lo, hi] = finiteRange([h.edges[0], h.edges[h.edges.length - 1], ...labels.map((l) => l.x)]);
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
  const [xlo, xhi] = finiteRange([...x, ...comps.map((p) => p.x)]);
  const [ylo, yhi] = finiteRange([...y, ...comps.map((p) => p.y)]);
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
