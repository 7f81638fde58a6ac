// TipTop as a companion: the selected profile's full error budget (fitting, aliasing,
// spatio-temporal, servo-lag, tomography, noise, total), Strehl and PSF, computed by TipTop
// itself on the server (the `tiptop` extra) as a job: POST
// /databases/{db}/profiles/{id}/tiptop, then GET /tiptop/jobs/{id} until it ends. Without the
// extra the button says what to install. The TipTop ini link carries the band the page shows.

import { request } from "./api.js";
import { BANDS } from "./stats.js";

const POLL_MS = 1000;
const TERMINAL = new Set(["done", "failed", "cancelled"]);
const TERMS = [
  ["fitting", "fitting_nm"],
  ["aliasing", "aliasing_nm"],
  ["spatio-temporal", "spatio_temporal_nm"],
  ["  servo-lag", "servo_lag_nm"],
  ["  tomography", "tomography_nm"],
  ["noise (closed loop)", "noise_nm"],
  ["total residual", "total_nm"],
];

let status = null; // GET /tiptop, asked once
const results = new Map(); // "db|profile|Θ|band" -> budget
let shown = ""; // key of what the panel shows
let running = null; // key of the run in progress

function el(tag, props = {}, ...children) {
  const e = Object.assign(document.createElement(tag), props);
  e.append(...children);
  return e;
}

function panel() {
  let p = document.getElementById("tiptop-panel");
  if (!p) {
    const host = document.getElementById("sel-downloads");
    p = el("div", { id: "tiptop-panel", className: "tiptop" });
    p.append(
      el("button", { id: "tiptop-run", type: "button", textContent: "TipTop budget" }),
      el("span", { id: "tiptop-status", className: "hint" }),
      el("div", { id: "tiptop-result" }),
    );
    host.after(p);
  }
  return p;
}

function bandOf(app) {
  return app.state.units in BANDS ? app.state.units : "K";
}

function asterismOf(b) {
  const built = b.table?.asterisms ?? [];
  const sys = b.summary?.system?.asterism_diameter_arcmin;
  return built.includes(sys) ? sys : built.includes(2) ? 2 : built[0] ?? 2;
}

function keyOf(app, b, id) {
  return [b.dbId, id, asterismOf(b), bandOf(app)].join("|");
}

function render(budget, band) {
  const nm = (v) => (v === null || v === undefined ? "" : `${v.toFixed(1)} nm`);
  const rows = TERMS.map(([name, k]) => el("tr", {}, el("td", { textContent: name }), el("td", { textContent: nm(budget[k]) })));
  const ts = budget.tomoscope ?? {};
  const extra = [
    [`Strehl ${band} (whole budget)`, budget.strehl_marechal?.toFixed(3)],
    [`Strehl ${band} (PSF peak)`, budget.strehl_psf?.toFixed(3)],
    ["PSF FWHM", budget.fwhm_mas ? `${budget.fwhm_mas.toFixed(1)} mas` : ""],
    [`EE within ${budget.ee_radius_mas} mas`, budget.ee_fraction?.toFixed(3)],
    ["tomoscope tomography", nm(ts.tomography_nm)],
    [`tomoscope noise (closed loop, ${ts.loop_delay_frames} frames)`, nm(ts.noise_closed_loop_nm)],
  ].map(([name, v]) => el("tr", {}, el("td", { textContent: name }), el("td", { textContent: v ?? "" })));
  const table = el("table", { className: "compact" },
    el("thead", {}, el("tr", {}, el("th", { textContent: `TipTop ${budget.tiptop_version ?? ""}, Θ = ${ts.asterism_arcmin ?? ""}′` }), el("th", { textContent: "" }))),
    el("tbody", {}, ...rows, ...extra));
  document.getElementById("tiptop-result").replaceChildren(table);
}

async function run(app, b, id) {
  const key = keyOf(app, b, id);
  const band = bandOf(app);
  const say = (text) => { if (shown === key) document.getElementById("tiptop-status").textContent = text; };
  running = key;
  document.getElementById("tiptop-run").disabled = true;
  try {
    const q = new URLSearchParams({ asterism: String(asterismOf(b)), band });
    let job = await request(`/databases/${encodeURIComponent(b.dbId)}/profiles/${encodeURIComponent(id)}/tiptop?${q}`, { method: "POST" });
    while (!TERMINAL.has(job.status)) {
      say(` TipTop ${job.status}: ${Math.round(100 * (job.progress ?? 0))} %`);
      await new Promise((r) => setTimeout(r, POLL_MS));
      job = await request(`/tiptop/jobs/${encodeURIComponent(job.id)}`);
    }
    if (job.status !== "done") throw new Error(job.error || job.status);
    results.set(key, job.result);
    if (shown === key) {
      say("");
      render(job.result, band);
    }
  } catch (err) {
    say(` ${err.message}`);
  } finally {
    running = null;
    document.getElementById("tiptop-run").disabled = false;
  }
}

/** Called whenever the selection card shows a profile: the panel follows the selection. */
export function tiptopSelection(app, b, id) {
  const p = panel();
  const band = bandOf(app);
  const ini = document.querySelector('#sel-downloads a[data-format="ini"]');
  if (ini && app.state.units in BANDS) ini.href += `&band=${band}`;
  const key = keyOf(app, b, id);
  if (key === shown) return;
  shown = key;
  const button = p.querySelector("#tiptop-run");
  button.onclick = () => run(app, b, id);
  button.disabled = running !== null;
  document.getElementById("tiptop-status").textContent = "";
  const done = results.get(key);
  if (done) render(done, band);
  else document.getElementById("tiptop-result").replaceChildren();
  if (status === null) {
    status = request("/tiptop").catch(() => ({ available: false, message: "TipTop status unavailable" }));
  }
  status.then((s) => {
    if (!s.available) {
      button.disabled = true;
      button.title = s.message;
      if (shown === key) document.getElementById("tiptop-status").textContent = ` ${s.message}`;
    } else {
      button.title = `TipTop ${s.version}: fitting, aliasing, temporal terms, Strehl and PSF in ${band}`;
    }
  });
}
