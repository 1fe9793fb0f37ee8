// Review page: a queue of sentences (filters: status, annotator, agreement flag), the clip's
// video cued at the current sentence's time, approve (A) and reject (R, with a reason) from the
// keyboard, and bulk verdicts by selection, annotator or flag. Every sentence, name and reason
// is put in the page as text (h()).
import { ApiError, api, h, toast } from "./api.js";
import { apiUrl, url } from "./url.js";

const config = JSON.parse(document.getElementById("review-config").textContent);
const $ = (id) => document.getElementById(id);
const video = $("rv-video");
const PAGE = 50;
const LEAD_S = 1.0; // play from a second before the sentence's time...
const TAIL_S = 2.0; // ...to two seconds after it

const state = {
  items: [], // AnnotationListItem, in queue order
  total: 0,
  current: null, // id
  selected: new Set(),
  filters: { status: config.status, annotator: config.annotator, flag: config.flag },
  loadSeq: 0,
  busy: false,
  stopAt: null,
};

const fmt = (t) => `${t.toFixed(2)} s`;
const plural = (n, one, many = `${one}s`) => `${n} ${n === 1 ? one : many}`;
const itemById = (id) => state.items.find((a) => a.id === id) || null;
const isTyping = (el) => el instanceof HTMLElement && (el.isContentEditable ||
  ["TEXTAREA", "SELECT"].includes(el.tagName) ||
  (el.tagName === "INPUT" && !["checkbox", "radio", "button", "submit"].includes(el.type)));

// --- queue ---------------------------------------------------------------------------------
function query(offset = 0) {
  const params = new URLSearchParams({ offset: String(offset), limit: String(PAGE) });
  const { status, annotator, flag } = state.filters;
  if (status && status !== "all") params.set("status", status);
  if (annotator) params.set("annotator", annotator);
  if (flag) params.set("flag", flag);
  return params;
}

async function fetchPage(offset) {
  const response = await fetch(apiUrl(`/annotations?${query(offset)}`),
    { credentials: "same-origin" });
  const body = await response.json().catch(() => null);
  if (!response.ok) throw new ApiError(response.status, body?.detail ?? response.statusText);
  return { items: body, total: Number(response.headers.get("X-Total-Count") || body.length) };
}

async function loadQueue({ keep = false } = {}) {
  const seq = ++state.loadSeq;
  syncUrl();
  try {
    const { items, total } = await fetchPage(0);
    if (seq !== state.loadSeq) return;
    $("rv-filter-error").textContent = "";
    state.items = items;
    state.total = total;
    if (!keep || !itemById(state.current)) state.current = items.length ? items[0].id : null;
    for (const id of [...state.selected]) if (!itemById(id)) state.selected.delete(id);
    renderQueue();
    showCurrent();
  } catch (err) {
    if (seq !== state.loadSeq) return;
    $("rv-filter-error").textContent = err.detail || String(err);
  }
}

function syncUrl() {
  const here = new URL(window.location.href);
  here.search = "";
  const { status, annotator, flag } = state.filters;
  if (status !== "pending") here.searchParams.set("status", status);
  if (annotator) here.searchParams.set("annotator", annotator);
  if (flag) here.searchParams.set("flag", flag);
  history.replaceState(null, "", here);
}

function queueItem(a) {
  const pick = h("input", { type: "checkbox", class: "rv-pick",
                            "aria-label": `Tick for a bulk verdict: ${a.sentence}` });
  pick.checked = state.selected.has(a.id);
  pick.addEventListener("change", () => {
    if (pick.checked) state.selected.add(a.id); else state.selected.delete(a.id);
    $("rv-n-selected").textContent = String(state.selected.size);
  });
  const current = a.id === state.current;
  return h("li", { class: `rv-item${current ? " current" : ""}`, "data-id": a.id,
                   "data-status": a.status },
    pick,
    h("button", { type: "button", class: "rv-open", "aria-current": current ? "true" : null,
                  onclick: () => select(a.id) },
      h("span", { class: "rv-item-text" }, a.sentence),
      h("span", { class: "rv-item-meta muted" },
        `${a.annotator} · ${a.clip_name} · ${fmt(a.time_s)}`),
      h("span", { class: `badge review-${a.status}` }, a.status),
      a.annotator_flags.length
        ? h("span", { class: "badge failed" }, a.annotator_flags.join(", ")) : null));
}

function renderQueue() {
  const list = $("rv-queue");
  list.replaceChildren(...(state.items.length ? state.items.map(queueItem)
    : [h("li", { class: "muted" }, "No sentences match: nothing to review here.")]));
  $("rv-total").textContent = `(${state.total})`;
  $("rv-more").hidden = state.items.length >= state.total;
  $("rv-n-selected").textContent = String(state.selected.size);
}

function select(id) {
  state.current = id;
  closeReject();
  for (const li of $("rv-queue").children) {
    const on = Number(li.dataset.id) === id;
    li.classList.toggle("current", on);
    li.querySelector(".rv-open")?.setAttribute("aria-current", on ? "true" : "false");
    if (on) li.scrollIntoView({ block: "nearest" });
  }
  showCurrent();
}

function move(step) {
  if (!state.items.length) return;
  const at = state.items.findIndex((a) => a.id === state.current);
  const next = Math.max(0, Math.min(state.items.length - 1, at + step));
  select(state.items[next].id);
}

// --- the current sentence and its video -----------------------------------------------------
function showCurrent() {
  const a = itemById(state.current);
  const box = $("rv-current");
  for (const id of ["rv-approve", "rv-reject", "rv-replay"]) $(id).disabled = !a;
  $("rv-undo").disabled = !a || a.status === "pending";
  loadHistory(a);
  document.body.dataset.current = a ? String(a.id) : "";
  if (!a) {
    box.replaceChildren(h("p", { class: "muted" }, "Nothing selected."));
    video.hidden = true;
    video.removeAttribute("src");
    $("rv-no-video").hidden = false;
    $("rv-no-video").textContent = "Choose a sentence from the queue.";
    return;
  }
  box.replaceChildren(
    h("p", { class: "rv-sentence" }, h("q", {}, a.sentence)),
    h("p", { class: "muted" }, `${a.annotator} (subject “${a.subject}”) at ${fmt(a.time_s)} of `,
      h("a", { href: url(`/clips/${a.clip_id}/segment`) }, a.clip_name),
      ` · ${a.clip_duration_s.toFixed(1)} s`),
    h("p", {}, h("span", { class: `badge review-${a.status}` }, a.status),
      a.review_reason ? h("span", { class: "muted" }, ` ${a.review_reason}`) : null,
      a.reviewer ? h("span", { class: "muted" }, ` · by ${a.reviewer}`) : null,
      a.annotator_flags.length ? h("span", { class: "badge failed" },
        ` ${a.annotator_flags.join(", ")}`) : null));
  if (a.video_url) {
    $("rv-no-video").hidden = true;
    video.hidden = false;
    const cue = () => playAround(a);
    const src = url(a.video_url);
    if (video.getAttribute("src") !== src) {
      video.addEventListener("loadedmetadata", cue, { once: true });
      video.src = src;
    } else cue();
  } else {
    video.pause();
    video.hidden = true;
    $("rv-no-video").hidden = false;
    $("rv-no-video").textContent = "This clip has no video yet: read the sentence and the time.";
  }
}

function playAround(a) {
  video.currentTime = Math.max(0, a.time_s - LEAD_S);
  state.stopAt = Math.min(a.clip_duration_s, a.time_s + TAIL_S);
  video.play().catch(() => {});
}

video.addEventListener("timeupdate", () => {
  if (state.stopAt !== null && video.currentTime >= state.stopAt) {
    video.pause();
    state.stopAt = null;
  }
});

function togglePlay() {
  const a = itemById(state.current);
  if (!a || video.hidden) return;
  if (video.paused) playAround(a); else video.pause();
}

// --- history: every verdict, undo, edit and fix of the current sentence ----------------------
const HISTORY_WORDS = { approved: "approved", rejected: "rejected",
  "verdict-undone": "verdict undone", edited: "edited", fixed: "fixed by its author" };
let historySeq = 0;

function historyEntry(e) {
  const when = new Date(e.created_at).toLocaleString(undefined,
    { dateStyle: "medium", timeStyle: "short" });
  return h("li", { "data-kind": e.kind },
    h("strong", {}, HISTORY_WORDS[e.kind] || e.kind), ` by ${e.actor ?? "a deleted user"}, ${when}`,
    e.reason ? h("span", { class: "muted" }, ` · “${e.reason}”`) : null,
    e.old_sentence !== null && e.new_sentence !== null
      ? h("div", { class: "rv-history-text" }, h("del", {}, e.old_sentence), " → ",
        h("ins", {}, e.new_sentence)) : null);
}

async function loadHistory(a) {
  const seq = ++historySeq;
  const list = $("rv-history-list");
  if (!a) {
    list.replaceChildren();
    $("rv-history-count").textContent = "";
    return;
  }
  try {
    const events = await api(`/annotations/${a.id}/history`);
    if (seq !== historySeq) return;
    $("rv-history-count").textContent = `(${events.length})`;
    list.replaceChildren(...(events.length ? events.map(historyEntry)
      : [h("li", { class: "muted" }, "Not reviewed or changed since it was written.")]));
  } catch (err) {
    if (seq === historySeq) list.replaceChildren(h("li", { class: "field-error" },
      `Could not read the history: ${err.detail || String(err)}`));
  }
}

async function undoVerdict() {
  const a = itemById(state.current);
  if (!a || a.status === "pending" || state.busy) return;
  state.busy = true;
  try {
    const updated = await api(`/annotations/${a.id}/review`, { method: "DELETE" });
    status(`Verdict undone: “${a.sentence}” is pending again`, "ok");
    Object.assign(a, updated);
    refreshCounts();
    renderQueue();
    select(a.id);
  } catch (err) {
    status(`Not undone: ${err.detail || String(err)}`, "error");
  } finally {
    state.busy = false;
  }
}
$("rv-undo").addEventListener("click", undoVerdict);

// --- verdicts ------------------------------------------------------------------------------
function status(text, kind = "") {
  const el = $("rv-status");
  el.textContent = text;
  el.className = `rv-status ${kind}`.trim();
}

async function review(verdict, reason = null) {
  const a = itemById(state.current);
  if (!a || state.busy) return;
  state.busy = true;
  try {
    const updated = await api(`/annotations/${a.id}/review`, { method: "POST",
      json: { verdict, reason } });
    status(`${verdict === "approved" ? "Approved" : "Rejected"}: “${a.sentence}”`, "ok");
    refreshCounts();
    const at = state.items.indexOf(a);
    const stays = state.filters.status === "all" || state.filters.status === updated.status;
    if (stays) {
      Object.assign(a, updated);
      renderQueue();
      move(1);
    } else {
      state.items.splice(at, 1);
      state.selected.delete(a.id);
      state.total -= 1;
      const next = state.items[Math.min(at, state.items.length - 1)];
      state.current = next ? next.id : null;
      renderQueue();
      showCurrent();
      if (!state.items.length && state.total > 0) loadQueue();
    }
  } catch (err) {
    status(`Not saved: ${err.detail || String(err)}`, "error");
  } finally {
    state.busy = false;
  }
}

function openReject() {
  if (!itemById(state.current)) return;
  const form = $("rv-reject-form");
  form.hidden = false;
  $("rv-reason-error").textContent = "";
  $("rv-reason").focus();
}

function closeReject() {
  $("rv-reject-form").hidden = true;
  $("rv-reason").value = "";
  $("rv-reason-error").textContent = "";
}

$("rv-reject-form").addEventListener("submit", async (event) => {
  event.preventDefault();
  const reason = $("rv-reason").value.trim();
  if (!reason) {
    $("rv-reason-error").textContent = "Give a reason: the annotator sees it and can fix the sentence.";
    $("rv-reason").focus();
    return;
  }
  closeReject();
  await review("rejected", reason);
});
$("rv-reason").addEventListener("keydown", (event) => {
  // 1..n with the box still empty: reject with that common reason.
  const quick = document.querySelectorAll(".rv-quick-reason");
  const n = Number(event.key);
  if (!$("rv-reason").value && Number.isInteger(n) && n >= 1 && n <= quick.length &&
      !event.ctrlKey && !event.metaKey && !event.altKey) {
    event.preventDefault();
    quick[n - 1].click();
    return;
  }
  if (event.key === "Escape") {
    event.preventDefault();
    event.stopPropagation();
    closeReject();
    $("rv-reject").focus();
  }
});
for (const button of document.querySelectorAll(".rv-quick-reason")) {
  button.addEventListener("click", () => {
    $("rv-reason").value = button.dataset.reason;
    $("rv-reject-form").requestSubmit();
  });
}
$("rv-reject-cancel").addEventListener("click", closeReject);
$("rv-approve").addEventListener("click", () => review("approved"));
$("rv-reject").addEventListener("click", openReject);
$("rv-replay").addEventListener("click", togglePlay);
$("rv-prev").addEventListener("click", () => move(-1));
$("rv-next").addEventListener("click", () => move(1));
$("rv-more").addEventListener("click", async () => {
  try {
    const { items, total } = await fetchPage(state.items.length);
    state.items.push(...items.filter((a) => !itemById(a.id)));
    state.total = total;
    renderQueue();
  } catch (err) {
    toast(err.detail || String(err), 4000);
  }
});

// --- bulk ------------------------------------------------------------------------------------
let pendingBulk = null;

function bulkBody() {
  const scope = document.querySelector('input[name="scope"]:checked').value;
  const verdict = $("rv-bulk-verdict").value;
  const reason = $("rv-bulk-reason").value.trim();
  const errors = [];
  for (const id of ["rv-bulk-error", "rv-bulk-annotator-error", "rv-bulk-reason-error"]) {
    $(id).textContent = "";
  }
  const body = { verdict, reason: reason || null };
  let what = "";
  if (scope === "selected") {
    if (!state.selected.size) errors.push(["rv-bulk-error", "Tick sentences in the queue first."]);
    body.annotation_ids = [...state.selected];
    body.status = null;
    what = plural(state.selected.size, "ticked sentence");
  } else if (scope === "annotator") {
    const name = $("rv-bulk-annotator").value.trim();
    if (!name) errors.push(["rv-bulk-annotator-error", "Name the annotator."]);
    body.annotator = name;
    what = `every pending sentence of ${name}`;
  } else {
    body.flag = $("rv-bulk-flag").value;
    what = `every pending sentence of the annotators flagged “${body.flag}”`;
  }
  if (verdict === "rejected" && !reason) {
    errors.push(["rv-bulk-reason-error", "A rejection needs a reason: the annotators see it."]);
  }
  return { body, what, errors, scope };
}

async function countMatching(body, scope) {
  if (scope === "selected") return body.annotation_ids.length;
  const params = new URLSearchParams({ status: "pending", limit: "1" });
  if (body.annotator) params.set("annotator", body.annotator);
  if (body.flag) params.set("flag", body.flag);
  const response = await fetch(apiUrl(`/annotations?${params}`), { credentials: "same-origin" });
  if (!response.ok) {
    const data = await response.json().catch(() => null);
    throw new ApiError(response.status, data?.detail ?? response.statusText);
  }
  return Number(response.headers.get("X-Total-Count") || 0);
}

$("rv-bulk").addEventListener("submit", async (event) => {
  event.preventDefault();
  const { body, what, errors, scope } = bulkBody();
  for (const [id, message] of errors) $(id).textContent = message; // every problem at once
  if (errors.length) return;
  try {
    const n = await countMatching(body, scope);
    if (!n) {
      $("rv-bulk-error").textContent = `No pending sentences match (${what}).`;
      return;
    }
    pendingBulk = body;
    const verb = body.verdict === "approved" ? "Approve" : "Reject";
    // "Approve the 2 ticked sentences?", "Reject 4 sentences (every pending sentence of ...)?"
    $("rv-bulk-question").textContent = scope === "selected"
      ? `${verb} the ${what}?` : `${verb} ${plural(n, "sentence")} (${what})?`;
    $("rv-bulk-confirm").hidden = false;
    $("rv-bulk-yes").focus();
  } catch (err) {
    $("rv-bulk-error").textContent = err.detail || String(err);
  }
});
$("rv-bulk-no").addEventListener("click", () => {
  pendingBulk = null;
  $("rv-bulk-confirm").hidden = true;
});
$("rv-bulk-yes").addEventListener("click", async () => {
  const body = pendingBulk;
  pendingBulk = null;
  $("rv-bulk-confirm").hidden = true;
  if (!body) return;
  try {
    const result = await api("/annotations/bulk-review", { method: "POST", json: body });
    $("rv-bulk-result").textContent = `${result.verdict === "approved" ? "Approved" : "Rejected"} ` +
      `${plural(result.n_matched, "sentence")} (${result.n_changed} changed).`;
    state.selected.clear();
    await Promise.all([loadQueue({ keep: true }), refreshCounts()]);
  } catch (err) {
    $("rv-bulk-error").textContent = err.detail || String(err);
  }
});

// --- counts and flags -------------------------------------------------------------------------
async function refreshCounts() {
  try {
    const summary = await api("/review/summary");
    const c = summary.counts;
    $("rv-counts").textContent =
      `${c.pending} pending · ${c.approved} approved · ${c.rejected} rejected`;
    const list = $("rv-flagged");
    list.replaceChildren(...(summary.flagged.length ? summary.flagged.map((f) =>
      h("li", {}, h("strong", {}, f.annotator), " ",
        ...f.flags.map((flag) => h("span", { class: "badge failed" }, flag)),
        h("button", { type: "button", class: "small rv-flag-open",
                      onclick: () => showAnnotator(f.annotator) },
        `Review ${plural(f.n_pending, "pending sentence")}`)))
      : [h("li", { class: "muted" }, "No annotator is flagged.")]));
  } catch (err) {
    $("rv-counts").textContent = `Could not read the counts: ${err.detail || String(err)}`;
  }
}

function showAnnotator(name) {
  state.filters = { status: "pending", annotator: name, flag: "" };
  writeFilters();
  $("rv-bulk-annotator").value = name;
  loadQueue();
}

// --- filters -------------------------------------------------------------------------------
function writeFilters() {
  $("rv-status-filter").value = state.filters.status;
  $("rv-annotator-filter").value = state.filters.annotator;
  $("rv-flag-filter").value = state.filters.flag;
}

function readFilters() {
  state.filters = { status: $("rv-status-filter").value,
                    annotator: $("rv-annotator-filter").value.trim(),
                    flag: $("rv-flag-filter").value };
  loadQueue();
}
let filterTimer = 0;
$("rv-status-filter").addEventListener("change", readFilters);
$("rv-flag-filter").addEventListener("change", readFilters);
$("rv-annotator-filter").addEventListener("input", () => {
  clearTimeout(filterTimer);
  filterTimer = setTimeout(readFilters, 350);
});
$("rv-filters").addEventListener("submit", (event) => { event.preventDefault(); readFilters(); });

// --- keyboard --------------------------------------------------------------------------------
document.addEventListener("keydown", (event) => {
  if (event.defaultPrevented || event.ctrlKey || event.metaKey || event.altKey) return;
  const target = event.target;
  if (isTyping(target)) {
    if (event.key === "Escape") target.blur();
    return;
  }
  const onControl = target instanceof HTMLElement && ["BUTTON", "A", "SUMMARY"]
    .includes(target.tagName);
  const key = event.key;
  let handled = true;
  if (key === "j" || key === "J" || key === "ArrowDown") move(1);
  else if (key === "k" || key === "K" || key === "ArrowUp") move(-1);
  else if (key === "a" || key === "A") review("approved");
  else if (key === "r" || key === "R") openReject(); // focus goes to the reason: never type "r"
  else if (key === "u" || key === "U") undoVerdict();
  else if (key === "x" || key === "X") {
    const box = $("rv-queue").querySelector(`li[data-id="${state.current}"] .rv-pick`);
    if (box) { box.checked = !box.checked; box.dispatchEvent(new Event("change")); }
  } else if ((key === " " || event.code === "Space") && !onControl) togglePlay();
  else if (key === "Escape") closeReject();
  else handled = false;
  if (handled) event.preventDefault();
});

writeFilters();
if (config.annotator) $("rv-bulk-annotator").value = config.annotator;
loadQueue();
refreshCounts();
