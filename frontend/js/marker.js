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
    // the label right of the line, or left of it where it would run past the plot's right edge
    const span = el.querySelector("span");
    span.style.left = "";
    span.style.right = "";
    if (inX && px + 4 + span.offsetWidth > xa._offset + xa._length) {
      span.style.left = "auto";
      span.style.right = "4px";
    }
    return;
  }
  const py = ya._offset + ya.c2p(spec.y);
  const inY = Number.isFinite(py) && py >= ya._offset - 1 && py <= ya._offset + ya._length + 1;
  el.style.left = `${left}px`;
  el.style.top = `${div.offsetTop + py}px`;
  el.style.height = "";
  el.hidden = !(inX && inY);
  if (!el.hidden) placeLabel(div, el);
}

/** The ring's label in the first of eight places around it that overlaps no plot label. */
function placeLabel(div, el) {
  const span = el.querySelector("span");
  const taken = [...div.querySelectorAll(".annotation-text-g")].map((g) => g.getBoundingClientRect());
  const plot = div.getBoundingClientRect();
  const places = [[12, -20], [12, 6], [-12, -20], [-12, 6], [0, -30], [0, 16], [24, -7], [-24, -7]];
  const ring = el.getBoundingClientRect();
  const cx = ring.left + ring.width / 2;
  const cy = ring.top + ring.height / 2;
  let fallback = null;
  for (const [dx, dy] of places) {
    span.style.left = "0px";
    span.style.top = "0px";
    const w = span.offsetWidth;
    const h = span.offsetHeight;
    const x0 = dx >= 0 ? cx + dx : cx + dx - w;
    const box = { left: dx === 0 ? cx - w / 2 : x0, top: cy + dy, width: w, height: h };
    box.right = box.left + w;
    box.bottom = box.top + h;
    const clash = taken.some((t) => box.left < t.right && t.left < box.right && box.top < t.bottom && t.top < box.bottom);
    const inside = box.left >= plot.left && box.right <= plot.right && box.top >= plot.top && box.bottom <= plot.bottom;
    if (inside && !clash) {
      span.style.left = `${box.left - ring.left}px`;
      span.style.top = `${box.top - ring.top}px`;
      return;
    }
    if (inside && !fallback) fallback = box;
  }
  // crowded: inside the plot at least
  span.style.left = fallback ? `${fallback.left - ring.left}px` : "16px";
  span.style.top = fallback ? `${fallback.top - ring.top}px` : "-16px";
}
