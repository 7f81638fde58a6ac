// Plotly figure builders. Each returns {data, layout}. The selected profile is not part of the
// figures: marker.js draws it over them, so a re-selection never redraws 10 000 points.

import { densityMass, histogram, binCount, quantile, quantileSorted, sortedFinite } from "./stats.js";

export const COLOURS = {
  points: "#3b6ea8",
  selected: "#e4572e",
  median: "#222222",
  eso35: "#7b3294",
  category: "#1b9e77",
  "cluster-mean": "#8c8c8c",
  "cluster-medoid": "#c2a5cf",
  other: "#a6761d",
};

const KIND_LABEL = {
  eso35: "ESO 35-layer",
  category: "category means",
  "cluster-mean": "cluster means",
  "cluster-medoid": "cluster medoids",
  other: "other",
};

/** Comparison kinds whose lines carry a text label; the 36 cluster lines would only be clutter. */
const LABELLED = new Set(["eso35", "category"]);

const FONT = { family: "system-ui, -apple-system, Segoe UI, Roboto, sans-serif", size: 12 };

/** Title on two lines: what is plotted, then (smaller) the system it is for. */
export function baseLayout(title, systemTag = "") {
  const text = systemTag ? `${title}<br><sup>${systemTag}</sup>` : title;
  return {
    title: { text, font: { size: 14 }, x: 0.01, xanchor: "left", y: 0.97, yanchor: "top" },
    font: FONT,
    margin: { l: 60, r: 20, t: 58, b: 100 },
    hovermode: "closest",
    showlegend: true,
    legend: { orientation: "h", yanchor: "top", y: -0.2, font: { size: 11 } },
    paper_bgcolor: "#fff",
    plot_bgcolor: "#fbfbfd",
    uirevision: "keep", // zoom survives re-selection and redraws of the same view
    shapes: [],
    annotations: [],
  };
}

/** Vertical lines at x = values, as one scatter trace (x, x, null, ...) from 0 to `top`. */
function verticalLines(values, names, top, style) {
  const x = [];
  const y = [];
  const text = [];
  values.forEach((v, i) => {
    if (!Number.isFinite(v)) return;
    x.push(v, v, null);
    y.push(0, top, null);
    text.push(names[i], names[i], null);
  });
  return { type: "scatter", mode: "lines", x, y, text, hovertemplate: "%{text}: %{x:.1f} nm<extra></extra>", ...style };
}

/**
 * Histogram of total tomographic error at one asterism, with the comparison profiles and the
 * database median as vertical lines.
 * @param {object} t  adapted table
 * @param {number} k  asterism index
 * @param {object[]} comparisons  adapted comparison profiles
 * @param {string} systemTag  which system the numbers are for
 */
export function histogramFigure(t, k, comparisons, systemTag, widthPx = 400) {
  const values = t.total[k];
  const sorted = sortedFinite(values); // one sort for the bin count and the median
  const h = histogram(values, binCount(sorted, true));
  // A click on a bar selects the member whose error is nearest the bar's centre.
  const representative = h.members.map((rows, b) => {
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
  const top = Math.max(1, ...h.counts) * 1.08;
  const width = h.edges.length > 1 ? h.edges[1] - h.edges[0] : 1;
  const data = [
    {
      type: "bar",
      name: `${t.n} profiles`,
      x: Array.from(h.centres),
      y: Array.from(h.counts),
      width: width * 0.98,
      customdata: representative,
      marker: { color: COLOURS.points, opacity: 0.75 },
      hovertemplate: "%{x:.0f} nm: %{y} profiles<br>click to select one<extra></extra>",
    },
  ];
  const med = quantileSorted(sorted, 0.5);
  data.push(
    verticalLines([med], [`database median ${med.toFixed(0)} nm`], top, {
      name: `database median (${med.toFixed(0)} nm)`,
      line: { color: COLOURS.median, width: 2, dash: "dash" },
    }),
  );
  const layout = baseLayout(`Tomographic error, Θ = ${fmt(t.asterisms[k])}′`, systemTag);
  // Narrow cards: the key is one line of HTML above the histograms instead of a legend each.
  layout.showlegend = false;
  layout.margin = { ...layout.margin, b: 48 };
  layout.xaxis = { title: { text: "total tomographic error (nm)" }, zeroline: false };
  layout.yaxis = { title: { text: "profiles" }, range: [0, top * 1.25], fixedrange: true };
  layout.bargap = 0;
  const labels = [];
  for (const [kind, list] of groupByKind(comparisons)) {
    const xs = list.map((c) => c.total[k]);
    data.push(
      verticalLines(xs, list.map((c) => c.name), top, {
        name: KIND_LABEL[kind] ?? kind,
        legendgroup: kind,
        line: { color: COLOURS[kind] ?? COLOURS.other, width: LABELLED.has(kind) ? 1.8 : 1, dash: LABELLED.has(kind) ? "solid" : "dot" },
      }),
    );
    if (LABELLED.has(kind)) list.forEach((c, i) => Number.isFinite(xs[i]) && labels.push({ x: xs[i], name: c.name, kind }));
  }
  // Rotated labels 12 px apart at least, pushed right where lines crowd (a pixel estimate from
  // the plot width; Plotly places annotations but does not keep them apart).
  const lo = h.edges[0];
  const hi = h.edges[h.edges.length - 1];
  const xmin = Math.min(lo, ...labels.map((l) => l.x));
  const xmax = Math.max(hi, ...labels.map((l) => l.x));
  const pxPerNm = Math.max(1, widthPx - 80) / Math.max(1e-9, xmax - xmin);
  labels.sort((a, b) => a.x - b.x);
  let last = -Infinity;
  for (const l of labels) {
    const px = Math.max((l.x - xmin) * pxPerNm, last + 12);
    layout.annotations.push({
      x: l.x, y: top, yref: "y", text: l.name, textangle: -90, showarrow: false,
      xanchor: "left", yanchor: "bottom", font: { size: 10, color: COLOURS[l.kind] },
      yshift: 2, xshift: px - (l.x - xmin) * pxPerNm - 5,
    });
    last = px;
  }
  return { data, layout };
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

/**
 * Error against r0 at one asterism: every profile (WebGL points), the 25/50/75 % highest-density
 * contours, the database median and the comparison profiles.
 */
export function densityFigure(t, k, comparisons, systemTag, gl) {
  const x = Array.from(t.r0_m, (v) => v * 100); // cm
  const y = Array.from(t.total[k]);
  const d = densityMass(x, y, 64);
  const data = [
    {
      type: gl ? "scattergl" : "scatter",
      mode: "markers",
      name: `${t.n} profiles`,
      x,
      y,
      hovertext: t.ids,
      marker: { size: 3.5, color: COLOURS.points, opacity: 0.35 },
      hovertemplate: "%{hovertext}<br>r0 %{x:.1f} cm<br>%{y:.0f} nm<extra></extra>",
    },
    {
      type: "contour",
      name: "25 / 50 / 75 % of profiles",
      x: Array.from(d.x),
      y: Array.from(d.y),
      z: d.mass,
      autocontour: false,
      contours: { start: 0.25, end: 0.75, size: 0.25, coloring: "lines", showlabels: true, labelformat: ".0%", labelfont: { size: 10, color: "#333" } },
      line: { width: 1.6, color: "#333", smoothing: 1 },
      colorscale: [[0, "#333"], [1, "#333"]],
      showscale: false,
      showlegend: true,
      hoverinfo: "skip",
    },
  ];
  const mx = quantile(x, 0.5);
  const my = quantile(y, 0.5);
  data.push({
    type: "scatter", mode: "markers", name: "database medians", x: [mx], y: [my],
    marker: { symbol: "x-thin", size: 14, line: { width: 2.5, color: COLOURS.median } },
    hovertemplate: "median r0 %{x:.1f} cm, median error %{y:.0f} nm<extra></extra>",
  });
  for (const [kind, list] of groupByKind(comparisons)) {
    data.push({
      type: "scatter",
      mode: LABELLED.has(kind) ? "markers+text" : "markers",
      name: KIND_LABEL[kind] ?? kind,
      x: list.map((c) => c.r0_m * 100),
      y: list.map((c) => c.total[k]),
      text: list.map((c) => c.name),
      textposition: "top center",
      textfont: { size: 10, color: COLOURS[kind] },
      marker: { size: LABELLED.has(kind) ? 9 : 6, color: COLOURS[kind] ?? COLOURS.other, symbol: kind === "eso35" ? "diamond" : kind === "category" ? "square" : "circle", line: { width: 1, color: "#fff" } },
      hovertemplate: "%{text}<br>r0 %{x:.1f} cm<br>%{y:.0f} nm<extra></extra>",
    });
  }
  const layout = baseLayout(`Error against r0, Θ = ${fmt(t.asterisms[k])}′`, systemTag);
  layout.xaxis = { title: { text: "r0 at 500 nm (cm)" }, zeroline: false };
  layout.yaxis = { title: { text: "total tomographic error (nm)" }, zeroline: false };
  return { data, layout };
}

/** Percentile of each profile at asterism a against asterism b, naming the profiles that move most. */
export function percentileFigure(t, pct, ka, kb, systemTag, gl) {
  const x = Array.from(pct[ka]);
  const y = Array.from(pct[kb]);
  const moved = x.map((v, i) => [Math.abs(v - y[i]), i]).filter((p) => Number.isFinite(p[0]));
  moved.sort((p, q) => q[0] - p[0]);
  // Profiles that moved by less than half a percentile point are not named: with the same
  // asterism on both axes nothing moves.
  const named = moved.filter((p) => p[0] >= 0.5).slice(0, 5).map((p) => p[1]);
  const data = [
    {
      type: gl ? "scattergl" : "scatter",
      mode: "markers",
      name: `${t.n} profiles`,
      x,
      y,
      hovertext: t.ids,
      marker: { size: 3.5, color: COLOURS.points, opacity: 0.4 },
      hovertemplate: "%{hovertext}<br>%{x:.1f} % at " + fmt(t.asterisms[ka]) + "′<br>%{y:.1f} % at " + fmt(t.asterisms[kb]) + "′<extra></extra>",
    },
    { type: "scatter", mode: "lines", name: "same percentile", x: [0, 100], y: [0, 100], line: { color: "#999", dash: "dash", width: 1 }, hoverinfo: "skip" },
    {
      type: "scatter",
      mode: "markers+text",
      name: "moved most",
      x: named.map((i) => x[i]),
      y: named.map((i) => y[i]),
      text: named.map((i) => t.ids[i]),
      customdata: named,
      textposition: "middle right",
      textfont: { size: 10 },
      marker: { size: 7, color: "#a6761d" },
      hovertemplate: "%{text}: %{x:.1f} % → %{y:.1f} %<extra></extra>",
    },
  ];
  const layout = baseLayout(`Percentile at ${fmt(t.asterisms[ka])}′ against ${fmt(t.asterisms[kb])}′`, systemTag);
  layout.xaxis = { title: { text: `percentile of error at Θ = ${fmt(t.asterisms[ka])}′` }, range: [-2, 102] };
  layout.yaxis = { title: { text: `percentile of error at Θ = ${fmt(t.asterisms[kb])}′` }, range: [-2, 102], scaleanchor: "x" };
  if (ka === kb) {
    const why = t.asterisms.length > 1 ? "choose two different asterisms to compare" : "this system has one asterism: nothing to compare";
    layout.annotations.push({ text: `Same asterism on both axes: ${why}`, x: 50, y: 12, showarrow: false, font: { size: 12, color: "#555" } });
  }
  return { data, layout };
}

/**
 * Cn²dh against altitude (log x) of the selected profile, with optional overlays.
 * @param {{label: string, heights_m: number[], cn2dh: number[], colour: string, dash?: string}[]} profiles
 */
export function profileFigure(profiles, title) {
  const data = profiles.map((p) => ({
    type: "scatter",
    mode: "lines+markers",
    name: p.label,
    // Empty bins cannot sit on a log axis: leave gaps rather than invent a floor.
    x: p.cn2dh.map((v) => (v > 0 ? v : null)),
    y: p.heights_m.map((h) => h / 1000),
    line: { color: p.colour, width: p.width ?? 2, dash: p.dash ?? "solid", shape: "linear" },
    marker: { size: p.markerSize ?? 4, color: p.colour },
    connectgaps: false,
    hovertemplate: "%{y:.2f} km: %{x:.2e} m^1/3<extra>" + p.label + "</extra>",
  }));
  const layout = baseLayout(title);
  // Five decades below the strongest layer: the weak background further down carries nothing
  // that matters for the error and would squash the layers that do.
  const peak = Math.max(0, ...profiles.flatMap((p) => p.cn2dh.filter((v) => v > 0)));
  // With nothing to draw yet, the span of a typical measured profile rather than plotly's
  // default of seven empty decades.
  const range = peak > 0 ? [Math.log10(peak) - 5, Math.log10(peak) + 0.3] : [-17, -12];
  layout.xaxis = { type: "log", title: { text: "Cn²dh (m^1/3)" }, exponentformat: "power", range };
  layout.yaxis = { title: { text: "altitude above the telescope (km)" }, rangemode: "tozero", range: peak > 0 ? undefined : [0, 25] };
  layout.uirevision = undefined;
  return { data, layout };
}

export function fmt(a) {
  return Number(a).toLocaleString("en", { maximumFractionDigits: 3 });
}
