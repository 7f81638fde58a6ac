// What every figure shares: the colours, the fonts, the base layout, the key at the foot, the
// vertical lines of the comparison profiles, the number format, and the export of a figure with
// its title (a PNG, the report). The builders are in plots.js (the distributions) and
// studyfigures.js (the study views).

import { BANDS } from "./stats.js";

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
export const LABEL_SIZE = 10;
export const LANE_PX = 15; // a label box is 14 px high (10 px text and its padding)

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
export function glUnder(layout, gl) {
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
export function keyBelow(layout, data, width, size = 11) {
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

export function groupByKind(comparisons) {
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
export function verticalLines(values, names, top, style, unitText) {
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

export const padRange = (lo, hi, f = 0.04) => {
  const d = (hi - lo || Math.abs(hi) || 1) * f;
  return [lo - d, hi + d];
};


export function fmt(a) {
  return Number(a).toLocaleString("en", { maximumFractionDigits: 3 });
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
