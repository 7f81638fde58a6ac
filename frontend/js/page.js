// The page's one shared object: the state read from the address, the databases, the bundle
// drawn now and every cache of API answers; and the small questions asked of it.

import { request } from "./api.js";
import { draw, webglAvailable } from "./draw.js";
import { parseHash } from "./state.js";

export const app = {
  state: parseHash(location.hash),
  databases: [],
  baseDb: null, // the database whose profiles are shown (its own system = "as built")
  current: null, // the bundle drawn now: {key, dbId, summary, table, comparisons, ...}
  bundles: new Map(), // system key -> bundle: going back to a system is instant
  profiles: new Map(), // "db/id" -> profile detail (promise)
  median: new Map(), // db -> median profile (promise)
  analyses: new Map(), // API path -> answer (promise); databases never change
  drawn: new Map(), // plot div id -> key of what it shows
  firstPaintDone: false,
  gl: webglAvailable(),
};

/** An analysis answer of the API, fetched once per path. */
export function analysis(path) {
  if (!app.analyses.has(path)) {
    const p = request(path);
    app.analyses.set(path, p);
    p.catch(() => app.analyses.delete(path));
  }
  return app.analyses.get(path);
}

export function asterismIndex(t, value, fallback) {
  if (value !== null && value !== undefined) {
    const i = t.asterisms.findIndex((a) => Math.abs(a - value) < 1e-9);
    if (i >= 0) return i;
  }
  return fallback;
}

export function systemTagText(b) {
  return `${b.tag} · database ${b.summary?.name ?? b.dbId}`;
}

/** Redraw a plot when `key` differs from what it shows. */
export async function part(div, key, build) {
  if (app.drawn.get(div.id) === key && div.dataset.drawn) return false;
  const fig = await build();
  if (!fig) return false;
  await draw(div, fig);
  app.drawn.set(div.id, key);
  return true;
}
