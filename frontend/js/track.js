// The selected profile's percentile track: its error and percentile over the whole database at
// every asterism diameter, streamed as server-sent events and drawn as the diameters come.

import { API, ApiError } from "./api.js";
import { $, showError } from "./dom.js";
import { draw } from "./draw.js";
import { COLOURS, baseLayout, fmt } from "./figure.js";
import { app } from "./page.js";
import { built, describe, w } from "./whatifstate.js";

function trackKey(want) {
  return JSON.stringify([app.baseDb, app.state.track, want.system]);
}

export function renderTrack(want, paint) {
  const id = app.state.track;
  const section = $("#wi-track-section");
  if (!id) {
    if (w.track && !w.track.result) abortTrack();
    section.hidden = true;
    return;
  }
  section.hidden = false;
  if (w.moving) return; // the system is on the move: the track follows when it is released
  const key = trackKey(want);
  if (w.track?.key === key || w.trackCancelled === key) return;
  if (w.track && !w.track.result) abortTrack();
  startTrack(id, want, key, paint);
}

export function abortTrack() {
  const tr = w.track;
  if (!tr) return;
  tr.controller.abort();
  clearInterval(tr.timer);
  $("#wi-track-progress").hidden = true;
  $("#wi-track-cancel").hidden = true;
}

async function startTrack(id, want, key, paint) {
  const controller = new AbortController();
  const n = built()?.table.n ?? 0;
  const tr = { key, id, want, controller, started: performance.now(), result: null, timer: null, points: [], total: 12 };
  w.track = tr;
  $("#wi-track-title").textContent = `Percentile track of ${id} · ${describe(want.system)}`;
  const prog = $("#wi-track-progress");
  prog.hidden = false;
  $("#wi-track-cancel").hidden = false;
  const tick = () => {
    const s = (performance.now() - tr.started) / 1000;
    const got = tr.points.filter(Boolean).length;
    prog.querySelector("span").textContent = `computing ${n} profiles × ${tr.total} diameters over the whole database: ${got} of ${tr.total} diameters done… ${s.toFixed(0)} s`;
  };
  tick();
  tr.timer = setInterval(tick, 1000);
  $("#wi-track-note").textContent = "";
  const div = $("#wi-plot-track");
  if (w.trackDrawn?.key !== key) {
    div.hidden = true; // no empty plot, nor another's track, while it is computed
    delete div.dataset.drawn;
  }
  delete div.dataset.points;
  div.closest(".card").dataset.track = "computing";
  const onPoint = (pt) => {
    if (w.track !== tr) return;
    tr.points[pt.index] = pt;
    tick();
    if (tr.drawPending) return;
    tr.drawPending = true; // the points of one group come together: one drawing per frame
    requestAnimationFrame(() => {
      tr.drawPending = false;
      if (w.track === tr && !tr.result) drawTrack(tr, partialTrack(tr));
    });
  };
  try {
    const path = `/databases/${encodeURIComponent(app.baseDb)}/whatif/track`;
    const t = await streamTrack(path, { profile: id, system: want.system }, controller.signal, onPoint);
    if (w.track !== tr) return;
    tr.result = t;
    tr.seconds = (performance.now() - tr.started) / 1000;
    paint();
  } catch (err) {
    if (w.track === tr && !controller.signal.aborted) {
      w.track = { ...tr, result: null, failed: true };
      showError("percentile track", err);
    }
  } finally {
    clearInterval(tr.timer);
    if (w.track === tr || w.track?.failed) {
      prog.hidden = true;
      $("#wi-track-cancel").hidden = true;
      div.closest(".card").dataset.track = tr.result ? "drawn" : "none";
    }
  }
}

/**
 * POST the track asking for its server-sent events: `onPoint(point)` for each diameter as it
 * is computed, the whole answer returned at the end. Aborting `signal` closes the stream,
 * and the server stops the work at the engine's next chunk.
 */
async function streamTrack(path, body, signal, onPoint) {
  let resp;
  try {
    resp = await fetch(API + path, {
      method: "POST", signal, body: JSON.stringify(body),
      headers: { Accept: "text/event-stream", "Content-Type": "application/json" },
    });
  } catch (err) {
    if (signal.aborted) throw err;
    throw new ApiError(`cannot reach the server for ${path} (${err.message})`);
  }
  if (!resp.ok) {
    let reason = resp.statusText || "no reason given";
    try {
      const b = await resp.json();
      reason = typeof b.detail === "string" ? b.detail : (b.detail ?? []).map((d) => d.msg ?? JSON.stringify(d)).join("; ") || reason;
    } catch { /* no JSON body: the status text */ }
    throw new ApiError(`${path}: HTTP ${resp.status}: ${reason}`, resp.status, resp.headers.get("Retry-After"));
  }
  if (!(resp.headers.get("Content-Type") || "").includes("text/event-stream")) return resp.json();
  const reader = resp.body.pipeThrough(new TextDecoderStream()).getReader();
  let buf = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    buf += value.replace(/\r\n?/g, "\n");
    let cut;
    while ((cut = buf.indexOf("\n\n")) >= 0) {
      const block = buf.slice(0, cut);
      buf = buf.slice(cut + 2);
      let name = "message";
      const data = [];
      for (const line of block.split("\n")) {
        if (line.startsWith("event:")) name = line.slice(6).trim();
        else if (line.startsWith("data:")) data.push(line.slice(5).trimStart());
      }
      if (!data.length) continue; // a keep-alive comment
      const msg = JSON.parse(data.join("\n"));
      if (name === "point") onPoint(msg);
      else if (name === "result") {
        reader.cancel().catch(() => {});
        return msg;
      } else if (name === "error") {
        throw new ApiError(`${path}: HTTP ${msg.status}: ${msg.detail}`, msg.status, msg.retry_after ?? null);
      }
    }
  }
  throw new ApiError(`${path}: the stream ended before the track's answer`);
}

/** The track so far: the diameters computed, in ascending order, as the answer holds them. */
function partialTrack(tr) {
  const pts = tr.points.filter(Boolean).sort((a, b) => a.diameter_arcmin - b.diameter_arcmin);
  const col = (f) => pts.map((p) => p[f]);
  return {
    partial: true, profile: tr.id, n_database: built()?.table.n ?? 0,
    diameters_arcmin: col("diameter_arcmin"), total_nm: col("total_nm"), percentile: col("percentile"),
    database_p10_nm: col("database_p10_nm"), database_median_nm: col("database_median_nm"),
    database_p90_nm: col("database_p90_nm"),
  };
}

export function drawTrack(tr, t = tr.result) {
  if (!t.partial) w.trackDrawn = tr;
  const x = t.diameters_arcmin;
  const hover = (what) => `Θ = %{x:.2f}′: ${what}<extra></extra>`;
  const data = [
    { type: "scatter", mode: "lines", x, y: t.database_p10_nm, name: "database p10", line: { color: "#9bb7d4", width: 1 },
      legendgroup: "band", showlegend: false, hovertemplate: hover("p10 %{y:.0f} nm") },
    { type: "scatter", mode: "lines", x, y: t.database_p90_nm, name: "database p10–p90", fill: "tonexty",
      fillcolor: "rgba(59,110,168,0.15)", line: { color: "#9bb7d4", width: 1 }, legendgroup: "band",
      hovertemplate: hover("p90 %{y:.0f} nm") },
    { type: "scatter", mode: "lines", x, y: t.database_median_nm, name: "database median", line: { color: COLOURS.median, width: 1.5, dash: "dash" },
      hovertemplate: hover("median %{y:.0f} nm") },
    { type: "scatter", mode: "lines+markers", x, y: t.total_nm, name: `${t.profile} error`, line: { color: COLOURS.selected, width: 2 },
      hovertemplate: hover(`${t.profile} %{y:.0f} nm`) },
    { type: "scatter", mode: "lines+markers", x, y: t.percentile, yaxis: "y2", name: `${t.profile} percentile`,
      line: { color: COLOURS.selected, width: 2, dash: "dot" }, marker: { symbol: "diamond" },
      hovertemplate: hover(`${t.profile} at %{y:.1f} %`) },
  ];
  const layout = {
    ...baseLayout(),
    margin: { l: 64, r: 20, t: 10, b: 40 },
    xaxis: { title: { text: "asterism diameter Θ (arcmin)" }, anchor: "y2", automargin: true },
    yaxis: { title: { text: "total error (nm)" }, domain: [0.5, 1], automargin: true, rangemode: "tozero" },
    // ticks at the band's edges and median: where the profile stands against them
    yaxis2: { title: { text: "percentile (%)" }, domain: [0, 0.38], range: [0, 100], tickvals: [10, 50, 90], automargin: true },
    showlegend: true,
    legend: { orientation: "h", x: 0, y: -0.2, font: { size: 11 } },
  };
  const div = $("#wi-plot-track");
  div.dataset.kind = "track";
  div.hidden = false;
  const count = x.length;
  draw(div, { data, layout, meta: { kind: "track" } })
    .then(() => {
      // the points on the screen (the dashboard's tests and the benchmark read it)
      if (w.track === tr || w.trackDrawn === tr) div.dataset.points = String(Math.max(count, Number(div.dataset.points || 0)));
    })
    .catch((err) => showError("percentile track", err));
  $("#wi-track-title").textContent = `Percentile track of ${t.profile} · ${describe(tr.want.system)}`;
  if (t.partial) {
    $("#wi-track-note").textContent = `${count} of ${tr.total} diameters so far (smallest first), over the whole database (${t.n_database} profiles); the band is the database's p10–p90`;
    return;
  }
  const moved = Math.max(...t.percentile) - Math.min(...t.percentile);
  $("#wi-track-note").textContent = `over the whole database (${t.n_database} profiles) its percentile goes from ${t.percentile[0].toFixed(0)} % at ${fmt(x[0])}′ to ${t.percentile.at(-1).toFixed(0)} % at ${fmt(x.at(-1))}′ (moves ${moved.toFixed(0)} points); the band is the database's p10–p90 · computed in ${tr.seconds.toFixed(1)} s`;
}
