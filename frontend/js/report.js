// The offline report's figures (tomoscope report): every figure drawn by the dashboard's own
// builders from the API's answers, which the report embeds as JSON, with a title and a key.
// The report inlines this module and what it imports; it is not used by the page.

import { adaptComparisons, adaptTable } from "./api.js";
import { titledFigure } from "./figure.js";
import { cumulativeFigure, densityFigure, histogramFigure, percentileFigure } from "./plots.js";
import { averagingFigure, compressionFigure, explainFigure, pairsFigure, scalingFigure } from "./studyfigures.js";

const D = JSON.parse(document.getElementById("tomoscope-data").textContent);
const t = adaptTable(D.table);
const comps = adaptComparisons(D.comparisons, t.asterisms);
const size = D.size;

const build = {
  histogram: (f) => histogramFigure(t, f.k, comps, { units: "nm", ...size, fit: f.fit }),
  cumulative: (f) => cumulativeFigure(t, comps, f.fits, { units: "nm", ...size }),
  density: (f) => densityFigure(t, f.k, comps, f.density, { units: "nm", x: f.x, ...size, gl: false, colourScale: true }),
  percentiles: (f) => percentileFigure(t, f.shift, { ...size, nAsterisms: t.asterisms.length, gl: false }),
  pairs: (f) => pairsFigure(f.pairs, f.asterism, size),
  scaling: (f) => scalingFigure(f.fit, { selected: f.selected, quartiles: f.quartiles, ...size }),
  averaging: (f) => averagingFigure(f.averaging, size),
  compression: (f) => compressionFigure(f.compression, size),
  explain: (f) => explainFigure(f.explain, size),
};

for (const f of D.figures) {
  const div = document.getElementById(f.id);
  try {
    const raw = build[f.builder](f);
    const fig = titledFigure(raw, { title: f.title, subtitle: D.subtitle, width: size.width });
    // the plot area the builder placed its labels in, with the title and the key around it
    const m0 = raw.layout.margin;
    const m1 = fig.layout.margin;
    fig.layout.width = size.width;
    fig.layout.height = size.height + (m1.t + m1.b) - (m0.t + m0.b);
    fig.layout.autosize = false;
    // eslint-disable-next-line no-await-in-loop
    await Plotly.newPlot(div, fig.data, fig.layout, { displaylogo: false, responsive: false });
    div.dataset.drawn = "true";
  } catch (err) {
    div.textContent = `this figure could not be drawn: ${err}`;
    div.dataset.failed = "true";
  }
}
document.body.dataset.ready = "true";
