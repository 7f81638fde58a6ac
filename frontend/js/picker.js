// The representative-profile picker (POST /select): the profiles nearest the wanted percentiles
// of error, r0 and θ0 at one asterism, and how each one's error percentile moves with the asterism.

import { request } from "./api.js";
import { addPoints } from "./bundles.js";
import { $, showError } from "./dom.js";
import { fmt } from "./figure.js";
import { app, asterismIndex } from "./page.js";

let pickTimer = null;

let pickSeq = 0;

/** The picker brought to the state (asked again when its targets changed); `select(id)`
 * selects one of its profiles, `redraw()` draws the plots again when the choices' points were
 * added to a large database's subset. */
export function renderPicker(select, redraw) {
  const b = app.current;
  const k = asterismIndex(b.table, Number($("#pick-asterism").value), 0);
  const targets = ["error", "r0", "theta0"].map((s) => Number($(`#pick-${s}`).value));
  const key = JSON.stringify([b.key, b.table.asterisms[k], targets]);
  const list = $("#pick-results");
  for (const li of list.querySelectorAll("li")) li.classList.toggle("current", li.dataset.id === app.state.profile);
  if (list.dataset.key === key) return;
  list.dataset.key = key;
  for (const s of ["error", "r0", "theta0"]) $(`#pick-${s}-value`).textContent = `${$(`#pick-${s}`).value} %`;
  clearTimeout(pickTimer);
  const seq = ++pickSeq;
  pickTimer = setTimeout(async () => {
    try {
      const r = await request(`/databases/${encodeURIComponent(b.dbId)}/select`, {
        json: { asterisms_arcmin: [b.table.asterisms[k]], error_pct: targets[0], r0_pct: targets[1], theta0_pct: targets[2], n: 5 },
      });
      if (seq !== pickSeq) return;
      const sel = r.selections[0];
      list.replaceChildren(...sel.ids.map((id, i) => {
        const li = document.createElement("li");
        li.dataset.id = id;
        li.classList.toggle("current", id === app.state.profile);
        const btn = document.createElement("button");
        btn.type = "button";
        btn.textContent = id;
        btn.addEventListener("click", () => select(id));
        const info = document.createElement("span");
        const p = sel.percentiles;
        info.textContent = ` error ${p.error[i].toFixed(0)} %, r0 ${p.r0[i].toFixed(0)} %, θ0 ${p.theta0[i].toFixed(0)} % (off by ${sel.distance[i].toFixed(1)})`;
        li.append(btn, info, pickStability(b, id, p.error[i]));
        return li;
      }));
      list.dataset.asterism = String(b.table.asterisms[k]);
      // a large database: the choices' points asked of the server, then drawn in every plot
      if (b.table.decimated && await addPoints(b, sel.ids) && app.current === b) redraw?.();
      if (seq !== pickSeq) return;
      list.dataset.ready = key;
    } catch (err) {
      if (seq === pickSeq) showError("representative profile", err);
    }
  }, 120);
}

/** How the profile's error percentile moves over the database's asterisms (as `tomoscope select`
 * gives it): its percentile at the picked asterism, then its lowest and highest over all. */
function pickStability(b, id, pct) {
  const span = document.createElement("span");
  span.className = "pick-stability";
  const row = b.table.index.get(id);
  const ast = b.table.asterisms;
  if (row === undefined || ast.length < 2) return span;
  const track = b.pct.map((col) => col[row]);
  span.dataset.low = String(Math.min(...track));
  span.dataset.high = String(Math.max(...track));
  span.textContent = ` · p${pct.toFixed(0)} → p${Math.min(...track).toFixed(0)}..p${Math.max(...track).toFixed(0)} over ${fmt(Math.min(...ast))}-${fmt(Math.max(...ast))}′`;
  span.title = ast.map((a, k) => `${fmt(a)}′: p${track[k].toFixed(1)}`).join(", ");
  return span;
}
