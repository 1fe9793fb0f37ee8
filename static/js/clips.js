// Clips page: the library grid (posters, live render status, counts), search and filter, and
// upload of several BVH files with a progress bar and a clear outcome per file.
import { ApiError, api, h, toast } from "./api.js";
import { apiUrl, url } from "./url.js";

const initial = JSON.parse(document.getElementById("clips-data").textContent);
const grid = document.getElementById("clip-grid");
const empty = document.getElementById("clip-empty");
const more = document.getElementById("clip-more");
const totalEl = document.getElementById("clips-total");
const form = document.getElementById("clip-filters");
const qInput = document.getElementById("clip-q");
const qError = document.getElementById("clip-q-error");
const statusSelect = document.getElementById("clip-status");
const flaggedBox = document.getElementById("clip-flagged");
const orderSelect = document.getElementById("clip-order");
const bulkCount = document.getElementById("bulk-count");
const bulkResult = document.getElementById("bulk-result");
const bulkLink = document.getElementById("bulk-link");
const uploadClear = document.getElementById("upload-clear");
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
  atLeast: Boolean(initial.total_at_least), // a word search matched more than it counted
  // With atLeast, "Show more" stays until a page comes back short.
  lastPageFull: initial.clips.length >= initial.page_size,
  pageSize: initial.page_size,
  maxBytes: initial.upload_max_bytes,
  query: { q: qInput.value.trim(), status: statusSelect.value, flagged: flaggedBox.checked,
    order: orderSelect.value },
  pollers: new Map(), // id -> {timer, attempt}
  selected: new Set(), // clip ids chosen for bulk pairing
  uploadRows: new Map(), // clip id -> upload row whose status follows the render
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
    return h("img", { class: "clip-poster", src: url(clip.poster_url), alt: `Poster of ${clip.name}`,
                      loading: "lazy", width: "320", height: "180" });
  }
  const text = { pending: "Waiting to render…", rendering: "Rendering…",
                 failed: "Render failed" }[clip.render_status] || "No poster";
  return h("div", { class: `clip-poster placeholder ${clip.render_status}` }, text);
}

// Names wrap after "_", "-" and "." so the whole name shows: Bandai names differ at the end
// (dataset-1_bow_angry_001 / dataset-1_bow_happy_001), where an ellipsis would cut them.
function breakableName(name) {
  return name.split(/(?<=[_\-.])/).flatMap((part, i) => (i ? [h("wbr"), part] : [part]));
}

function reportsBlock(clip) {
  if (!clip.n_broken_reports) return null;
  const details = h("details", { class: "clip-reports" },
    h("summary", {}, h("span", { class: `badge ${clip.flagged_broken ? "failed" : "pending"}`,
      "data-role": "broken" }, `⚑ reported broken by ${plural(clip.n_broken_reports,
      "annotator")}`)),
    h("ul", { class: "clip-report-list" }, h("li", { class: "muted" }, "Loading…")),
    h("button", { type: "button", class: "small", onclick: () => clearReports(clip) },
      "Mark as dealt with"));
  details.addEventListener("toggle", async () => {
    if (!details.open) return;
    const list = details.querySelector(".clip-report-list");
    try {
      const reports = await api(`/clips/${clip.id}/reports`);
      const open = reports.filter((r) => r.open);
      list.replaceChildren(...(open.length ? open.map((r) => h("li", {},
        h("strong", {}, r.annotator), ` · ${r.reason ? r.reason.replace("_", " ") : "no reason"}`,
        r.comment ? h("q", {}, r.comment) : null))
        : [h("li", { class: "muted" }, "No open reports.")]));
    } catch (err) {
      list.replaceChildren(h("li", { class: "field-error" }, err.detail || String(err)));
    }
  });
  return details;
}

async function clearReports(clip) {
  try {
    upsert(await api(`/clips/${clip.id}/reports/clear`, { method: "POST" }));
    toast(`${clip.name}: reports marked as dealt with`);
  } catch (err) {
    toast(err.detail || String(err), 4000);
  }
}

function card(clip) {
  const href = url(`/clips/${clip.id}/segment`);
  const pick = h("input", { type: "checkbox", class: "clip-pick", id: `pick-${clip.id}`,
                            "aria-label": `Select ${clip.name} for bulk pairing` });
  pick.checked = state.selected.has(clip.id);
  pick.addEventListener("change", () => {
    if (pick.checked) state.selected.add(clip.id);
    else state.selected.delete(clip.id);
    updateBulk();
  });
  const pairMenu = h("details", { class: "clip-pair" }, h("summary", {}, "Pair…"),
    h("div", { class: "clip-pair-actions" },
      ...[["whole_clip", "Whole clip as one segment"],
        ["boundaries", "Suggested boundaries as segments"],
        ["link_inside", "Link sentences inside segments"]].map(([action, text]) =>
        h("button", { type: "button", class: "small", "data-action": action,
                      onclick: () => pairClips([clip.id], action) }, text))));
  return h("article", { class: `clip-card${clip.flagged_broken ? " flagged" : ""}`,
                        "data-clip-id": clip.id, "data-status": clip.render_status },
    h("a", { class: "clip-poster-link", href, tabindex: "-1", "aria-hidden": "true" },
      poster(clip)),
    h("div", { class: "clip-body" },
      h("div", { class: "clip-title" }, pick,
        h("h2", { class: "clip-name" }, h("a", { href, title: clip.name },
          breakableName(clip.name)))),
      h("p", { class: "clip-meta muted" },
        `${fmtDuration(clip.duration_s)} · ${clip.n_frames} frames at ${Number(
          clip.fps.toFixed(2))} fps · ${clip.rig}`),
      h("p", { class: "clip-status" },
        h("span", { class: `badge ${clip.render_status}`, "data-role": "status" },
          clip.render_status),
        " ",
        h("span", { class: "clip-counts", "data-role": "counts" },
          `${plural(clip.n_annotations, "sentence")} · ${plural(clip.n_segments, "segment")}`),
        clip.uncertainty === null || clip.uncertainty === undefined ? null
          : h("span", { class: "clip-doubt muted", "data-role": "uncertainty",
                        title: "1 − the probability of the model's best sentence for this clip; "
                          + "the uncertain task strategy asks the crowd about the highest first" },
            ` · model ${clip.uncertainty_model}: ${Math.round(100 * clip.uncertainty)} % unsure`)),
      clip.render_status === "failed" && clip.render_error
        ? h("p", { class: "field-error clip-error" }, clip.render_error) : null,
      reportsBlock(clip),
      h("p", { class: "clip-actions" },
        h("a", { href, class: "button-link" }, "Segment"),
        clip.video_url ? h("a", { href: url(clip.video_url), class: "button-link secondary" },
                           "Video") : null),
      pairMenu));
}

// --- bulk pairing ----------------------------------------------------------------------------
function updateBulk() {
  for (const id of [...state.selected]) if (!state.clips.has(id)) state.selected.delete(id);
  const n = state.selected.size;
  bulkCount.textContent = n ? `· ${plural(n, "clip")} selected` : "· no clips selected";
  for (const b of document.querySelectorAll("[data-bulk-action]")) b.disabled = n === 0;
}

async function pairClips(ids, action) {
  const actions = [action];
  if (action !== "link_inside" && bulkLink.checked) actions.push("link_inside");
  const buttons = [...document.querySelectorAll("[data-bulk-action], .clip-pair button")];
  for (const b of buttons) b.disabled = true;
  bulkResult.textContent = `Working on ${plural(ids.length, "clip")}…`;
  try {
    const results = await api("/pairing", { method: "POST", json: { clip_ids: ids, actions } });
    const segments = results.reduce((n, r) => n + r.created_segment_ids.length, 0);
    const links = results.reduce((n, r) => n + r.links.length, 0);
    const notes = results.flatMap((r) => r.notes.map((note) => `${r.clip_name}: ${note}`));
    bulkResult.replaceChildren(
      `${plural(results.length, "clip")}: ${plural(segments, "segment")} created, ` +
      `${plural(links, "sentence")} linked.`,
      notes.length ? h("ul", { class: "bulk-notes" }, notes.map((n) => h("li", {}, n))) : "");
    toast(`${plural(segments, "segment")} created, ${plural(links, "sentence")} linked`);
    for (const r of results) refreshClip(r.clip_id);
  } catch (err) {
    bulkResult.textContent = `Nothing was changed: ${err.detail || String(err)}`;
  } finally {
    for (const b of buttons) b.disabled = false;
    updateBulk();
  }
}

async function refreshClip(id) {
  try { upsert(await api(`/clips/${id}`)); } catch { /* the next search shows it */ }
}

document.getElementById("select-all").addEventListener("click", () => {
  for (const id of state.clips.keys()) state.selected.add(id);
  for (const box of grid.querySelectorAll(".clip-pick")) box.checked = true;
  updateBulk();
});
document.getElementById("select-none").addEventListener("click", () => {
  state.selected.clear();
  for (const box of grid.querySelectorAll(".clip-pick")) box.checked = false;
  updateBulk();
});
for (const button of document.querySelectorAll("[data-bulk-action]")) {
  button.addEventListener("click", () => pairClips([...state.selected], button.dataset.bulkAction));
}

function upsert(clip, { append = true } = {}) {
  const old = grid.querySelector(`[data-clip-id="${clip.id}"]`);
  state.clips.set(clip.id, clip);
  const el = card(clip);
  if (old) old.replaceWith(el);
  else if (append) grid.append(el);
  if (PENDING.has(clip.render_status)) startPolling(clip.id);
  else stopPolling(clip.id);
  followUpload(clip);
  updateSummary();
}

function updateSummary() {
  const shown = grid.children.length;
  empty.hidden = shown > 0;
  more.hidden = state.atLeast ? !state.lastPageFull : shown >= state.total;
  const { q, status } = state.query;
  const filters = [q && `sentences with “${q}”`, status && `render status ${status}`,
    state.query.flagged && "reported broken"].filter(Boolean).join(", ");
  const count = state.atLeast ? `at least ${plural(state.total, "clip")}`
    : plural(state.total, "clip");
  totalEl.textContent = `${count}${filters ? ` matching ${filters}` : ""}` +
    (state.query.order === "uncertain" ? ", the model's least sure first" : "") +
    (shown < state.total || state.atLeast ? ` (showing ${shown})` : "");
}

function matchesFilters(clip) {
  // Only the status filter can be checked here; a new clip has no sentences yet.
  if (state.query.q || state.query.flagged) return false;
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
      if (!before) {
        followUpload(clip); // an upload filtered out of the grid: only its row follows
        if (!PENDING.has(clip.render_status)) { stopPolling(id); return; }
      } else if (before.render_status !== clip.render_status ||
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
  if (state.query.flagged) params.set("flagged", "true");
  if (state.query.order !== "oldest") params.set("order", state.query.order);
  const response = await fetch(apiUrl(`/clips?${params}`), { credentials: "same-origin" });
  const body = await response.json().catch(() => null);
  if (!response.ok) throw new ApiError(response.status, body?.detail ?? response.statusText);
  return { clips: body, total: Number(response.headers.get("X-Total-Count") || body.length),
           atLeast: response.headers.get("X-Total-Count-At-Least") === "true" };
}

async function runSearch() {
  const token = ++state.listToken;
  state.query = { q: qInput.value.trim(), status: statusSelect.value,
                  flagged: flaggedBox.checked, order: orderSelect.value };
  const here = new URL(window.location.href);
  here.search = "";
  if (state.query.q) here.searchParams.set("q", state.query.q);
  if (state.query.status) here.searchParams.set("render_status", state.query.status);
  if (state.query.flagged) here.searchParams.set("flagged", "true");
  if (state.query.order !== "oldest") here.searchParams.set("order", state.query.order);
  history.replaceState(null, "", here);
  try {
    const { clips, total, atLeast } = await fetchClips();
    if (token !== state.listToken) return; // a newer search has started
    qError.textContent = "";
    qInput.removeAttribute("aria-invalid");
    for (const id of [...state.pollers.keys()]) stopPolling(id);
    grid.replaceChildren();
    state.clips.clear();
    state.total = total;
    state.atLeast = atLeast;
    state.lastPageFull = clips.length >= state.pageSize;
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
flaggedBox.addEventListener("change", runSearch);
orderSelect.addEventListener("change", runSearch);
document.addEventListener("keydown", (event) => {
  if (event.key !== "/" || event.ctrlKey || event.metaKey || event.altKey) return;
  const t = event.target;
  if (t instanceof HTMLElement && (t.isContentEditable || ["INPUT", "TEXTAREA", "SELECT"]
    .includes(t.tagName))) return;
  event.preventDefault(); // focus moves to the search box: the "/" must not land in it
  qInput.focus();
  qInput.select();
});

more.addEventListener("click", async () => {
  more.disabled = true;
  try {
    const { clips, total, atLeast } = await fetchClips({ offset: grid.children.length });
    state.total = total;
    state.atLeast = atLeast;
    state.lastPageFull = clips.length >= state.pageSize;
    for (const clip of clips) upsert(clip);
    updateSummary();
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
  const dismiss = h("button", { type: "button", class: "upload-dismiss small",
                                "aria-label": `Dismiss ${file.name}`, title: "Dismiss" }, "×");
  const li = h("li", { class: "upload-item", "data-state": "waiting" },
    h("span", { class: "upload-name", title: file.name }, file.name),
    h("span", { class: "upload-size muted" }, fmtBytes(file.size)),
    progress, status, dismiss);
  const row = { li, progress, status, clipId: null };
  dismiss.addEventListener("click", () => dismissRow(row));
  uploadList.prepend(li);
  return row;
}

function dismissRow(row) {
  if (row.clipId !== null) state.uploadRows.delete(row.clipId);
  row.li.remove();
  updateUploadTools();
}

const FINISHED = new Set(["uploaded", "duplicate", "error"]);
function updateUploadTools() {
  uploadClear.hidden = ![...uploadList.children].some((li) => FINISHED.has(li.dataset.state));
}
uploadClear.addEventListener("click", () => {
  for (const li of [...uploadList.children]) {
    if (FINISHED.has(li.dataset.state)) li.querySelector(".upload-dismiss").click();
  }
});

// An uploaded clip's row says what its render is doing, until the video is ready.
const RENDER_TEXT = { pending: "rendering queued", rendering: "rendering…", ready: "video ready",
                      failed: "render failed" };
function followUpload(clip) {
  const row = state.uploadRows.get(clip.id);
  if (!row) return;
  row.render.textContent = RENDER_TEXT[clip.render_status] || clip.render_status;
  row.li.dataset.render = clip.render_status;
  if (!PENDING.has(clip.render_status)) state.uploadRows.delete(clip.id);
}

function finishRow(row, outcome, message, link) {
  row.li.dataset.state = outcome;
  row.status.replaceChildren(message);
  if (link) row.status.append(" ", link);
  if (outcome !== "uploaded" && outcome !== "duplicate") row.progress.value = 0;
  else row.progress.value = 100;
  updateUploadTools();
}

function sendFile(file, row) {
  return new Promise((resolve) => {
    const xhr = new XMLHttpRequest();
    const body = new FormData();
    body.append("file", file, file.name);
    xhr.open("POST", apiUrl("/clips"));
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
  const segmentLink = (clip) => h("a", { href: url(`/clips/${clip.id}/segment`) }, "open");
  if (status === 201) {
    row.render = h("span", { class: "upload-render", "data-role": "render" }, "");
    finishRow(row, "uploaded", `uploaded as clip #${body.id} · `);
    row.status.append(row.render, " · ", segmentLink(body));
    row.clipId = body.id;
    state.uploadRows.set(body.id, row);
    followUpload(body);
    if (matchesFilters(body)) {
      state.total += 1;
      upsert(body);
    } else startPolling(body.id); // not in the grid, but its row still follows the render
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
updateBulk();
