// What the browser computes itself from the columnar table, for speed: percentile ranks, the
// histograms' bins and the quantiles drawn with them. The densities, the percentile comparison,
// the representative-profile search and the log-normal fits come from the API (/density,
// /percentiles, /select, /distribution). tests/browser/test_figures.py checks the percentile
// ranks, quantiles, histogram counts and bin count against the API's numbers (and numpy's).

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
 * column, the same computation as the API's (tomoscope.analysis.distribution.percentile_of;
 * tests/browser/test_figures.py holds the two equal).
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

/**
 * Percentile (0-100) of v among the finite `values`, by the same mid-rank definition as
 * percentileRanks: 50 (L + R) / n with L of them below v and R at or below it. One pass, no sort:
 * for one value (the what-if's selected profile). NaN for a NaN v or no finite values.
 */
export function percentileOf(values, v) {
  if (!Number.isFinite(v)) return NaN;
  let below = 0;
  let atOrBelow = 0;
  let n = 0;
  for (const e of values) {
    if (!Number.isFinite(e)) continue;
    n += 1;
    if (e < v) below += 1;
    if (e <= v) atOrBelow += 1;
  }
  return n ? (50 * (below + atOrBelow)) / n : NaN;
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

/** [min, max] of the finite values ([Infinity, -Infinity] when there are none). */
export function finiteRange(values) {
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
 * Histogram with `nbins` equal bins over [min, max] of the finite values.
 * @returns {{edges: Float64Array, centres: Float64Array, counts: Int32Array,
 *   members: number[][]}} members: the row indices in each bin (to select a profile from a bar)
 */
export function histogram(values, nbins) {
  let [lo, hi] = finiteRange(values);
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

/** Science bands for Strehl ratios (central wavelengths in nm). */
export const BANDS = { J: 1250, H: 1650, K: 2200 };

/**
 * Strehl ratio of a residual wavefront error (Maréchal approximation, S = exp(-(2π σ/λ)²)),
 * σ in nm at any wavelength (the wavefront error is achromatic), λ the science band.
 */
export function strehl(errorNm, band) {
  const lam = BANDS[band];
  return Math.exp(-(((2 * Math.PI * errorNm) / lam) ** 2));
}

/** The value shown for an error in nm: nm itself, or the Strehl ratio in band `units`. */
export function inUnits(errorNm, units) {
  return units in BANDS ? strehl(errorNm, units) : errorNm;
}
