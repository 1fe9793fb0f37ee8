// Clips page: the library grid (posters, live render status, counts), search and filter, and
// upload of several BVH files with a progress bar and a clear outcome per file.
import { ApiError, api, h, toast } from "./api.js";

const initial = JSON.parse(document.getElementById("clips-data").textContent);
const grid = document.getElementById("clip-grid");
const empty = document.getElementById("clip-empty");
const more = document.getElementById("clip-more");
const totalEl = document.getElementById("clips-total");
const form = document.getElementById("clip-filters");
const qInput = document.getElementById("clip-q");
const qError = document.getElementById("clip-q-error");
const statusSelect = document.getElementById("clip-status");
const fileInput = document.getElementById("upload-files");
const dropzone = document.getElementById("dropzone");
const uploadList = document.getElementById("upload-list");

const PENDING = new Set(["pending", "rendering"]);
const POLL_MS = [1000, 1500, 2000, 3000, 5000];
const UPLOAD_CONCURRENCY = 2;
const csrfToken = () => document.querySelector('meta[name="csrf-token"]')?.content || "";

const state = {
  clips: new Map(), // id -> clip JSON, in grid order
  total: initial.total,
  pageSize: initial.page_size,
  maxBytes: initial.upload_max_bytes,
  query: { q: qInput.value.trim(), status: statusSelect.value },
  pollers: new Map(), // id -> {timer, attempt}
  listToken: 0,
};

// --- formatting ----------------------------------------------------------------------------
function fmtDuration(seconds) {
  if (seconds < 60) return `${seconds.toFixed(1)} s`;
  const m = Math.floor(seconds / 60);
  return `${m} min ${Math.round(seconds - 60 * m)} s`;
}

function fmtBytes(n) {
  if (n < 1024) return `${n} B`;
  if (n < 1024 * 1024) return `${(n / 1024).toFixed(1)} KB`;
  return `${(n / 1024 / 1024).toFixed(1)} MB`;
}

const plural = (n, one, many = `${one}s`) => `${n} ${n === 1 ? one : many}`;

// --- the grid ------------------------------------------------------------------------------
function poster(clip) {
  if (clip.poster_url) {
    return h("img", { class: "clip-poster", src: clip.poster_url, alt: `Poster of ${clip.name}`,
                      loading: "lazy", width: "320", height: "180" });
  }
  const text = { pending: "Waiting to render…", rendering: "Rendering…",
                 failed: "Render failed" }[clip.render_status] || "No poster";
  return h("div", { class: `clip-poster placeholder ${clip.render_status}` }, text);
}

function card(clip) {
  const href = `/clips/${clip.id}/segment`;
  return h("article", { class: "clip-card", "data-clip-id": clip.id,
                        "data-status": clip.render_status },
    h("a", { class: "clip-poster-link", href, tabindex: "-1", "aria-hidden": "true" },
      poster(clip)),
    h("div", { class: "clip-body" },
      h("h2", { class: "clip-name" }, h("a", { href, title: clip.name }, clip.name)),
      h("p", { class: "clip-meta muted" },
        `${fmtDuration(clip.duration_s)} · ${clip.n_frames} frames at ${Number(
          clip.fps.toFixed(2))} fps · ${clip.rig}`),
      h("p", { class: "clip-status" },
        h("span", { class: `badge ${clip.render_status}`, "data-role": "status" },
          clip.render_status),
        " ",
        h("span", { class: "clip-counts", "data-role": "counts" },
          `${plural(clip.n_annotations, "sentence")} · ${plural(clip.n_segments, "segment")}`)),
      clip.render_status === "failed" && clip.render_error
        ? h("p", { class: "field-error clip-error" }, clip.render_error) : null,
      h("p", { class: "clip-actions" },
        h("a", { href, class: "button-link" }, "Segment"),
        clip.video_url ? h("a", { href: clip.video_url, class: "button-link secondary" },
                           "Video") : null)));
}

function upsert(clip, { append = true } = {}) {
  const old = grid.querySelector(`[data-clip-id="${clip.id}"]`);
  state.clips.set(clip.id, clip);
  const el = card(clip);
  if (old) old.replaceWith(el);
  else if (append) grid.append(el);
  if (PENDING.has(clip.render_status)) startPolling(clip.id);
  else stopPolling(clip.id);
  updateSummary();
}

function updateSummary() {
  const shown = grid.children.length;
  empty.hidden = shown > 0;
  more.hidden = shown >= state.total;
  const { q, status } = state.query;
  const filters = [q && `sentences with “${q}”`, status && `render status ${status}`]
    .filter(Boolean).join(", ");
  totalEl.textContent = `${plural(state.total, "clip")}${filters ? ` matching ${filters}` : ""}` +
    (shown < state.total ? ` (showing ${shown})` : "");
}

function matchesFilters(clip) {
  // Only the status filter can be checked here; a new clip has no sentences yet.
  if (state.query.q) return false;
  return !state.query.status || state.query.status === clip.render_status;
}

// --- live render status --------------------------------------------------------------------
function startPolling(id) {
  if (state.pollers.has(id)) return;
  const poller = { attempt: 0, timer: 0 };
  state.pollers.set(id, poller);
  const tick = async () => {
    try {
      const clip = await api(`/clips/${id}`);
      if (!state.pollers.has(id)) return;
      const before = state.clips.get(id);
      if (!before || before.render_status !== clip.render_status ||
          before.poster_url !== clip.poster_url) {
        upsert(clip);
        if (clip.render_status === "ready") toast(`${clip.name}: video ready`);
        if (clip.render_status === "failed") toast(`${clip.name}: render failed`);
      }
      if (!PENDING.has(clip.render_status)) { stopPolling(id); return; }
    } catch (err) {
      if (err instanceof ApiError && err.status === 404) { stopPolling(id); return; }
    }
    poller.attempt += 1;
    poller.timer = setTimeout(tick, POLL_MS[Math.min(poller.attempt, POLL_MS.length - 1)]);
  };
  poller.timer = setTimeout(tick, POLL_MS[0]);
}

function stopPolling(id) {
  const poller = state.pollers.get(id);
  if (poller) clearTimeout(poller.timer);
  state.pollers.delete(id);
}

// --- search and filter ---------------------------------------------------------------------
async function fetchClips({ offset = 0 } = {}) {
  const params = new URLSearchParams({ offset: String(offset), limit: String(state.pageSize) });
  if (state.query.q) params.set("q", state.query.q);
  if (state.query.status) params.set("render_status", state.query.status);
  const response = await fetch(`/api/v1/clips?${params}`, { credentials: "same-origin" });
  const body = await response.json().catch(() => null);
  if (!response.ok) throw new ApiError(response.status, body?.detail ?? response.statusText);
  return { clips: body, total: Number(response.headers.get("X-Total-Count") || body.length) };
}

async function runSearch() {
  const token = ++state.listToken;
  state.query = { q: qInput.value.trim(), status: statusSelect.value };
  const url = new URL(window.location.href);
  url.search = "";
  if (state.query.q) url.searchParams.set("q", state.query.q);
  if (state.query.status) url.searchParams.set("render_status", state.query.status);
  history.replaceState(null, "", url);
  try {
    const { clips, total } = await fetchClips();
    if (token !== state.listToken) return; // a newer search has started
    qError.textContent = "";
    qInput.removeAttribute("aria-invalid");
    for (const id of [...state.pollers.keys()]) stopPolling(id);
    grid.replaceChildren();
    state.clips.clear();
    state.total = total;
    for (const clip of clips) upsert(clip);
    updateSummary();
  } catch (err) {
    if (token !== state.listToken) return;
    qError.textContent = err.detail || String(err);
    qInput.setAttribute("aria-invalid", "true");
  }
}

let searchTimer = 0;
form.addEventListener("submit", (event) => {
  event.preventDefault();
  clearTimeout(searchTimer);
  runSearch();
});
qInput.addEventListener("input", () => {
  clearTimeout(searchTimer);
  searchTimer = setTimeout(runSearch, 350);
});
statusSelect.addEventListener("change", runSearch);

more.addEventListener("click", async () => {
  more.disabled = true;
  try {
    const { clips, total } = await fetchClips({ offset: grid.children.length });
    state.total = total;
    for (const clip of clips) upsert(clip);
  } catch (err) {
    toast(err.detail || String(err));
  } finally {
    more.disabled = false;
  }
});

// --- upload --------------------------------------------------------------------------------
const queue = [];
let active = 0;

function uploadRow(file) {
  const progress = h("progress", { max: "100", value: "0", "aria-label": `Upload of ${file.name}` });
  const status = h("span", { class: "upload-status", "data-role": "upload-status" }, "waiting");
  const li = h("li", { class: "upload-item", "data-state": "waiting" },
    h("span", { class: "upload-name", title: file.name }, file.name),
    h("span", { class: "upload-size muted" }, fmtBytes(file.size)),
    progress, status);
  uploadList.prepend(li);
  return { li, progress, status };
}

function finishRow(row, outcome, message, link) {
  row.li.dataset.state = outcome;
  row.status.replaceChildren(message);
  if (link) row.status.append(" ", link);
  if (outcome !== "uploaded" && outcome !== "duplicate") row.progress.value = 0;
  else row.progress.value = 100;
}

function sendFile(file, row) {
  return new Promise((resolve) => {
    const xhr = new XMLHttpRequest();
    const body = new FormData();
    body.append("file", file, file.name);
    xhr.open("POST", "/api/v1/clips");
    xhr.setRequestHeader("X-CSRF-Token", csrfToken());
    xhr.responseType = "json";
    xhr.upload.addEventListener("progress", (event) => {
      if (event.lengthComputable) row.progress.value = Math.round(99 * event.loaded / event.total);
    });
    xhr.addEventListener("loadstart", () => {
      row.li.dataset.state = "uploading";
      row.status.textContent = "uploading…";
    });
    xhr.upload.addEventListener("load", () => { row.status.textContent = "checking…"; });
    xhr.addEventListener("load", () => resolve({ status: xhr.status, body: xhr.response }));
    xhr.addEventListener("error", () => resolve({ status: 0, body: null }));
    xhr.addEventListener("abort", () => resolve({ status: -1, body: null }));
    xhr.send(body);
  });
}

function errorText(status, body) {
  const detail = body && body.detail !== undefined ? body.detail : null;
  const text = Array.isArray(detail) ? detail.map((d) => d.msg || JSON.stringify(d)).join("; ")
    : detail;
  if (status === 0) return "network error: the upload did not reach the server";
  if (status === 413) return `too large: ${text || "over the upload limit"}`;
  if (status === 401) return "you are signed out; sign in again and retry";
  if (status === 403) return text || "not allowed";
  return text || `failed (HTTP ${status})`;
}

async function upload(file, row) {
  if (file.size > state.maxBytes) {
    finishRow(row, "error",
      `too large: ${fmtBytes(file.size)} is over the limit of ${fmtBytes(state.maxBytes)}`);
    return;
  }
  const { status, body } = await sendFile(file, row);
  const segmentLink = (clip) => h("a", { href: `/clips/${clip.id}/segment` }, "open");
  if (status === 201) {
    finishRow(row, "uploaded", `uploaded as clip #${body.id}, rendering queued`,
      segmentLink(body));
    if (matchesFilters(body)) {
      state.total += 1;
      upsert(body);
    }
  } else if (status === 200) {
    finishRow(row, "duplicate", `already uploaded as clip #${body.id} (${body.name})`,
      segmentLink(body));
  } else {
    finishRow(row, "error", errorText(status, body));
  }
}

function pump() {
  while (active < UPLOAD_CONCURRENCY && queue.length) {
    const { file, row } = queue.shift();
    active += 1;
    upload(file, row).finally(() => {
      active -= 1;
      pump();
      if (!active && !queue.length) summariseUploads();
    });
  }
}

function summariseUploads() {
  const items = [...uploadList.querySelectorAll(".upload-item")];
  const n = (s) => items.filter((li) => li.dataset.state === s).length;
  const parts = [n("uploaded") && `${n("uploaded")} uploaded`,
                 n("duplicate") && `${n("duplicate")} already there`,
                 n("error") && `${n("error")} failed`].filter(Boolean);
  if (parts.length) toast(parts.join(", "));
}

function addFiles(files) {
  for (const file of files) queue.push({ file, row: uploadRow(file) });
  pump();
}

fileInput.addEventListener("change", () => {
  addFiles([...fileInput.files]);
  fileInput.value = ""; // the same file can be chosen again
});
for (const type of ["dragenter", "dragover"]) {
  dropzone.addEventListener(type, (event) => {
    event.preventDefault();
    dropzone.classList.add("dragging");
  });
}
for (const type of ["dragleave", "dragend"]) {
  dropzone.addEventListener(type, () => dropzone.classList.remove("dragging"));
}
dropzone.addEventListener("drop", (event) => {
  event.preventDefault();
  dropzone.classList.remove("dragging");
  if (event.dataTransfer?.files?.length) addFiles([...event.dataTransfer.files]);
});

// --- start ---------------------------------------------------------------------------------
for (const clip of initial.clips) upsert(clip);
updateSummary();
