// The page's small DOM helpers: the status line, errors in words, the job's progress bar, a
// select's options and a table row.

import { ApiError } from "./api.js";

export const $ = (sel) => document.querySelector(sel);

export function setStatus(text, busy = false) {
  const el = $("#status");
  el.textContent = text;
  el.classList.toggle("busy", busy);
  document.body.dataset.busy = busy ? "true" : "false";
}

/** Show an error in words; `context` says what the page was trying to do. */
export function showError(context, err) {
  const box = $("#errors");
  const item = document.createElement("div");
  item.className = "error";
  const msg = err instanceof ApiError || err instanceof Error ? err.message : String(err);
  const text = document.createElement("span");
  text.textContent = `${context}: ${msg}`;
  const close = document.createElement("button");
  close.type = "button";
  close.textContent = "dismiss";
  close.addEventListener("click", () => item.remove());
  item.append(text, close);
  box.append(item);
}

export function showProgress(fraction, status) {
  const wrap = $("#job-progress");
  wrap.hidden = false;
  const bar = wrap.querySelector("progress");
  bar.value = Math.max(0, Math.min(1, fraction));
  wrap.querySelector("span").textContent = `${status} ${(100 * bar.value).toFixed(0)} %`;
}

export function hideProgress() {
  $("#job-progress").hidden = true;
}

export function fillSelect(sel, options, value) {
  const want = options.map(([v, label]) => `${v}\u0000${label}`).join("\u0001");
  if (sel.dataset.options !== want) {
    sel.replaceChildren(...options.map(([v, label]) => {
      const o = document.createElement("option");
      o.value = String(v);
      o.textContent = label;
      return o;
    }));
    sel.dataset.options = want;
  }
  sel.value = String(value);
}

/** A table row of `cells` (text, or nodes put in as they are) in `tag` cells (td or th). */
export function tableRow(cells, tag = "td") {
  const tr = document.createElement("tr");
  for (const v of cells) {
    const td = document.createElement(tag);
    if (v instanceof Node) td.append(v);
    else td.textContent = v ?? "";
    tr.append(td);
  }
  return tr;
}
