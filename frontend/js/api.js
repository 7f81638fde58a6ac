// Talking to the tomoscope REST API (/api/v1): fetch with errors in words, and adapters that turn
// the JSON answers into the shapes the plots use.

export const API = "/api/v1";

/** An API or network failure with a message a person can read. */
export class ApiError extends Error {
  constructor(message, status = 0, retryAfter = null) {
    super(message);
    this.name = "ApiError";
    this.status = status;
    this.retryAfter = retryAfter;
  }
}

/** FastAPI puts the reason in `detail`, either a string or a list of validation errors. */
function detailText(body) {
  if (!body || typeof body !== "object") return "";
  const d = body.detail ?? body.error ?? body.message;
  if (typeof d === "string") return d;
  if (Array.isArray(d)) {
    return d
      .map((e) => {
        const where = Array.isArray(e.loc) ? e.loc.filter((p) => p !== "body").join(".") : "";
        return where ? `${where}: ${e.msg}` : String(e.msg ?? JSON.stringify(e));
      })
      .join("; ");
  }
  return d ? JSON.stringify(d) : "";
}

/**
 * GET or POST JSON; throws ApiError naming the URL, the HTTP status and the server's reason.
 * @param {string} path  path under /api/v1 (starting with "/")
 * @param {object} [options]  fetch options; `json` is sent as a JSON body with POST
 */
export async function request(path, options = {}) {
  const init = { headers: { Accept: "application/json" }, ...options };
  if (options.json !== undefined) {
    init.method = options.method ?? "POST";
    init.headers = { ...init.headers, "Content-Type": "application/json" };
    init.body = JSON.stringify(options.json);
    delete init.json;
  }
  let resp;
  try {
    resp = await fetch(API + path, init);
  } catch (err) {
    throw new ApiError(`cannot reach the server for ${path} (${err.message})`);
  }
  if (!resp.ok) {
    let body = null;
    try {
      body = await resp.json();
    } catch {
      body = null;
    }
    const reason = detailText(body) || resp.statusText || "no reason given";
    const retry = resp.headers.get("Retry-After");
    throw new ApiError(`${path}: HTTP ${resp.status}: ${reason}`, resp.status, retry);
  }
  return resp.json();
}

const numeric = (v) => (v === null || v === undefined ? NaN : Number(v));

/** Float64Array of a JSON column, nulls (the server's NaN) as NaN. */
function column(values, name) {
  if (!Array.isArray(values)) throw new ApiError(`table: column ${name} is missing`);
  // A plain loop: Float64Array.from with a mapping function is several times slower.
  const out = new Float64Array(values.length);
  for (let i = 0; i < values.length; i += 1) out[i] = numeric(values[i]);
  return out;
}

/**
 * Look up a per-asterism column in `{"1": [...], "2": [...]}` by the diameter's value, so "1" and
 * "1.0" both match 1.
 */
function byAsterism(obj, asterism, name) {
  if (!obj || typeof obj !== "object") throw new ApiError(`table: column ${name} is missing`);
  for (const [key, values] of Object.entries(obj)) {
    if (Math.abs(Number(key) - asterism) < 1e-9) return column(values, `${name}[${key}]`);
  }
  throw new ApiError(`table: ${name} has no column for the ${asterism}′ asterism`);
}

/**
 * The columnar table of a database as typed arrays.
 * @returns {{ids: string[], time: string[], night: string[], r0_m: Float64Array,
 *   theta0_arcsec: Float64Array, heff_m: Float64Array, gl_fraction: Float64Array,
 *   asterisms: number[], total: Float64Array[], tomography: Float64Array[], noise: Float64Array[],
 *   index: Map<string, number>, n: number}}
 */
export function adaptTable(raw) {
  const ids = (raw.ids ?? raw.id ?? []).map(String);
  const asterisms = (raw.asterisms_arcmin ?? []).map(Number);
  const t = {
    ids,
    time: raw.time ?? ids.map(() => ""),
    night: raw.night ?? ids.map(() => ""),
    r0_m: column(raw.r0_m, "r0_m"),
    theta0_arcsec: column(raw.theta0_arcsec, "theta0_arcsec"),
    heff_m: column(raw.heff_m, "heff_m"),
    gl_fraction: column(raw.gl_fraction, "gl_fraction"),
    asterisms,
    total: asterisms.map((a) => byAsterism(raw.total_nm, a, "total_nm")),
    tomography: raw.tomography_nm ? asterisms.map((a) => byAsterism(raw.tomography_nm, a, "tomography_nm")) : null,
    noise: raw.noise_nm ? asterisms.map((a) => byAsterism(raw.noise_nm, a, "noise_nm")) : null,
    n: ids.length,
  };
  t.index = new Map(ids.map((id, i) => [id, i]));
  return t;
}

/** Total error (nm) of a comparison profile at each asterism of `asterisms`, NaN where absent. */
function comparisonErrors(errors, asterisms) {
  const out = asterisms.map(() => NaN);
  if (!errors) return out;
  const put = (a, v) => {
    const i = asterisms.findIndex((b) => Math.abs(b - Number(a)) < 1e-9);
    if (i >= 0) out[i] = numeric(Array.isArray(v) ? v[0] : v);
  };
  if (Array.isArray(errors)) {
    // [{asterism_arcmin, total_nm, ...}]
    for (const e of errors) put(e.asterism_arcmin, e.total_nm);
  } else if (Array.isArray(errors.asterisms_arcmin)) {
    // {asterisms_arcmin: [...], total_nm: [...] or [[...]]}
    const tot = Array.isArray(errors.total_nm?.[0]) ? errors.total_nm[0] : errors.total_nm;
    errors.asterisms_arcmin.forEach((a, k) => put(a, tot?.[k]));
  } else if (errors.total_nm && typeof errors.total_nm === "object") {
    // {total_nm: {"1": v, ...}}
    for (const [a, v] of Object.entries(errors.total_nm)) put(a, v);
  }
  return out;
}

/**
 * Comparison profiles (ESO 35-layer, category means, cluster means and medoids).
 * @returns {{name: string, kind: string, heights_m: number[], cn2dh: number[], total: number[],
 *   r0_m: number, theta0_arcsec: number, heff_m: number, gl_fraction: number}[]}
 */
export function adaptComparisons(raw, asterisms) {
  const list = Array.isArray(raw) ? raw : raw.items ?? raw.comparisons ?? [];
  return list.map((c) => {
    const heights = (c.heights_m ?? []).map(Number);
    const cn2dh = (c.cn2dh ?? []).map(Number);
    const p = c.parameters ?? {};
    return {
      name: String(c.name),
      kind: String(c.kind ?? "other"),
      heights_m: heights,
      cn2dh,
      total: comparisonErrors(c.errors ?? c, asterisms),
      r0_m: numeric(p.r0_m ?? c.r0_m ?? r0FromCn2dh(cn2dh)),
      theta0_arcsec: numeric(p.theta0_arcsec ?? c.theta0_arcsec ?? theta0FromCn2dh(heights, cn2dh)),
      heff_m: numeric(p.heff_m ?? c.heff_m ?? NaN),
      gl_fraction: numeric(p.gl_fraction ?? c.gl_fraction ?? NaN),
    };
  });
}

// Integrated parameters at 500 nm and zenith (docs/design.md#units), used when a comparison profile
// comes without them: r0 = (0.423 k² ΣJ)^(-3/5), θ0 = (2.91 k² ΣJ h^(5/3))^(-3/5).
const K = (2 * Math.PI) / 500e-9;
const RAD_TO_ARCSEC = (180 / Math.PI) * 3600;

export function r0FromCn2dh(cn2dh) {
  const s = cn2dh.reduce((a, b) => a + b, 0);
  return (0.423 * K * K * s) ** (-3 / 5);
}

export function theta0FromCn2dh(heights, cn2dh) {
  const s = cn2dh.reduce((a, j, i) => a + j * heights[i] ** (5 / 3), 0);
  return (2.91 * K * K * s) ** (-3 / 5) * RAD_TO_ARCSEC;
}
