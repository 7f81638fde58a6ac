// Statistics computed in the browser from the columnar table: percentiles, histograms, densities.
// Everything is O(n log n) or better so a 10 691-profile database stays interactive.

/**
 * The finite values of a column, sorted ascending, as a Float64Array. Typed-array sort is native
 * and numeric: ~10x faster than Array.prototype.sort with a comparator at 10 000 values, which
 * matters because the first paint sorts every error column.
 */
export function sortedFinite(values) {
  let m = 0;
  const out = new Float64Array(values.length);
  for (let i = 0; i < values.length; i += 1) {
    const v = values[i];
    if (Number.isFinite(v)) out[m++] = v;
  }
  return out.subarray(0, m).sort();
}

/** Number of elements of the ascending array `sorted` that are < v (strict) or <= v. */
function countBelow(sorted, v, inclusive) {
  let lo = 0;
  let hi = sorted.length;
  while (lo < hi) {
    const mid = (lo + hi) >> 1;
    if (sorted[mid] < v || (inclusive && sorted[mid] === v)) lo = mid + 1;
    else hi = mid;
  }
  return lo;
}

/**
 * Percentile (0-100) of each value within its own column: the mid-rank definition
 * 100 (rank - 0.5) / n, so the smallest of n values sits at 50/n % and the largest at 100 - 50/n %.
 * NaN stays NaN. Ties share the mean of their ranks.
 *
 * With L values below v and R values at or below it, the tied ranks are L+1 .. R, their mean is
 * (L + R + 1) / 2, so the percentile is 100 (L + R) / (2n): two binary searches in the sorted
 * column, the same computation as the API's (scipy.stats.percentileofscore, kind="mean").
 */
export function percentileRanks(values) {
  const sorted = sortedFinite(values);
  const m = sorted.length;
  const out = new Float64Array(values.length).fill(NaN);
  for (let i = 0; i < values.length; i += 1) {
    const v = values[i];
    if (!Number.isFinite(v)) continue;
    out[i] = (50 * (countBelow(sorted, v, false) + countBelow(sorted, v, true))) / m;
  }
  return out;
}

/** Quantile q in [0, 1] of an ascending array with linear interpolation (numpy's default). */
export function quantileSorted(sorted, q) {
  if (sorted.length === 0) return NaN;
  const pos = q * (sorted.length - 1);
  const lo = Math.floor(pos);
  const hi = Math.min(lo + 1, sorted.length - 1);
  return sorted[lo] + (pos - lo) * (sorted[hi] - sorted[lo]);
}

/** Quantile q in [0, 1] with linear interpolation (numpy's default), ignoring NaN. */
export function quantile(values, q) {
  return quantileSorted(sortedFinite(values), q);
}

/**
 * Histogram with `nbins` equal bins over [min, max] of the finite values.
 * @returns {{edges: Float64Array, centres: Float64Array, counts: Int32Array,
 *   members: number[][]}} members: the row indices in each bin (to select a profile from a bar)
 */
export function histogram(values, nbins) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const v of values) {
    if (Number.isFinite(v)) {
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
  }
  if (!Number.isFinite(lo)) {
    return { edges: new Float64Array(0), centres: new Float64Array(0), counts: new Int32Array(0), members: [] };
  }
  if (hi === lo) hi = lo + 1;
  const width = (hi - lo) / nbins;
  const edges = Float64Array.from({ length: nbins + 1 }, (_, i) => lo + i * width);
  const counts = new Int32Array(nbins);
  const members = Array.from({ length: nbins }, () => []);
  values.forEach((v, i) => {
    if (!Number.isFinite(v)) return;
    const b = Math.min(nbins - 1, Math.floor((v - lo) / width));
    counts[b] += 1;
    members[b].push(i);
  });
  const centres = Float64Array.from({ length: nbins }, (_, i) => lo + (i + 0.5) * width);
  return { edges, centres, counts, members };
}

/**
 * Freedman-Diaconis bin count, clamped to [10, 80]: enough bins to see a log-normal's skew.
 * @param {ArrayLike<number>} values  the column, or (`isSorted`) its finite values ascending
 */
export function binCount(values, isSorted = false) {
  const finite = isSorted ? values : sortedFinite(values);
  const n = finite.length;
  if (n < 2) return 10;
  const iqr = quantileSorted(finite, 0.75) - quantileSorted(finite, 0.25);
  const range = finite[n - 1] - finite[0];
  if (!(iqr > 0) || !(range > 0)) return 10;
  const width = (2 * iqr) / Math.cbrt(n);
  return Math.max(10, Math.min(80, Math.round(range / width)));
}

/**
 * Highest-density regions of a 2-D point cloud: a smoothed density on a grid and, for each grid
 * node, the fraction of the points lying where the density is at least as high. The contour of that
 * field at level q encloses the densest region holding a fraction q of the points, which is how the
 * 25/50/75 % contours are defined (the points' own densities are used, so the levels count points,
 * not area).
 * @param {ArrayLike<number>} x
 * @param {ArrayLike<number>} y
 * @param {number} [n=60] grid nodes per axis
 * @returns {{x: Float64Array, y: Float64Array, mass: number[][]}} mass[j][i] at (x[i], y[j])
 */
export function densityMass(x, y, n = 60) {
  const pts = [];
  for (let i = 0; i < x.length; i += 1) {
    if (Number.isFinite(x[i]) && Number.isFinite(y[i])) pts.push([x[i], y[i]]);
  }
  const m = pts.length;
  const xs = pts.map((p) => p[0]);
  const ys = pts.map((p) => p[1]);
  const pad = (v) => {
    const lo = Math.min(...v);
    const hi = Math.max(...v);
    const d = (hi - lo || 1) * 0.08;
    return [lo - d, hi + d];
  };
  const [x0, x1] = pad(xs);
  const [y0, y1] = pad(ys);
  const dx = (x1 - x0) / (n - 1);
  const dy = (y1 - y0) / (n - 1);
  // Bin on the grid (cloud-in-cell would be smoother, nearest node is enough before the blur).
  const grid = Array.from({ length: n }, () => new Float64Array(n));
  for (const [px, py] of pts) {
    const i = Math.round((px - x0) / dx);
    const j = Math.round((py - y0) / dy);
    grid[j][i] += 1;
  }
  // Gaussian blur with Scott's bandwidth per axis, h = σ m^(-1/6), in grid steps.
  const sd = (v) => {
    const mu = v.reduce((a, b) => a + b, 0) / v.length;
    return Math.sqrt(v.reduce((a, b) => a + (b - mu) ** 2, 0) / Math.max(1, v.length - 1));
  };
  const scott = Math.max(m, 2) ** (-1 / 6);
  const hx = Math.max(0.7, (sd(xs) * scott) / dx);
  const hy = Math.max(0.7, (sd(ys) * scott) / dy);
  const kernel = (h) => {
    const r = Math.ceil(3 * h);
    const k = Array.from({ length: 2 * r + 1 }, (_, i) => Math.exp(-0.5 * ((i - r) / h) ** 2));
    const s = k.reduce((a, b) => a + b, 0);
    return { r, k: k.map((v) => v / s) };
  };
  const blur1 = (get, set, h) => {
    const { r, k } = kernel(h);
    for (let line = 0; line < n; line += 1) {
      const row = Float64Array.from({ length: n }, (_, i) => get(line, i));
      for (let i = 0; i < n; i += 1) {
        let acc = 0;
        for (let t = -r; t <= r; t += 1) {
          const q = i + t;
          if (q >= 0 && q < n) acc += k[t + r] * row[q];
        }
        set(line, i, acc);
      }
    }
  };
  blur1((j, i) => grid[j][i], (j, i, v) => { grid[j][i] = v; }, hx);
  blur1((i, j) => grid[j][i], (i, j, v) => { grid[j][i] = v; }, hy);
  // Density at each point (bilinear), sorted: mass(d) = share of points with density >= d.
  const at = (px, py) => {
    const fi = (px - x0) / dx;
    const fj = (py - y0) / dy;
    const i = Math.min(n - 2, Math.max(0, Math.floor(fi)));
    const j = Math.min(n - 2, Math.max(0, Math.floor(fj)));
    const u = fi - i;
    const v = fj - j;
    return (1 - u) * (1 - v) * grid[j][i] + u * (1 - v) * grid[j][i + 1]
      + (1 - u) * v * grid[j + 1][i] + u * v * grid[j + 1][i + 1];
  };
  const dens = Float64Array.from(pts, ([px, py]) => at(px, py)).sort(); // ascending
  const massAbove = (d) => {
    // number of point densities >= d, by binary search in the ascending array
    let lo = 0;
    let hi = dens.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (dens[mid] < d) lo = mid + 1;
      else hi = mid;
    }
    return (dens.length - lo) / Math.max(1, dens.length);
  };
  const mass = grid.map((row) => Array.from(row, (d) => massAbove(d)));
  return {
    x: Float64Array.from({ length: n }, (_, i) => x0 + i * dx),
    y: Float64Array.from({ length: n }, (_, j) => y0 + j * dy),
    mass,
  };
}

/**
 * Rows nearest to target percentiles of several columns at once, ranked.
 * Distance: root-mean-square over the columns of (percentile - target) in percentage points, with
 * optional weights; the same metric the representative-profile selection uses (DESIGN.md 5.6).
 * @param {Float64Array[]} pctColumns  percentile ranks per column (0-100)
 * @param {number[]} targets  wanted percentiles (0-100), one per column
 * @param {number[]} [weights]
 * @param {number} [k=5]
 * @returns {{row: number, distance: number}[]}
 */
export function nearestToPercentiles(pctColumns, targets, weights, k = 5) {
  const w = weights ?? targets.map(() => 1);
  const wsum = w.reduce((a, b) => a + b, 0) || 1;
  const n = pctColumns[0].length;
  const best = [];
  for (let i = 0; i < n; i += 1) {
    let acc = 0;
    for (let c = 0; c < pctColumns.length; c += 1) acc += w[c] * (pctColumns[c][i] - targets[c]) ** 2;
    const d = Math.sqrt(acc / wsum);
    if (!Number.isFinite(d)) continue;
    if (best.length < k || d < best[best.length - 1].distance) {
      best.push({ row: i, distance: d });
      best.sort((a, b) => a.distance - b.distance);
      if (best.length > k) best.pop();
    }
  }
  return best;
}
