// Describe page: send a BVH (an uploaded file, or a library clip's stored BVH) to
// POST /api/v1/describe and show the top-k sentences with the probability that each describes
// the motion (the model's calibrated estimate), "not sure" when it cannot tell motions apart,
// the motion symbols behind them and, on request, a timeline of the motions in the clip.
// Every piece of user text is added as a text node (h()).
import { api, ApiError, h } from "./api.js";
import { url } from "./url.js";

const $ = (id) => document.getElementById(id);
const form = $("describe-form");
const libraryOn = form.dataset.library === "on";
let clips = new Map(); // id -> clip JSON

const percent = (p) => `${Math.round(100 * Math.min(Math.max(Number(p) || 0, 0), 1))}%`;

const source = () => (libraryOn ? form.querySelector('input[name="source"]:checked').value
  : "upload");

function clearErrors() {
  for (const id of ["file-error", "clip-error", "range-error", "k-error", "describe-error"]) {
    const el = $(id);
    if (el) el.textContent = "";
  }
  for (const el of form.querySelectorAll("[aria-invalid]")) el.removeAttribute("aria-invalid");
}

function fieldError(id, input, message) {
  $(id).textContent = message;
  if (input) {
    input.setAttribute("aria-invalid", "true");
    input.focus();
  }
}

// --- video of a library clip --------------------------------------------------------------
let previewSeq = 0; // the upload whose preview video is being followed (followPreview)

function showVideo(clip) {
  const box = $("describe-video");
  const player = $("describe-player");
  if (!clip || !clip.video_url) {
    box.hidden = true;
    player.removeAttribute("src");
    return;
  }
  const src = url(clip.video_url);
  if (player.getAttribute("src") !== src) {
    player.src = src;
    if (clip.poster_url) player.poster = url(clip.poster_url);
  }
  box.hidden = false;
}

function seekToRange() {
  const player = $("describe-player");
  const start = parseFloat($("describe-start").value);
  if (!$("describe-video").hidden && Number.isFinite(start)) player.currentTime = start;
}

async function loadClips() {
  const select = $("describe-clip");
  try {
    const list = await api("/clips?limit=500");
    clips = new Map(list.map((c) => [String(c.id), c]));
    select.replaceChildren(h("option", { value: "" }, list.length ? "Choose a clip…"
      : "The library is empty"),
    ...list.map((c) => h("option", { value: c.id },
      `${c.name} · ${c.duration_s.toFixed(1)} s${c.render_status === "ready" ? "" : ` · video ${c.render_status}`}`)));
    const wanted = new URLSearchParams(location.search).get("clip");
    if (wanted && clips.has(wanted)) {
      form.querySelector('input[name="source"][value="library"]').checked = true;
      select.value = wanted;
      syncSource();
    }
  } catch (e) {
    select.replaceChildren(h("option", { value: "" }, "Could not load the library"));
    $("clip-error").textContent = e.message;
  }
}

function syncSource() {
  const which = source();
  for (const box of form.querySelectorAll(".source")) {
    box.hidden = !box.classList.contains(`source-${which}`);
  }
  showVideo(which === "library" ? clips.get($("describe-clip").value) : null);
}

// --- request ------------------------------------------------------------------------------
async function bvhOf(clip) {
  const bvhUrl = form.dataset.clipBvhUrl.replace("{clip_id}", encodeURIComponent(clip.id));
  const response = await fetch(bvhUrl, { credentials: "same-origin" });
  if (!response.ok) throw new ApiError(response.status, `could not fetch the clip's BVH (${response.status})`);
  return response.blob();
}

function readRange() {
  const startText = $("describe-start").value.trim();
  const endText = $("describe-end").value.trim();
  const start = startText === "" ? null : Number(startText);
  const end = endText === "" ? null : Number(endText);
  if ((start !== null && !(start >= 0)) || $("describe-start").validity.badInput) {
    return { error: ["describe-start", "Start must be a number of seconds, 0 or more."] };
  }
  if ((end !== null && !(end > 0)) || $("describe-end").validity.badInput) {
    return { error: ["describe-end", "End must be a positive number of seconds."] };
  }
  if (start !== null && end !== null && end <= start) {
    return { error: ["describe-end", `End (${end} s) must be after start (${start} s).`] };
  }
  return { start, end };
}

// Results of an earlier request must not sit beside an error about the new one.
function hideResult() {
  $("result").hidden = true;
  $("result-hint").hidden = false;
  $("timeline").hidden = true;
  previewSeq++; // an earlier upload's preview stops being followed
  $("preview-status").hidden = true;
}

async function describe(event) {
  event.preventDefault();
  clearErrors();
  const data = new FormData();
  const which = source();
  let clip = null;
  const problems = []; // every problem at once: [error id, input, message]
  if (which === "upload") {
    const file = $("describe-file").files[0];
    if (!file) problems.push(["file-error", $("describe-file"), "Choose a BVH file to describe."]);
    else data.append("file", file, file.name);
  } else {
    clip = clips.get($("describe-clip").value);
    if (!clip) problems.push(["clip-error", $("describe-clip"), "Choose a clip from the library."]);
  }
  const range = readRange();
  if (range.error) problems.push(["range-error", $(range.error[0]), range.error[1]]);
  const k = Number($("describe-k").value);
  const maxK = Number($("describe-k").max);
  if (!Number.isInteger(k) || k < 1 || k > maxK) {
    problems.push(["k-error", $("describe-k"), `k must be a whole number from 1 to ${maxK}.`]);
  }
  if (problems.length) {
    hideResult();
    for (const [id, input, message] of [...problems].reverse()) fieldError(id, input, message);
    return; // fieldError focused each in reverse, so the first problem has the focus
  }
  if (range.start !== null) data.append("start_s", String(range.start));
  if (range.end !== null) data.append("end_s", String(range.end));
  data.append("k", String(k));
  const subject = $("describe-subject").value.trim();
  if (subject) data.append("subject", subject);
  if ($("describe-timeline").checked) data.append("timeline", "true");
  // A preview is for uploads; a library clip has its own video.
  if (!clip && $("describe-preview").checked) data.append("preview", "true");

  const button = $("describe-submit");
  button.disabled = true;
  button.textContent = "Describing…";
  $("no-model").hidden = true;
  try {
    if (clip) data.append("file", await bvhOf(clip), `${clip.name}`);
    const result = await api("/describe", { method: "POST", form: data });
    showResult(result, clip, range);
  } catch (e) {
    showError(e, which);
  } finally {
    button.disabled = false;
    button.textContent = "Describe";
  }
}

function showError(e, which) {
  hideResult();
  if (e instanceof ApiError && e.status === 409) {
    const box = $("no-model");
    box.replaceChildren(h("strong", {}, "No model yet. "), String(e.message),
      h("br"), "A researcher can train one on the ", h("a", { href: url("/models") }, "Models page"),
      ".");
    box.hidden = false;
    $("result").hidden = true;
    $("result-hint").hidden = true;
    return;
  }
  const message = e instanceof ApiError ? e.message : `Could not describe: ${e.message}`;
  const client = e instanceof ApiError && e.status >= 400 && e.status < 500
    && e.status !== 401 && e.status !== 403;
  const target = which === "upload" ? ["file-error", $("describe-file")]
    : ["clip-error", $("describe-clip")];
  if (client && (e.status === 413 || /BVH|\bfile\b|upload/i.test(message))) {
    fieldError(...target, message); // the reader's message, next to the file
  } else if (client && /^k\b/.test(message)) {
    fieldError("k-error", $("describe-k"), message);
  } else if (client && /start_s|end_s|\bstart\b|segment \[/.test(message)) {
    fieldError("range-error", $("describe-start"), message);
  } else if (client) {
    fieldError(...target, message);
  } else {
    $("describe-error").textContent = message;
  }
}

// --- result -------------------------------------------------------------------------------
// Researchers follow a segment id to its clip's segment page (/describe/segments/{id}
// redirects to /clips/{clip_id}/segment#segment-{id}); others see the ids only.
const linkSegments = form.dataset.linkSegments === "on";

function segmentLink(id) {
  const text = `segment ${id}`;
  if (!linkSegments) return h("span", { class: "segment-ref" }, text);
  return h("a", { class: "segment-ref", href: url(`/describe/segments/${encodeURIComponent(id)}`) },
    text);
}

function sentenceItems(sentences) {
  if (!sentences.length) return [h("li", { class: "muted" }, "The model found no sentence.")];
  return sentences.map((s, i) => h("li", { class: "sentence" },
    h("span", { class: "rank", "aria-hidden": "true" }, `${i + 1}.`),
    h("span", { class: "sentence-text" }, s.text),
    h("span", { class: "prob", title: "how likely this sentence describes the motion" },
      h("span", { class: "prob-bar", style: `width:${percent(s.probability)}` })),
    h("span", { class: "prob-value" }, percent(s.probability))));
}

function showTimeline(pieces, clip) {
  const box = $("timeline");
  const strip = $("timeline-strip");
  const detail = $("timeline-detail");
  if (!pieces || !pieces.length) {
    box.hidden = true;
    return;
  }
  const start = pieces[0].start_s;
  const total = Math.max(pieces[pieces.length - 1].end_s - start, 1e-6);
  const player = $("describe-player");
  const choose = (piece, button) => {
    for (const b of strip.querySelectorAll("button")) b.setAttribute("aria-pressed", "false");
    button.setAttribute("aria-pressed", "true");
    const top = piece.sentences[0];
    detail.replaceChildren(...[
      h("strong", {}, `${piece.start_s.toFixed(2)}–${piece.end_s.toFixed(2)} s: `),
      top ? `${top.text} (${percent(top.probability)})` : "no sentence",
      piece.not_sure ? h("span", { class: "badge not-sure-badge" }, "not sure") : null,
      piece.sentences.length > 1 ? h("span", { class: "muted" },
        ` · also: ${piece.sentences.slice(1).map((s) => s.text).join("; ")}`) : null,
    ].filter((part) => part !== null));
    if (!$("describe-video").hidden) {
      player.currentTime = piece.start_s;
      player.play().catch(() => {});
    }
  };
  // Each bar placed to scale on the clip's time; its number matches the list below, which
  // stays readable however many (and however short) the pieces are.
  const at = (t) => `${(100 * (t - start) / total).toFixed(3)}%`;
  const buttons = pieces.map((piece, i) => {
    const top = piece.sentences[0];
    const label = top ? top.text : "?";
    const button = h("button", {
      type: "button",
      class: `timeline-piece${piece.not_sure ? " unsure" : ""}`,
      role: "listitem",
      "aria-pressed": "false",
      "data-start": String(piece.start_s),
      style: `left:${at(piece.start_s)};width:${at(start + piece.end_s - piece.start_s)}`,
      title: `${i + 1}. ${piece.start_s.toFixed(2)}–${piece.end_s.toFixed(2)} s: ${label}`,
      "aria-label": `${i + 1}. ${piece.start_s.toFixed(2)}–${piece.end_s.toFixed(2)} s: ${label}`,
      onclick: () => choose(piece, button),
    }, h("span", { class: "timeline-index" }, `${i + 1}`), h("span", { class: "timeline-text" }, label));
    return button;
  });
  strip.replaceChildren(...buttons);
  box.hidden = false; // shown before measuring: a hidden strip is 0 px wide
  // About one label per 70 px, so a phone's ruler is not crowded (3 to 8 labels).
  const maxTicks = Math.min(8, Math.max(3, Math.floor(strip.clientWidth / 70)));
  $("timeline-ruler").replaceChildren(...rulerTicks(start, start + total, maxTicks).map((t) =>
    h("span", {
      class: (t - start) / total > 0.9 ? "ruler-tick at-end" : "ruler-tick",
      style: `left:${at(t)}`,
    }, `${Number(t.toFixed(2))} s`)));
  $("timeline-list").replaceChildren(...pieces.map((piece, i) => {
    const top = piece.sentences[0];
    return h("li", { class: piece.not_sure ? "unsure" : "" },
      h("button", { type: "button", class: "link-button", onclick: () => choose(piece, buttons[i]) },
        `${piece.start_s.toFixed(2)}–${piece.end_s.toFixed(2)} s`),
      ` ${top ? top.text : "no sentence"}`,
      top ? h("span", { class: "muted" }, ` ${percent(top.probability)}`) : null,
      piece.not_sure ? h("span", { class: "badge not-sure-badge" }, "not sure") : null);
  }));
  detail.textContent = `${pieces.length} motion${pieces.length === 1 ? "" : "s"}: choose one.`;
}

// Ticks at a round step (0.1, 0.2, 0.5, 1, 2, 5, 10 ... s) giving at most about maxTicks labels.
function rulerTicks(from, to, maxTicks) {
  const span = to - from;
  let step = 0.1;
  for (const s of [0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 30, 60, 120, 300, 600]) {
    step = s;
    if (span / s <= maxTicks) break;
  }
  const ticks = [];
  for (let t = Math.ceil(from / step - 1e-9) * step; t <= to + 1e-9; t += step) ticks.push(t);
  return ticks;
}

function showResult(result, clip, range) {
  const sentences = result.sentences || [];
  $("result-hint").hidden = true;
  $("result").hidden = false;
  const where = clip ? clip.name : ($("describe-file").files[0]?.name || "upload");
  const span = range.start !== null || range.end !== null
    ? `, ${range.start ?? 0}–${range.end ?? "end"} s` : "";
  $("result-meta").textContent = `${where}${span} · model version ${result.model_version ?? "?"}`
    // The order is how likely the crowd would write each sentence word for word, the figure
    // how likely its meaning is right: the two can disagree, so say which is which.
    + " · in the order the crowd would most likely write them · % = how likely the"
    + " sentence's meaning describes the motion";
  const unsure = $("not-sure");
  unsure.hidden = !result.not_sure;
  unsure.textContent = result.not_sure
    ? "Not sure: the top sentence is more likely wrong than right, or the next one describes " +
      "another motion and is nearly as likely; read the alternatives."
    : "";
  $("sentences").replaceChildren(...sentenceItems(sentences));
  const symbols = result.symbols || [];
  $("symbols").replaceChildren(...(symbols.length ? symbols.map((sym, i) => {
    const ids = sym.segment_ids || [];
    return h("li", { class: "symbol" },
      h("span", { class: "symbol-name" }, `symbol ${sym.id ?? i}`),
      h("span", { class: "muted" }, ` log-likelihood ${Number(sym.log_likelihood).toFixed(1)}`),
      h("span", { class: "muted" }, ` · probability ${percent(sym.weight)}`),
      ids.length ? h("span", { class: "segment-refs" }, " · learnt from ",
        ids.slice(0, 8).flatMap((id, j) => (j ? [", ", segmentLink(id)] : [segmentLink(id)])),
        ids.length > 8 ? ` and ${ids.length - 8} more` : "") : null);
  }) : [h("li", { class: "muted" }, "No symbols returned.")]));
  if (clip) {
    showVideo(clip);
    seekToRange();
  }
  showTimeline(result.timeline, clip);
  if (!clip && result.preview) followPreview(result.preview);
}

// An upload's preview video: the worker renders it; poll its status until it is ready (or
// failed), then play it in the same player as a library clip's video.
async function followPreview(preview) {
  const seq = ++previewSeq;
  const note = $("preview-status");
  note.hidden = false;
  note.textContent = "Rendering the preview video…";
  for (let attempt = 0; attempt < 240 && seq === previewSeq; attempt++) {
    let state;
    try {
      state = await api(preview.status_url.replace(/^.*\/api\/v1/, ""));
    } catch (err) {
      note.textContent = `No preview: ${err.detail || String(err)}`;
      return;
    }
    if (seq !== previewSeq) return;
    if (state.status === "ready") {
      showVideo({ video_url: state.video_url.replace(/^.*?\/api\/v1/, "/api/v1") });
      note.textContent = `Preview video kept until ${new Date(state.expires_at)
        .toLocaleTimeString(undefined, { timeStyle: "short" })}; choose a piece to play it.`;
      return;
    }
    if (state.status === "failed") {
      note.textContent = `The preview could not be rendered: ${state.error || "no reason given"}`;
      return;
    }
    await new Promise((resolve) => setTimeout(resolve, 1000));
  }
}

form.addEventListener("submit", describe);
if (libraryOn) {
  for (const radio of form.querySelectorAll('input[name="source"]')) {
    radio.addEventListener("change", syncSource);
  }
  $("describe-clip").addEventListener("change", () => { clearErrors(); syncSource(); });
  loadClips();
}
$("describe-file").addEventListener("change", clearErrors);
$("describe-start").addEventListener("change", seekToRange);
