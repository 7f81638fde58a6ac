// Drawing with plotly.js: loading it (served by the API from the plotly wheel under a versioned
// URL), whether WebGL traces can run, the page's one plot config and draw().

import { ApiError, request } from "./api.js";

/**
 * Whether plotly's WebGL traces can run here. They need WebGL and, since regl compiles its shaders
 * with `new Function`, a Content-Security-Policy that allows eval; otherwise the 10 000 points are
 * SVG (the same picture, several times slower to draw).
 */
export function webglAvailable() {
  try {
    // eslint-disable-next-line no-new-func
    new Function("return 0");
  } catch {
    return false;
  }
  try {
    return Boolean(document.createElement("canvas").getContext("webgl"));
  } catch {
    return false;
  }
}

export const nextFrame = () => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));

function plotConfig() {
  return {
    responsive: true,
    displaylogo: false,
    // the card's PNG button exports the figure with its title, key and selection
    modeBarButtonsToRemove: ["lasso2d", "select2d", "toImage"],
  };
}

/** Draw a figure into a plot div with the page's one plot config. */
export async function draw(div, fig) {
  div.classList.toggle("gl-under", Boolean(fig.meta?.gl));
  await Plotly.react(div, fig.data, fig.layout, plotConfig());
  // a graph drawn while its card was laid out at another width (the number of cards changed
  // with the system) takes the card's width now, not the stale one plotly measured
  const svg = div.querySelector(".main-svg");
  if (svg && Math.abs(svg.getBoundingClientRect().width - div.clientWidth) > 2) await Plotly.Plots.resize(div);
  // a key at the foot that came out taller than the room its builder counted: more room
  const key = div.querySelector(".legend")?.getBoundingClientRect();
  const xtitle = div.querySelector(".xtitle")?.getBoundingClientRect();
  if (key && xtitle && fig.layout.legend?.yref === "container" && key.top < xtitle.bottom + 2) {
    await Plotly.relayout(div, { "margin.b": (div.layout.margin?.b ?? 46) + Math.ceil(xtitle.bottom + 4 - key.top) });
  }
  div._meta = fig.meta;
  div._fig = fig;
  div.dataset.drawn = "true";
  div.closest(".card")?.classList.remove("loading");
}

function scriptLoaded(el) {
  return new Promise((resolve) => {
    el.addEventListener("load", () => resolve(true), { once: true });
    el.addEventListener("error", () => resolve(false), { once: true });
  });
}

/**
 * plotly.js: the server writes its versioned `<script defer id="plotly-js">` into the page, so it
 * downloads while the page parses. Only where that is missing (the page served by another
 * static server) or failed is the URL asked from /health.
 */
export async function loadPlotly() {
  if (window.Plotly) return;
  const tag = document.getElementById("plotly-js");
  if (tag && (await scriptLoaded(tag)) && window.Plotly) return;
  const health = await request("/health");
  const src = health.plotly_url
    ?? (health.plotly_version ? `/vendor/plotly-${health.plotly_version}.min.js` : null);
  if (!src) throw new ApiError("the server did not say where plotly.js is served (plotly_url in /health)");
  const s = document.createElement("script");
  s.src = src;
  const loaded = scriptLoaded(s);
  document.head.append(s);
  if (!(await loaded) || !window.Plotly) throw new ApiError(`cannot load plotly.js from ${src}`);
}

export function size(div) {
  // Sizes rounded to 20 px: a redraw (labels placed anew) only when the plot really changed.
  return [Math.round((div.clientWidth || 400) / 20) * 20, Math.round((div.clientHeight || 300) / 20) * 20];
}
