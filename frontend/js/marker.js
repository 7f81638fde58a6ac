// The selected profile drawn as an HTML element over a plot: a ring on scatter plots, a vertical
// line on histograms. Moving it costs nothing, whereas changing a Plotly shape makes Plotly redraw
// every point of an SVG scatter (hundreds of milliseconds at 10 000 points). It follows the axes
// on every redraw, zoom and resize.

const bound = new WeakSet();

/**
 * Put (or move, or hide with `null`) the selection marker of a plot.
 * @param {HTMLElement} div  a Plotly graph div inside a positioned card
 * @param {{kind: "ring"|"line", x: number, y?: number, label: string} | null} spec  data coordinates
 */
export function setMarker(div, spec) {
  div._selection = spec;
  if (!bound.has(div)) {
    bound.add(div);
    const again = () => place(div);
    div.on("plotly_afterplot", again);
    div.on("plotly_relayout", again);
  }
  place(div);
}

function element(div) {
  let el = div._markerEl;
  if (!el || !el.isConnected) {
    el = document.createElement("div");
    el.className = "selection-marker";
    el.setAttribute("aria-hidden", "true");
    const label = document.createElement("span");
    el.append(label);
    div.parentElement.append(el);
    div._markerEl = el;
  }
  return el;
}

function place(div) {
  const spec = div._selection;
  const el = element(div);
  const L = div._fullLayout;
  if (!spec || !L || !L.xaxis || !Number.isFinite(spec.x)) {
    el.hidden = true;
    return;
  }
  const xa = L.xaxis;
  const ya = L.yaxis;
  const px = xa._offset + xa.c2p(spec.x);
  const inX = px >= xa._offset - 1 && px <= xa._offset + xa._length + 1;
  // offsets of the graph div inside its card, where the marker lives
  const left = div.offsetLeft + px;
  el.classList.toggle("line", spec.kind === "line");
  el.classList.toggle("ring", spec.kind !== "line");
  el.querySelector("span").textContent = spec.label;
  if (spec.kind === "line") {
    el.style.left = `${left}px`;
    el.style.top = `${div.offsetTop + ya._offset}px`;
    el.style.height = `${ya._length}px`;
    el.hidden = !inX;
    return;
  }
  const py = ya._offset + ya.c2p(spec.y);
  const inY = Number.isFinite(py) && py >= ya._offset - 1 && py <= ya._offset + ya._length + 1;
  el.style.left = `${left}px`;
  el.style.top = `${div.offsetTop + py}px`;
  el.style.height = "";
  el.hidden = !(inX && inY);
}
