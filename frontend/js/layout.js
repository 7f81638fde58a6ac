// Geometry for legible figures: contour lines as plain line traces (so that they can be drawn
// above the points: plotly puts its contour layer below every scatter layer), and placement of
// text labels so that no two overlap and none covers a marker or leaves the plot.

/**
 * Iso-lines of a field sampled on a grid (marching squares with linear interpolation).
 * @param {number[]} xs  node x coordinates (n_x)
 * @param {number[]} ys  node y coordinates (n_y)
 * @param {number[][]} z  z[i][j] at (xs[i], ys[j])
 * @param {number} level
 * @returns {{x: (number|null)[], y: (number|null)[]}} segments joined into polylines, null between
 */
export function isoLines(xs, ys, z, level) {
  const segs = [];
  const nx = xs.length;
  const ny = ys.length;
  const lerp = (a, b, za, zb) => a + ((level - za) / (zb - za)) * (b - a);
  // A node exactly at the level (the API's levels are quantiles of the cells' densities, so this
  // happens) gives zero-length segments in the cells that only touch it: a node at the level with
  // every neighbour below would become a "contour" of one point, which draws nothing (and could
  // carry the contour's label). Such segments are left out.
  const add = (a, b) => { if (a[0] !== b[0] || a[1] !== b[1]) segs.push([a, b]); };
  for (let i = 0; i < nx - 1; i += 1) {
    for (let j = 0; j < ny - 1; j += 1) {
      const z00 = z[i][j];
      const z10 = z[i + 1][j];
      const z11 = z[i + 1][j + 1];
      const z01 = z[i][j + 1];
      if (![z00, z10, z11, z01].every(Number.isFinite)) continue;
      const c = (z00 >= level ? 1 : 0) | (z10 >= level ? 2 : 0) | (z11 >= level ? 4 : 0) | (z01 >= level ? 8 : 0);
      if (c === 0 || c === 15) continue;
      const x0 = xs[i];
      const x1 = xs[i + 1];
      const y0 = ys[j];
      const y1 = ys[j + 1];
      const bottom = () => [lerp(x0, x1, z00, z10), y0];
      const right = () => [x1, lerp(y0, y1, z10, z11)];
      const top = () => [lerp(x0, x1, z01, z11), y1];
      const left = () => [x0, lerp(y0, y1, z00, z01)];
      const centre = (z00 + z10 + z11 + z01) / 4 >= level;
      switch (c) {
        case 1: case 14: add(left(), bottom()); break;
        case 2: case 13: add(bottom(), right()); break;
        case 3: case 12: add(left(), right()); break;
        case 4: case 11: add(right(), top()); break;
        case 6: case 9: add(bottom(), top()); break;
        case 7: case 8: add(left(), top()); break;
        case 5:
          if (centre) { add(left(), top()); add(bottom(), right()); } else { add(left(), bottom()); add(right(), top()); }
          break;
        case 10:
          if (centre) { add(left(), bottom()); add(right(), top()); } else { add(left(), top()); add(bottom(), right()); }
          break;
        default: break;
      }
    }
  }
  return chain(segs);
}

/** Join segments sharing end points into polylines (x, y with null between lines). */
function chain(segs) {
  const key = (p) => `${p[0].toPrecision(12)},${p[1].toPrecision(12)}`;
  const ends = new Map();
  segs.forEach((s, k) => {
    for (const e of [0, 1]) {
      const kk = key(s[e]);
      if (!ends.has(kk)) ends.set(kk, []);
      ends.get(kk).push(k);
    }
  });
  const used = new Uint8Array(segs.length);
  const x = [];
  const y = [];
  const next = (p) => (ends.get(key(p)) ?? []).find((k) => !used[k]);
  for (let k0 = 0; k0 < segs.length; k0 += 1) {
    if (used[k0]) continue;
    used[k0] = 1;
    const line = [segs[k0][0], segs[k0][1]];
    for (const forward of [true, false]) {
      for (;;) {
        const end = forward ? line[line.length - 1] : line[0];
        const k = next(end);
        if (k === undefined) break;
        used[k] = 1;
        const s = segs[k];
        const other = key(s[0]) === key(end) ? s[1] : s[0];
        if (forward) line.push(other);
        else line.unshift(other);
      }
    }
    for (const p of line) {
      x.push(p[0]);
      y.push(p[1]);
    }
    x.push(null);
    y.push(null);
  }
  return { x, y };
}

/** Estimated size in px of a one-line label (plotly draws no text before it is placed). */
export function textBox(text, size = 10) {
  return { w: Math.ceil(text.length * size * 0.58) + 6, h: Math.ceil(size * 1.4) + 2 };
}

const intersects = (a, b) => a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1;

/**
 * Place labels next to anchors (pixel coordinates inside a plot of size w × h, y down) so that
 * no label overlaps another label, an anchor or a keep-out box, nor leaves the plot: each tries
 * offsets on rings of growing radius in eight directions and takes the first free one (the one
 * with least overlap when none is free).
 * @param {{px: number, py: number, text: string, size?: number}[]} anchors
 * @param {{w: number, h: number, avoid?: {x0,y0,x1,y1}[], markerRadius?: number}} area
 * @returns {{dx: number, dy: number, box: {x0,y0,x1,y1}}[]} label centre offsets from the anchor
 */
export function placeLabels(anchors, area) {
  const r0 = area.markerRadius ?? 6;
  const taken = [...(area.avoid ?? [])];
  for (const a of anchors) taken.push({ x0: a.px - r0, y0: a.py - r0, x1: a.px + r0, y1: a.py + r0 });
  const dirs = [[1, -1], [1, 1], [-1, -1], [-1, 1], [0, -1], [0, 1], [1, 0], [-1, 0]];
  const radii = [14, 24, 36, 50, 66, 84, 104];
  const out = [];
  // Crowded anchors first: they have fewest free places.
  const order = anchors.map((a, i) => i).sort((i, j) => anchors[i].px - anchors[j].px);
  for (const i of order) {
    const a = anchors[i];
    const { w, h } = textBox(a.text, a.size ?? 10);
    let best = null;
    for (const r of radii) {
      for (const [ux, uy] of dirs) {
        const n = Math.hypot(ux, uy);
        // the label's near edge at distance r from the anchor
        const cx = a.px + (ux === 0 ? 0 : Math.sign(ux) * ((Math.abs(ux) / n) * r + w / 2));
        const cy = a.py + (uy === 0 ? 0 : Math.sign(uy) * ((Math.abs(uy) / n) * r + h / 2));
        const box = { x0: cx - w / 2, y0: cy - h / 2, x1: cx + w / 2, y1: cy + h / 2 };
        if (box.x0 < 2 || box.y0 < 2 || box.x1 > area.w - 2 || box.y1 > area.h - 2) continue;
        const hits = taken.reduce((s, t) => s + (intersects(box, t) ? 1 : 0), 0);
        if (!best || hits < best.hits) best = { hits, box, dx: cx - a.px, dy: cy - a.py };
        if (hits === 0) break;
      }
      if (best && best.hits === 0) break;
    }
    if (!best) {
      const box = { x0: a.px + 8, y0: a.py - h / 2, x1: a.px + 8 + w, y1: a.py + h / 2 };
      best = { hits: 0, box, dx: 8 + w / 2, dy: 0 };
    }
    taken.push(best.box);
    out[i] = best;
  }
  return out;
}

/**
 * Horizontal labels of vertical lines, in lanes above a plot: each label starts at its line and
 * takes the lowest lane where it overlaps no label already placed.
 * @param {{px: number, text: string}[]} items  line positions in px from the plot's left edge
 * @returns {number[]} lane of each item (0 = nearest the plot)
 */
export function laneLabels(items, size = 10) {
  const order = items.map((_, i) => i).sort((i, j) => items[i].px - items[j].px);
  const lanesEnd = [];
  const lane = [];
  for (const i of order) {
    const { w } = textBox(items[i].text, size);
    let k = lanesEnd.findIndex((end) => end + 3 <= items[i].px);
    if (k < 0) {
      k = lanesEnd.length;
      lanesEnd.push(-Infinity);
    }
    lanesEnd[k] = items[i].px + w;
    lane[i] = k;
  }
  return lane;
}
