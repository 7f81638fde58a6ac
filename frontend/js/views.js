// The views behind the tabs (cumulative distribution, reference table, similar pairs, asterism
// scaling, averaging, layer compression) and the "explain this profile" card. Each is drawn from
// the API's analyses when its tab is open, and again only when what it depends on changed.

import { request } from "./api.js";
// app.js imports this module too: what is taken from it is used only when a view is drawn
import { commit, selectProfile } from "./app.js";
import { showError, tableRow } from "./dom.js";
import { draw } from "./draw.js";
import { analysis, app } from "./page.js";
import { selectedSpec } from "./selection.js";
import { setMarker } from "./marker.js";
import { KIND_LABEL, STREHL_NOTE, baseLayout, errorAxisTitle, fmt, shortName } from "./figure.js";
import { cumulativeFigure } from "./plots.js";
import { averagingFigure, compressionFigure, explainFigure, pairsFigure, scalingFigure } from "./studyfigures.js";
import { BANDS, inUnits, quantileSorted, sortedFinite } from "./stats.js";

export const STUDY_VIEWS = ["cumulative", "table", "pairs", "scaling", "averaging", "compression"];

const drawnKeys = new Map(); // view -> key of what it shows
const enc = encodeURIComponent;

/** Draw the study view `view` if its inputs changed. */
export async function drawStudy(view) {
  const b = app.current;
  const s = app.state;
  const deps = {
    cumulative: [s.units],
    table: [s.units],
    pairs: [s.a],
    scaling: [s.profile],
    averaging: [s.a],
    compression: [s.a, s.profile],
  }[view];
  const key = JSON.stringify([b.key, ...deps]);
  const card = document.querySelector(`#view-${view} .card`);
  document.querySelector(`#view-${view} .study-asterism-slot`)?.append(document.getElementById("study-asterism-label"));
  if (drawnKeys.get(view) === key) {
    if (view === "cumulative") placeCumulativeMarker();
    return;
  }
  card.classList.add("loading");
  try {
    if (view === "cumulative") await drawCumulative();
    else if (view === "table") await drawTable();
    else if (view === "pairs") await drawPairs();
    else if (view === "scaling") await drawScaling();
    else if (view === "averaging") await drawAveraging();
    else await drawCompression();
    drawnKeys.set(view, key);
  } catch (err) {
    showError(`${view} view`, err);
  } finally {
    card.classList.remove("loading");
  }
}

function table(el, head, rows) {
  const thead = document.createElement("thead");
  thead.append(tableRow(head, "th"));
  const tbody = document.createElement("tbody");
  tbody.append(...rows.map((r) => tableRow(r)));
  el.replaceChildren(thead, tbody);
}

function profileButton(id) {
  const btn = document.createElement("button");
  btn.type = "button";
  btn.className = "link";
  btn.textContent = id;
  btn.addEventListener("click", () => selectProfile(id));
  return btn;
}

// -- cumulative distribution ---------------------------------------------------------------------

async function drawCumulative() {
  const b = app.current;
  const r = await analysis(`/databases/${enc(b.dbId)}/distribution`);
  const fits = b.table.asterisms.map((a) => r.distributions.find((d) => Math.abs(d.asterism_arcmin - a) < 1e-9)?.lognormal ?? null);
  const div = document.getElementById("plot-cumulative");
  div.dataset.kind = "cumulative";
  const units = app.state.units;
  await draw(div, cumulativeFigure(b.table, b.comparisons, fits, { units, width: div.clientWidth }));
  document.getElementById("cumulative-note").textContent = units in BANDS
    ? `Share of the profiles at or below each Strehl ratio in ${units}, per asterism, with the log-normal fits of the error (dashed, mapped to Strehl) and the ESO 35-layer and category profiles at their percentiles. ${STREHL_NOTE}`
    : "Share of the profiles at or below each error, per asterism, with the log-normal fits (dashed) and the ESO 35-layer and category profiles at their percentiles.";
  placeCumulativeMarker();
}

function placeCumulativeMarker() {
  const div = document.getElementById("plot-cumulative");
  if (div.dataset.drawn) setMarker(div, selectedSpec(div));
}

// -- the comparison table (Farley et al. 2019, Table 2) and the log-normal fits --------------------

async function drawTable() {
  const b = app.current;
  const units = app.state.units;
  const band = units in BANDS ? units : null;
  const [ct, dist] = await Promise.all([
    analysis(`/databases/${enc(b.dbId)}/comparison-table`),
    analysis(`/databases/${enc(b.dbId)}/distribution`),
  ]);
  const ast = ct.asterisms_arcmin;
  const nm = (v) => (v === null || v === undefined ? "" : v.toFixed(0));
  // an estimate and its interval with the decimals that tell the three apart (up to 2)
  const nm3 = (v, lo, hi) => {
    let d = 0;
    while (d < 2 && new Set([v, lo, hi].map((x) => x.toFixed(d))).size < 3) d += 1;
    return [v, lo, hi].map((x) => x.toFixed(d));
  };
  const st = (v) => (v === null || v === undefined || !band ? "" : ` (S ${inUnits(v, band).toFixed(2)})`);
  // database quartiles with their bootstrap intervals, and the log-normal fit
  const dRows = [];
  const per = ast.map((a) => dist.distributions.find((d) => Math.abs(d.asterism_arcmin - a) < 1e-9));
  const ci = (d, i) => {
    const [v, lo, hi] = nm3(d.quartiles_nm[i], d.quartile_ci_nm[i][0], d.quartile_ci_nm[i][1]);
    return `${v} [${lo}–${hi}]${st(d.quartiles_nm[i])}`;
  };
  dRows.push(["25 % (95 % interval)", ...per.map((d) => (d ? ci(d, 0) : ""))]);
  dRows.push(["median (95 % interval)", ...per.map((d) => (d ? ci(d, 1) : ""))]);
  dRows.push(["75 % (95 % interval)", ...per.map((d) => (d ? ci(d, 2) : ""))]);
  dRows.push(["log-normal median exp(μ)", ...per.map((d) => (d ? `${nm(d.lognormal.median_nm)}${st(d.lognormal.median_nm)}` : ""))]);
  dRows.push(["log-normal σ of ln(error)", ...per.map((d) => (d ? d.lognormal.sigma.toFixed(3) : ""))]);
  dRows.push(["log-normal 68 % range exp(μ ± σ)", ...per.map((d) => (d ? `${nm(Math.exp(d.lognormal.mu - d.lognormal.sigma))}–${nm(Math.exp(d.lognormal.mu + d.lognormal.sigma))}` : ""))]);
  dRows.push(["log-normal 95 % range exp(μ ± 1.96σ)", ...per.map((d) => (d ? `${nm(Math.exp(d.lognormal.mu - 1.96 * d.lognormal.sigma))}–${nm(Math.exp(d.lognormal.mu + 1.96 * d.lognormal.sigma))}` : ""))]);
  dRows.push(["KS distance to the fit", ...per.map((d) => (d ? d.lognormal.ks_statistic.toFixed(3) : ""))]);
  table(document.getElementById("fit-table"), ["database", ...ast.map((a) => `Θ = ${fmt(a)}′ (nm)`)], dRows);
  const n = per[0]?.n_boot;
  document.getElementById("fit-note").textContent = `Quartiles of the ${per[0]?.n ?? ""} profiles with ${per[0] ? Math.round(per[0].ci_level * 100) : 95} % bootstrap intervals (${n ?? "?"} resamples); log-normal fitted by maximum likelihood (location 0); the KS distance is the largest gap between the data's and the fit's cumulative distributions.${band ? ` Strehl ratios in ${band} in brackets. ${STREHL_NOTE}` : ""}`;
  const rows = ct.rows.filter((r) => r.kind !== "database").map((r) => {
    const name = r.n_profiles > 1 ? `${r.name} (${r.n_profiles} profiles, median [quartiles])` : r.name;
    return [
      name, KIND_LABEL[r.kind] ?? r.kind,
      ...ast.map((_, i) => {
        const v = r.median_nm[i];
        let text = nm(v);
        if (r.n_profiles > 1) {
          const [m, lo, hi] = nm3(v, r.q1_nm[i], r.q3_nm[i]);
          text = `${m} [${lo}–${hi}]`;
        }
        return `${text}${st(v)} · ${r.percentile[i] === null ? "" : r.percentile[i].toFixed(0)} %`;
      }),
    ];
  });
  table(document.getElementById("comparison-table"), ["profile", "set", ...ast.map((a) => `Θ = ${fmt(a)}′: nm · percentile`)], rows);
}

// -- pairs of similar r0 and θ0 with different errors --------------------------------------------

async function drawPairs() {
  const b = app.current;
  const a = app.state.a;
  const r = await analysis(`/databases/${enc(b.dbId)}/pairs?asterism=${a}&n_pairs=20`);
  document.getElementById("pairs-note").textContent = `${r.n_similar} pairs of profiles have r0 within ${(100 * r.r0_rtol).toFixed(0)} % and θ0 within ${(100 * r.theta0_rtol).toFixed(0)} % of each other; the ${r.i.length} below differ most in total error at Θ = ${fmt(a)}′.`;
  const rows = r.i.map((_, k) => {
    const cmp = document.createElement("button");
    cmp.type = "button";
    cmp.textContent = "compare profiles";
    cmp.addEventListener("click", () => commit({ profile: r.ids_i[k], overlay: `profile:${r.ids_j[k]}`, view: "distributions" }));
    return [
      String(k + 1), profileButton(r.ids_i[k]), `${(100 * r.r0_i_m[k]).toFixed(1)} cm`, `${r.theta0_i_arcsec[k].toFixed(2)}″`, r.error_i_nm[k].toFixed(0),
      profileButton(r.ids_j[k]), `${(100 * r.r0_j_m[k]).toFixed(1)} cm`, `${r.theta0_j_arcsec[k].toFixed(2)}″`, r.error_j_nm[k].toFixed(0),
      `${r.delta_nm[k].toFixed(0)} (×${(r.error_i_nm[k] / r.error_j_nm[k]).toFixed(2)})`, cmp,
    ];
  });
  table(document.getElementById("pairs-table"), ["#", "profile A", "r0", "θ0", "error nm", "profile B", "r0", "θ0", "error nm", "difference nm", ""], rows);
  const div = document.getElementById("plot-pairs");
  div.dataset.kind = "pairs";
  await draw(div, pairsFigure(r, a, { width: div.clientWidth }));
}

// -- asterism scaling, fitted the paper's way -----------------------------------------------------

async function drawScaling() {
  const b = app.current;
  const refs = ["eso35-median", "category-good", "category-high", "category-low", "category-all"]
    .filter((n) => b.comparisons.some((c) => c.name === n));
  const ids = [...(app.state.profile ? [app.state.profile] : []), ...refs].slice(0, 8);
  const r = await analysis(`/databases/${enc(b.dbId)}/scaling-fit?ids=${ids.map(enc).join(",")}`);
  const t = b.table;
  const quartiles = {
    asterisms: t.asterisms,
    q: t.total.map((col) => { const v = sortedFinite(col); return [0.25, 0.5, 0.75].map((p) => quantileSorted(v, p)); }),
  };
  const num = (v, d = 3) => (typeof v === "number" ? (Math.abs(v) >= 1000 ? v.toExponential(2) : v.toPrecision(d)) : "");
  const rows = r.items.map((s) => [s.kind === "profile" ? `profile ${s.name}` : shortName(s.name), num(s.alpha), num(s.beta), num(s.sigma0_nm2), `${(100 * s.misfit).toFixed(1)} %`, s.fails ? "no" : "yes"]);
  const div = document.getElementById("plot-scaling");
  div.dataset.kind = "scaling";
  await draw(div, scalingFigure(r, { selected: app.state.profile, quartiles, width: div.clientWidth }));
  table(document.getElementById("scaling-table"), ["profile", "α (nm² arcmin^-β)", "β", "σ0² (nm²)", "largest misfit", "model describes it"], rows);
  const [lo, hi] = r.fit_range_arcmin;
  document.getElementById("scaling-note").textContent = `σ²(Θ) = α Θ^β + σ0² in nm², as Farley et al. (2019, §4.1) fit it: σ0² is the error at Θ = 0 (all guide stars on axis: the propagated noise alone), α and β are fitted by least squares in nm² over ${fmt(lo)}–${fmt(hi)}′. The largest misfit is max |σ²_data − σ²_model| over that range as a share of σ² at ${fmt(hi)}′; the model is said not to describe a profile when it exceeds ${(100 * r.tolerance).toFixed(0)} %. Shown: the selected profile (if any), reference profiles, and the database's median with its quartiles (bars) at the diameters it was built at.`;
}

// -- averaging and compression studies -------------------------------------------------------------

async function drawAveraging() {
  const r = await analysis(`/databases/${enc(app.current.dbId)}/averaging?asterism=${app.state.a}`);
  // One panel per quantity (error, r0, θ0, ground fraction), the mean and the normalised median
  // profile of the N nearest profiles in each, N on every x axis.
  const div = document.getElementById("plot-averaging");
  div.dataset.kind = "averaging";
  await draw(div, averagingFigure(r, { width: div.clientWidth }));
  document.getElementById("averaging-note").textContent = `The ${r.ids.length} profiles nearest the joint medians of r0, θ0 and error at Θ = ${fmt(r.asterism_arcmin)}′, averaged cumulatively: the mean profile of the first N, and the median of the first N each normalised by its own ΣJ (rescaled to ΣJ = ${r.reference_total_cn2dh.toExponential(2)} m^1/3).`;
}

async function drawCompression() {
  const id = app.state.profile;
  const r = await analysis(`/databases/${enc(app.current.dbId)}/compression?asterism=${app.state.a}${id ? `&profile=${enc(id)}` : ""}`);
  const div = document.getElementById("plot-compression");
  div.dataset.kind = "compression";
  await draw(div, compressionFigure(r, { width: div.clientWidth }));
  document.getElementById("compression-note").textContent = `10, 50 and 90 % of the error at Θ = ${fmt(r.asterism_arcmin)}′ over a seeded random sample of ${r.sample_size} of the ${r.n_database} profiles (seed ${r.seed}), each compressed to N equivalent layers (Fusco et al. 1999, ${r.method}; r0 and θ0 kept exact), with the same percentiles of the uncompressed sample dashed in the same colour${r.profile ? `; the selected profile ${r.profile.id} compressed the same way in red, its own uncompressed error dashed` : "; select a profile to see it compressed the same way"}.`;
}

// -- explain the selected profile ------------------------------------------------------------------

let explainKey = null;

/** What each altitude range costs the selected profile: the error with it removed and alone. */
export async function drawExplain(id) {
  const b = app.current;
  const div = document.getElementById("plot-explain");
  div.dataset.kind = "explain";
  const note = document.getElementById("explain-note");
  const key = JSON.stringify([b.key, id]);
  if (explainKey === key) return;
  explainKey = key;
  const card = div.closest(".card");
  if (!id) {
    note.textContent = "Select a profile: its error is split by altitude range here.";
    document.getElementById("explain-table").replaceChildren();
    await draw(div, { data: [], layout: { ...baseLayout(), xaxis: { visible: false }, yaxis: { visible: false } }, meta: { kind: "explain" } });
    return;
  }
  card.classList.add("loading");
  card.dataset.loadingText = `computing profile ${id} without each altitude range…`;
  try {
    const r = await request(`/databases/${enc(b.dbId)}/profiles/${enc(id)}/explain`);
    if (explainKey !== key) return;
    await draw(div, explainFigure(r, { width: div.clientWidth }));
    const ast = r.asterisms_arcmin;
    table(document.getElementById("explain-table"), ["altitudes", "Cn² share", ...ast.map((a) => `Θ = ${fmt(a)}′ without · alone (nm)`)],
      [["all", "100 %", ...r.full_nm.map((v) => `${v.toFixed(0)}`)],
        ...[...r.groups].sort((g, h) => (g.lo_m ?? 0) - (h.lo_m ?? 0)).map((g) => [g.label, `${(100 * g.cn2_share).toFixed(0)} %`, ...ast.map((_, k) => `${g.without_nm[k].toFixed(0)} · ${g.alone_nm[k].toFixed(0)}`)])]);
    note.textContent = `Total error of ${id} with each altitude range removed (the reconstructor knows the profile that is left) and with that range alone. The costs need not add up to 100 %: tomography couples the layers, and the noise is part of every error.`;
  } catch (err) {
    explainKey = null;
    throw err;
  } finally {
    card.classList.remove("loading");
  }
}

export { errorAxisTitle };
