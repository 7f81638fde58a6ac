// Background jobs: the server recomputes the error database of the current profiles for another
// AO system. Progress comes as the server's events (GET /jobs/{id}/events: a "progress" event,
// the job with `eta_s`, whenever it changes, then "end"); only if the stream fails does the page
// ask GET /jobs/{id} instead (a proxy may buffer or drop an event stream).

import { API, ApiError, request } from "./api.js";

const TERMINAL = new Set(["done", "failed", "cancelled"]);
const FALLBACK_POLL_MS = 1000;

function resultOf(job) {
  return job.result_database ?? null;
}

/** Cancel a job on the server (DELETE /jobs/{id}); errors are reported to the caller. */
export function cancelJob(id) {
  return request(`/jobs/${encodeURIComponent(id)}`, { method: "DELETE" });
}

/**
 * Start a job and wait for its result database.
 * @param {{database: string, system: object, asterisms_arcmin: number[]}} body
 * @param {(fraction: number, status: string, etaSeconds: number|null, job: object) => void} onProgress
 * @param {{signal?: AbortSignal, onStart?: (job: object) => void}} [options]  aborting the
 *   signal cancels the job on the server and rejects with an AbortError
 * @returns {Promise<string>} id of the database holding the new errors
 */
export async function runJob(body, onProgress, { signal, onStart } = {}) {
  const job = await request("/jobs", { json: body });
  onStart?.(job);
  onProgress(job.progress ?? 0, job.status ?? "queued", null, job);
  if (job.status === "done" && resultOf(job)) return resultOf(job);
  return new Promise((resolve, reject) => {
    let finished = false;
    let source = null;
    let timer = null;
    const stop = () => {
      finished = true;
      if (source) source.close();
      if (timer) clearInterval(timer);
      signal?.removeEventListener("abort", onAbort);
    };
    const finish = (j) => {
      if (finished) return;
      onProgress(j.progress ?? 0, j.status, j.eta_s ?? null, j);
      if (!TERMINAL.has(j.status)) return;
      stop();
      if (j.status === "done" && resultOf(j)) resolve(resultOf(j));
      else if (j.status === "done") reject(new ApiError(`job ${job.id} finished without a result database`));
      else if (j.status === "cancelled") reject(new DOMException(`job ${job.id} cancelled`, "AbortError"));
      else reject(new ApiError(`job ${job.id} ${j.status}: ${j.error ?? "no reason given"}`));
    };
    const poll = async () => {
      try {
        finish(await request(`/jobs/${encodeURIComponent(job.id)}`));
      } catch (err) {
        if (!finished) {
          stop();
          reject(err);
        }
      }
    };
    function onAbort() {
      if (finished) return;
      stop();
      cancelJob(job.id).catch(() => {});
      reject(new DOMException(`job ${job.id} cancelled`, "AbortError"));
    }
    if (signal?.aborted) {
      onAbort();
      return;
    }
    signal?.addEventListener("abort", onAbort);
    if (typeof EventSource === "undefined") {
      timer = setInterval(poll, FALLBACK_POLL_MS);
      return;
    }
    source = new EventSource(`${API}/jobs/${encodeURIComponent(job.id)}/events`);
    source.addEventListener("progress", (ev) => {
      try {
        finish({ ...job, ...JSON.parse(ev.data) });
      } catch {
        // not JSON: the next event or the final poll tells the state
      }
    });
    source.addEventListener("end", () => {
      // the last progress event carried the final state; ask once in case it was missed
      if (!finished) poll();
    });
    source.onerror = () => {
      if (finished) return;
      // The stream broke (a proxy, a restart): fall back to asking now and then.
      source.close();
      source = null;
      if (!timer) timer = setInterval(poll, FALLBACK_POLL_MS);
    };
  });
}
