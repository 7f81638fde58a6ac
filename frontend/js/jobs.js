// "Another system, live": a background job on the server recomputes the error database of the
// current profiles for another AO system. Progress comes as server-sent events, with polling of
// GET /jobs/{id} as a backstop (a proxy may buffer or drop the event stream).

import { API, ApiError, request } from "./api.js";

const TERMINAL = new Set(["done", "failed", "cancelled"]);

function resultOf(job) {
  return job.result_database ?? job.result_database_id ?? job.database_id ?? null;
}

/**
 * Start a job and wait for its result database.
 * @param {{database: string, system: object, asterisms_arcmin: number[]}} body
 * @param {(fraction: number, status: string) => void} onProgress
 * @returns {Promise<string>} id of the database holding the new errors
 */
export async function runJob(body, onProgress) {
  const job = await request("/jobs", { json: body });
  onProgress(job.progress ?? 0, job.status ?? "queued");
  if (job.status === "done" && resultOf(job)) return resultOf(job);
  return new Promise((resolve, reject) => {
    let finished = false;
    let source = null;
    let timer = null;
    const finish = (j) => {
      if (finished) return;
      onProgress(j.progress ?? 0, j.status);
      if (!TERMINAL.has(j.status)) return;
      finished = true;
      if (source) source.close();
      clearInterval(timer);
      if (j.status === "done" && resultOf(j)) resolve(resultOf(j));
      else if (j.status === "done") reject(new ApiError(`job ${job.id} finished without a result database`));
      else reject(new ApiError(`job ${job.id} ${j.status}: ${j.error ?? "no reason given"}`));
    };
    const onEvent = (ev) => {
      try {
        const j = JSON.parse(ev.data);
        finish({ ...job, ...j, status: j.status ?? job.status });
      } catch {
        // a keep-alive or a non-JSON line: the poll below still sees the job
      }
    };
    if (typeof EventSource !== "undefined") {
      source = new EventSource(`${API}/jobs/${encodeURIComponent(job.id)}/events`);
      source.onmessage = onEvent;
      for (const name of ["progress", "status", "done", "failed", "cancelled"]) source.addEventListener(name, onEvent);
      source.onerror = () => {
        // EventSource reconnects on its own; once the job is over the server closes the stream.
        if (finished && source) source.close();
      };
    }
    timer = setInterval(async () => {
      try {
        finish(await request(`/jobs/${encodeURIComponent(job.id)}`));
      } catch (err) {
        finished = true;
        clearInterval(timer);
        if (source) source.close();
        reject(err);
      }
    }, 700);
  });
}
