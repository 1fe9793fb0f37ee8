// The annotate page: the paper's crowd task, driven from the keyboard.
//
// Task mode: GET /tasks/next gives {clip_id, time_s, subject, clip}; the video starts a little
// before time_s and plays; the annotator describes what the subject starts doing there.
// Free mode: the sentence is stamped with the current video time and a subject of one's choice.
// Every user-supplied string is put in the page as text (h() / textContent), never as HTML.
import { api, ApiError, h, toast } from "./api.js";
import { apiUrl, url } from "./url.js";

const config = JSON.parse(document.getElementById("annotate-config").textContent);
const $ = (id) => document.getElementById(id);
const root = $("annotate");
const video = $("video");
const poster = $("poster");
const notice = $("render-notice");
const scrub = $("scrub");
const markers = $("markers");
const clock = $("clock");
const sentenceBox = $("sentence");
const subjectBox = $("subject");
const problemsList = $("sentence-problems");
const saveStatus = $("save-status");
const prompt = $("prompt");
const form = $("sentence-form");

const CHECK_DELAY_MS = 450;
const RENDER_POLL_MS = 4000;
const STORE_KEY = `ms-annotate:${config.user_id}`;

const state = {
  mode: "task",
  task: null, // {clip_id, time_s, subject, clip}
  clip: null, // the clip on screen (a task's clip or the one picked for free mode)
  hasVideo: false,
  manualTime: 0, // the playback time while there is no video to play
  own: [], // the annotator's own sentences for the clip on screen
  progress: config.progress,
  saving: false,
  checkSeq: 0,
  checkAbort: null,
  checkTimer: null,
  checkAvailable: true,
  lastSave: null, // {annotation, task, mode, clip}: what Ctrl+Z (Undo) takes back
  pollTimer: null,
  loadSeq: 0,
  onMetadata: null, // what to do once the video just set has loaded its metadata
  // The model draft on screen for the task: {task, data, own, fromDraft, discarded}.
  draft: null,
};

// --- small helpers --------------------------------------------------------------------------
const fmt = (t) => `${(Math.round(t * 100) / 100).toFixed(2)} s`;
// A task's time as the prompt says it: "2.4 s", "2.0 s", "2.45 s".
const short = (t) => {
  const r = Math.round(t * 100) / 100;
  return `${Math.abs(r * 10 - Math.round(r * 10)) < 1e-9 ? r.toFixed(1) : r.toFixed(2)} s`;
};
const fps = () => (state.clip && state.clip.fps) || 30;
const duration = () => (state.clip && state.clip.duration_s) || 0;
const clamp = (t) => Math.min(Math.max(t, 0), duration());
const isTextField = (el) =>
  el && (el.tagName === "TEXTAREA" || (el.tagName === "INPUT" && !["range", "radio", "checkbox",
    "button", "submit"].includes(el.type)) || el.isContentEditable);
const isControl = (el) => el && (["BUTTON", "SELECT", "SUMMARY", "A"].includes(el.tagName) ||
  (el.tagName === "INPUT" && ["radio", "checkbox", "button", "submit"].includes(el.type)));

function setStatus(el, text, kind = "") {
  el.textContent = text;
  el.className = el.className.replace(/\b(ok|error|busy)\b/g, "").trim();
  if (kind) el.classList.add(kind);
}

function problemsFrom(error) {
  // Quality rejections list their problems one by one (a problem may itself contain ";").
  if (error instanceof ApiError && error.problems && error.problems.length) return error.problems;
  return [error instanceof ApiError ? String(error.detail) : String(error)];
}

// Free mode: the subject is the one the sentence starts with ("she turns..." -> "she"), if it
// starts with a known subject; else the Subject field.
function leadingSubject(sentence) {
  const text = sentence.trim().toLowerCase();
  for (const phrase of config.subject_phrases || []) {
    if (text.startsWith(phrase) && !/[\p{L}\p{N}']/u.test(text.charAt(phrase.length))) {
      return phrase;
    }
  }
  return null;
}

function store() {
  try {
    sessionStorage.setItem(STORE_KEY, JSON.stringify({
      mode: state.mode, task: state.task, clipId: state.clip && state.clip.id,
      draft: sentenceBox.value, subject: subjectBox.value,
    }));
  } catch { /* storage full or disabled: drafts are a convenience only */ }
}

function stored() {
  try { return JSON.parse(sessionStorage.getItem(STORE_KEY) || "null"); } catch { return null; }
}

// --- time and playback ------------------------------------------------------------------------
function now() {
  return state.hasVideo ? video.currentTime : state.manualTime;
}

function seek(t) {
  t = clamp(t);
  if (state.hasVideo) video.currentTime = t;
  else state.manualTime = t;
  showTime();
}

function step(seconds) {
  if (state.hasVideo && !video.paused) video.pause();
  seek(now() + seconds);
}

function togglePlay() {
  if (!state.hasVideo) {
    toast("No video to play yet: step with the arrow keys or the slider.");
    return;
  }
  if (video.paused) {
    if (video.ended || video.currentTime >= duration() - 1e-3) video.currentTime = 0;
    video.play().catch(() => {});
  } else video.pause();
}

function cueTime() {
  if (state.mode === "task" && state.task) return Math.max(0, state.task.time_s - config.cue_lead_s);
  return 0;
}

function replay() {
  seek(cueTime());
  if (state.hasVideo) video.play().catch(() => {});
}

function showTime() {
  const t = now();
  const frame = Math.floor(t * fps() + 1e-6);
  clock.textContent = `${fmt(t)} / ${fmt(duration())} · frame ${frame}`;
  if (document.activeElement !== scrub || !state.hasVideo) scrub.value = String(t);
  $("stamp").textContent = fmt(t);
  $("play").textContent = state.hasVideo && !video.paused ? "Pause" : "Play";
}

function tick() {
  showTime();
  if (state.hasVideo && !video.paused) requestAnimationFrame(tick);
}

video.addEventListener("play", tick);
video.addEventListener("pause", showTime);
video.addEventListener("seeked", showTime);
video.addEventListener("timeupdate", showTime);
video.addEventListener("error", () => {
  if (!state.clip || !video.getAttribute("src")) return;
  showNoVideo(state.clip, "The video could not be played in this browser.");
});
video.addEventListener("loadedmetadata", () => {
  const start = state.onMetadata;
  state.onMetadata = null;
  if (start) start();
});
poster.addEventListener("error", () => { poster.hidden = true; });
scrub.addEventListener("input", () => seek(Number(scrub.value)));

function drawMarkers() {
  markers.replaceChildren();
  const d = duration();
  if (!d) return;
  const at = (t) => `${(100 * t) / d}%`;
  if (state.mode === "task" && state.task && state.clip && state.task.clip_id === state.clip.id) {
    markers.append(h("span", { class: "an-mark task", style: `left:${at(state.task.time_s)}` }));
  }
  for (const a of state.own) {
    markers.append(h("span", { class: "an-mark own", style: `left:${at(a.time_s)}` }));
  }
}

// --- the clip on screen -----------------------------------------------------------------------
function showNoVideo(clip, why) {
  state.hasVideo = false;
  video.pause();
  video.hidden = true;
  // A poster may exist before the video does; if not, the image's error handler hides it.
  poster.src = clip.poster_url ? url(clip.poster_url) : apiUrl(`/clips/${clip.id}/poster`);
  poster.hidden = false;
  const status = {
    pending: "is waiting to be rendered",
    rendering: "is being rendered",
    failed: "could not be rendered",
  }[clip.render_status] || "is not available";
  notice.textContent = `${why || `This clip's video ${status}.`} You can still annotate by time: ` +
    "move with the slider or the arrow keys.";
  notice.hidden = false;
}

function setClip(clip, { cue = 0, autoplay = true } = {}) {
  const changed = !state.clip || state.clip.id !== clip.id;
  state.clip = clip;
  clearTimeout(state.pollTimer);
  $("clip-name").textContent = `${clip.name} · ${fmt(clip.duration_s)}`;
  scrub.max = String(clip.duration_s);
  scrub.step = String(1 / (clip.fps || 30));
  root.dataset.clip = String(clip.id);
  root.dataset.render = clip.render_status;
  const ready = clip.render_status === "ready";
  if (ready) {
    const src = clip.video_url ? url(clip.video_url) : apiUrl(`/clips/${clip.id}/video`);
    notice.hidden = true;
    poster.hidden = true;
    video.hidden = false;
    state.hasVideo = true;
    video.poster = clip.poster_url ? url(clip.poster_url) : apiUrl(`/clips/${clip.id}/poster`);
    const start = () => {
      video.currentTime = clamp(cue);
      showTime();
      if (autoplay) video.play().catch(() => {});
    };
    if (video.getAttribute("src") !== src) {
      state.onMetadata = start;
      video.src = src;
    } else start();
  } else {
    state.onMetadata = null;
    if (video.getAttribute("src")) {
      video.removeAttribute("src");
      video.load();
    }
    showNoVideo(clip);
    state.manualTime = clamp(cue);
    state.pollTimer = setTimeout(() => pollRender(clip.id), RENDER_POLL_MS);
  }
  showTime();
  if (changed) loadOwn();
  else drawMarkers();
}

async function pollRender(clipId) {
  if (!state.clip || state.clip.id !== clipId) return;
  try {
    const clip = await api(`/clips/${clipId}`);
    if (!state.clip || state.clip.id !== clipId) return;
    if (clip.render_status === "ready") {
      setClip(clip, { cue: now(), autoplay: false });
      toast("The video is ready.");
      return;
    }
    if (clip.render_status !== "failed") {
      state.pollTimer = setTimeout(() => pollRender(clipId), RENDER_POLL_MS);
    } else showNoVideo(clip);
  } catch {
    state.pollTimer = setTimeout(() => pollRender(clipId), RENDER_POLL_MS * 2);
  }
}

// --- tasks and modes --------------------------------------------------------------------------
function showPrompt() {
  prompt.replaceChildren();
  // Why /tasks/next chose this clip (its strategy's terms), for the curious and for researchers.
  const why = $("task-why");
  why.hidden = state.mode !== "task" || !state.task || !state.task.reason;
  if (!why.hidden) $("task-reason").textContent = state.task.reason;
  if (state.mode === "free") {
    prompt.append("Watch, pause anywhere and describe what ",
      h("strong", { class: "an-subject-word" }, subjectBox.value || "a person"),
      " is doing: the sentence is stamped with the current video time.");
    return;
  }
  if (!state.task) {
    prompt.append("No task yet.");
    return;
  }
  prompt.append("Describe what ",
    h("strong", { class: "an-subject-word", id: "subject-word" }, state.task.subject),
    " starts doing at ",
    h("strong", { id: "task-time" }, short(state.task.time_s)));
}

async function loadTask({ initial = false } = {}) {
  const seq = ++state.loadSeq;
  root.dataset.busy = "true";
  try {
    const task = await api("/tasks/next");
    if (seq !== state.loadSeq) return;
    state.task = task;
    root.dataset.task = `${task.clip_id}@${task.time_s}`;
    if (state.mode === "task") {
      setClip(task.clip, { cue: Math.max(0, task.time_s - config.cue_lead_s) });
    }
    showPrompt();
    drawMarkers();
    store();
    offerDraft(task);
  } catch (error) {
    if (seq !== state.loadSeq) return;
    state.task = null;
    prompt.replaceChildren(error instanceof ApiError && error.status === 404
      ? "There is nothing to annotate yet: no clips have been uploaded."
      : `Could not load a task: ${error.message}`);
    if (!initial) toast("Could not load the next task.");
  } finally {
    if (seq === state.loadSeq) root.dataset.busy = "false";
  }
}

function setMode(mode) {
  if (mode === state.mode) return;
  state.mode = mode;
  root.dataset.mode = mode;
  for (const radio of document.querySelectorAll('input[name="mode"]')) {
    radio.checked = radio.value === mode;
  }
  $("free-fields").hidden = mode !== "free";
  $("skip").textContent = mode === "task" ? "Skip task" : "Another clip";
  showDraftBox();
  if (mode === "task" && state.task) {
    if (!state.clip || state.clip.id !== state.task.clip_id) {
      setClip(state.task.clip, { cue: cueTime() });
    } else seek(cueTime());
  } else if (mode === "task") loadTask();
  if (mode === "free" && state.hasVideo) video.pause();
  showPrompt();
  drawMarkers();
  store();
}

for (const radio of document.querySelectorAll('input[name="mode"]')) {
  radio.addEventListener("change", () => radio.checked && setMode(radio.value));
}
subjectBox.addEventListener("input", () => { showPrompt(); store(); });

async function anotherClip() {
  // Free mode: the next task's clip, watched freely.
  const seq = ++state.loadSeq;
  try {
    const task = await api("/tasks/next");
    if (seq !== state.loadSeq) return;
    state.task = task;
    setClip(task.clip, { cue: 0 });
    store();
  } catch (error) {
    toast(`Could not load another clip: ${error.message}`);
  }
}

async function skipTask(reason = null) {
  // Tell the server, so this clip waits until the annotator's other clips are done; with
  // reason "broken_video" it counts as a report that flags the clip for researchers.
  const task = state.task;
  const reasonBox = $("skip-reason");
  const commentBox = $("skip-comment");
  const inTask = state.mode === "task" && task && state.clip && task.clip_id === state.clip.id;
  const clip = state.clip;
  if (clip) {
    try {
      await api("/tasks/skip", { method: "POST", json: {
        clip_id: clip.id,
        time_s: inTask ? task.time_s : Math.round(now() * 1000) / 1000,
        reason: reason || reasonBox.value || null,
        comment: commentBox.value.trim() || null,
      } });
    } catch (error) {
      toast(`Could not skip this task: ${error.message}`);
      return false;
    }
    reasonBox.value = "";
    commentBox.value = "";
  }
  if (state.mode === "task") await loadTask();
  else await anotherClip();
  return true;
}

async function flagClip() {
  saveStatus.textContent = "";
  if (!state.clip) return;
  const name = state.clip.name;
  if (await skipTask("broken_video")) toast(`Thank you: ${name} is reported as broken.`, 3500);
  sentenceBox.focus();
}

$("skip").addEventListener("click", () => {
  saveStatus.textContent = "";
  if (state.mode === "task" || $("skip-reason").value || $("skip-comment").value.trim()) {
    skipTask();
  } else anotherClip();
  sentenceBox.focus();
});
$("flag-clip").addEventListener("click", flagClip);
$("undo-save").addEventListener("click", undoSave);
$("play").addEventListener("click", togglePlay);
$("replay").addEventListener("click", replay);
$("step-back").addEventListener("click", () => step(-1 / fps()));
$("step-fwd").addEventListener("click", () => step(1 / fps()));

// --- quality check while typing ---------------------------------------------------------------
function showProblems(problems, kind) {
  problemsList.replaceChildren(...problems.map((p) => h("li", {}, p)));
  problemsList.className = `an-problems ${kind || ""}`.trim();
  sentenceBox.setAttribute("aria-invalid", problems.length && kind === "error" ? "true" : "false");
}

async function runCheck() {
  const text = sentenceBox.value;
  if (!text.trim() || !state.checkAvailable) {
    // An emptied box takes back the check's own warnings, never the save's error ("Write a
    // sentence first" from an Enter pressed before this delayed check ran).
    if (!text.trim() && problemsList.classList.contains("warn")) showProblems([]);
    return;
  }
  const seq = ++state.checkSeq;
  if (state.checkAbort) state.checkAbort.abort();
  state.checkAbort = new AbortController();
  try {
    const result = await api("/sentences/check", {
      method: "POST", json: { sentence: text }, signal: state.checkAbort.signal,
    });
    if (seq !== state.checkSeq || sentenceBox.value !== text) return;
    if (result.ok) showProblems([]);
    else showProblems(result.problems, "warn");
    root.dataset.checked = result.ok ? "ok" : "problems";
  } catch (error) {
    if (error.name === "AbortError") return;
    if (error instanceof ApiError && (error.status === 404 || error.status === 405)) {
      state.checkAvailable = false; // this server has no check endpoint: the save still checks
    }
  }
}

sentenceBox.addEventListener("input", () => {
  root.dataset.checked = "";
  clearTimeout(state.checkTimer);
  state.checkTimer = setTimeout(runCheck, CHECK_DELAY_MS);
  if (state.mode === "free" && state.hasVideo && !video.paused) video.pause();
  store();
});

// --- model drafts -------------------------------------------------------------------------------
// The admin's draft mode (task.draft_mode): "always" offers the model's sentence for the task's
// time as soon as the task loads; "after-typing" shows it once the annotator presses Enter on
// their own sentence, to compare (Enter again keeps theirs). The draft goes back with the save:
// the server records the sentence's provenance (typed, draft-accepted, draft-edited) from it.
const draftBox = $("draft");

function showDraftBox() {
  const d = state.draft;
  const visible = Boolean(d && !d.discarded && state.mode === "task" && d.task === state.task);
  draftBox.hidden = !visible;
  root.dataset.draft = visible ? (d.own === null ? "offered" : "compare") : "";
}

async function fetchDraft(task) {
  const query = new URLSearchParams({ time_s: String(task.time_s), subject: task.subject });
  try {
    return await api(`/clips/${task.clip_id}/draft?${query}`);
  } catch {
    return null; // none yet (404) or drafts turned off (409): the annotator writes unaided
  }
}

function renderDraft(own) {
  const d = state.draft.data;
  $("draft-intro").textContent = own === null ? "The model's draft"
    : "Compare with the model's sentence (Enter keeps yours)";
  $("draft-meta").textContent = `· model v${d.model_version} · ${Math.round(d.probability * 100)}% `
    + `likely right · ${short(d.start_s)}–${short(d.end_s)}`;
  $("draft-text").textContent = d.sentence;
  $("draft-discard-label").textContent = own === null ? "Discard" : "Keep mine";
  showDraftBox();
}

async function offerDraft(task) {
  state.draft = null;
  showDraftBox();
  if (!task || task.draft_mode !== "always") return;
  const data = await fetchDraft(task);
  if (!data || state.task !== task) return;
  state.draft = { task, data, own: null, fromDraft: false, discarded: false };
  renderDraft(null);
}

// after-typing: the first Enter (no draft yet) fetches the draft to compare; true when it is
// now on screen.
async function compareFirst(task, text) {
  if (task.draft_mode !== "after-typing") return false;
  const data = await fetchDraft(task);
  if (!data || state.task !== task) return false;
  state.draft = { task, data, own: text, fromDraft: false, discarded: false };
  renderDraft(text);
  return true;
}

function draftAction(action) {
  const d = state.draft;
  if (!d || draftBox.hidden) return;
  if (action === "discard") {
    d.discarded = true; // seen and not taken: the sentence stays the annotator's own
    showDraftBox();
    sentenceBox.focus();
    return;
  }
  sentenceBox.value = d.data.sentence;
  d.fromDraft = true;
  store();
  if (action === "accept") {
    submit();
  } else {
    sentenceBox.focus();
    sentenceBox.setSelectionRange(sentenceBox.value.length, sentenceBox.value.length);
    runCheck();
  }
}

$("draft-accept").addEventListener("click", () => draftAction("accept"));
$("draft-edit").addEventListener("click", () => draftAction("edit"));
$("draft-discard").addEventListener("click", () => draftAction("discard"));

// --- saving -----------------------------------------------------------------------------------
async function submit() {
  if (state.saving) return;
  const text = sentenceBox.value;
  if (!text.trim()) {
    showProblems(["Write a sentence first: what does the person do?"], "error");
    sentenceBox.focus();
    return;
  }
  if (!state.clip) {
    showProblems(["There is no clip to describe yet."], "error");
    return;
  }
  const task = state.task;
  const inTask = state.mode === "task" && task && task.clip_id === state.clip.id;
  let subject = inTask ? task.subject : subjectBox.value || "a person";
  if (!inTask) {
    const lead = leadingSubject(text);
    if (lead && lead !== subject.trim().toLowerCase()) {
      subject = lead; // the sentence says who: store that, and show it in the field
      subjectBox.value = lead;
      showPrompt();
    }
  }
  const body = inTask
    ? { time_s: task.time_s, subject, sentence: text }
    : { time_s: Math.round(now() * 1000) / 1000, subject, sentence: text };
  if (inTask && !state.draft) {
    state.saving = true; // one Enter at a time while the draft to compare is fetched
    let shown = false;
    try {
      shown = await compareFirst(task, text);
    } finally {
      state.saving = false;
    }
    if (shown) return;
  }
  const d = state.draft;
  if (inTask && d && d.task === task) {
    body.draft = { sentence: d.data.sentence, model_version: d.data.model_version,
      started_from_draft: d.fromDraft, own_sentence: d.own };
  }
  const clip = state.clip;
  state.saving = true;
  root.dataset.busy = "true";
  $("save").disabled = true;
  clearTimeout(state.checkTimer);
  state.checkSeq++; // a check still in flight must not overwrite what the save says
  setStatus(saveStatus, "Saving…", "busy");
  try {
    const saved = await api(`/clips/${clip.id}/annotations`, { method: "POST", json: body });
    sentenceBox.value = "";
    showProblems([]);
    setStatus(saveStatus, `Saved: “${saved.sentence}” at ${fmt(saved.time_s)} of ${clip.name}.`,
      "ok");
    if (state.clip && state.clip.id === clip.id) {
      state.own.push(saved);
      renderOwn();
    }
    state.lastSave = { annotation: saved, task: inTask ? task : null, mode: state.mode, clip };
    if (inTask) {
      state.draft = null;
      showDraftBox();
    }
    offerUndo(saved);
    if (inTask && task.gold) showGoldFeedback(saved);
    refreshProgress({ afterSave: true });
    store();
    if (inTask) await loadTask();
  } catch (error) {
    const status = error instanceof ApiError ? error.status : 0;
    if (status === 401 || status === 403) {
      showProblems([]);
      setStatus(saveStatus, `Not saved: ${error.message}. Sign in again (in another tab, so ` +
        "this page keeps your sentence), then press Enter.", "error");
    } else if (status === 429 || status === 0 || status >= 500) {
      showProblems([]);
      setStatus(saveStatus, `Not saved: ${error.message || "the server did not answer"}. ` +
        "Your sentence is still in the box; press Enter to try again.", "error");
    } else {
      showProblems(problemsFrom(error), "error");
      setStatus(saveStatus,
        "Not saved: fix what is listed above. Your sentence is still in the box.", "error");
    }
  } finally {
    state.saving = false;
    $("save").disabled = false;
    root.dataset.busy = "false";
    sentenceBox.focus();
  }
}

form.addEventListener("submit", (event) => {
  event.preventDefault();
  submit();
});

// A qualification task on a gold clip: how the saved sentence compares with the sentences an
// admin vouches for (the content words it shares with the closest one).
async function showGoldFeedback(saved) {
  const box = $("gold-feedback");
  try {
    const got = await api(`/annotations/${saved.id}/gold-feedback`);
    box.textContent = `Gold task: your sentence shares ${Math.round(got.agreement * 100)} % ` +
      `of its content words with the closest reference sentence (“${got.closest}”, one of ` +
      `${got.n_references}).`;
    box.hidden = false;
  } catch {
    box.hidden = true;
  }
}

// The Undo button names the save it takes back: after a skip or a flag it is still that one.
function offerUndo(saved) {
  const button = $("undo-save");
  const text = saved.sentence.length > 40 ? `${saved.sentence.slice(0, 39)}…` : saved.sentence;
  button.textContent = `Undo “${text}”`;
  button.title = `Delete the sentence you saved (“${saved.sentence}”) and bring it back to the ` +
    "box, on its task (Ctrl+Z)";
  button.hidden = false;
}

// Undo the last save: the sentence is deleted and comes back to the box, on its task.
async function undoSave() {
  const last = state.lastSave;
  if (!last) return;
  state.lastSave = null;
  $("undo-save").hidden = true;
  try {
    await api(`/annotations/${last.annotation.id}`, { method: "DELETE" });
  } catch (error) {
    setStatus(saveStatus, `Could not undo: ${error.message}`, "error");
    return;
  }
  state.loadSeq++; // a task still loading must not replace the one coming back
  if (last.task) {
    state.task = last.task;
    root.dataset.task = `${last.task.clip_id}@${last.task.time_s}`;
    if (state.mode !== "task") setMode("task");
    setClip(last.task.clip, { cue: cueTime(), autoplay: false });
  } else if (!state.clip || state.clip.id !== last.clip.id) {
    setClip(last.clip, { cue: last.annotation.time_s, autoplay: false });
  }
  state.own = state.own.filter((a) => a.id !== last.annotation.id);
  renderOwn();
  showPrompt();
  sentenceBox.value = last.annotation.sentence;
  setStatus(saveStatus, "Undone: the sentence is back in the box; edit it and press Enter.", "ok");
  refreshProgress();
  store();
  sentenceBox.focus();
}

// --- own sentences: list, edit inline, delete -------------------------------------------------
async function loadOwn() {
  const clip = state.clip;
  state.own = [];
  renderOwn();
  if (!clip) return;
  try {
    const rows = await api(
      `/clips/${clip.id}/annotations?annotator=${encodeURIComponent(config.user_name)}`);
    if (!state.clip || state.clip.id !== clip.id) return;
    state.own = rows.filter((a) => a.annotator_id === config.user_id);
    renderOwn();
  } catch (error) {
    $("own-empty").textContent = `Could not load your sentences: ${error.message}`;
  }
}

function renderOwn() {
  const list = $("own-list");
  const rows = [...state.own].sort((a, b) => a.time_s - b.time_s || a.id - b.id);
  list.replaceChildren(...rows.map(ownItem));
  $("own-empty").hidden = rows.length > 0;
  $("own-empty").textContent = "None yet.";
  drawMarkers();
}

function ownItem(a) {
  const status = h("span", { class: "an-item-status", role: "status" });
  const text = h("span", { class: "an-own-text" }, a.sentence);
  const item = h("li", { class: "an-own-item", "data-id": a.id },
    h("button", { type: "button", class: "an-time link", title: "Go to this time",
      onclick: () => seek(a.time_s) }, fmt(a.time_s)),
    h("span", { class: "an-own-subject muted" }, a.subject),
    text,
    a.status && a.status !== "pending"
      ? h("span", { class: `badge review-${a.status}`, title: a.review_reason || "" },
        a.status === "rejected" ? `rejected: ${a.review_reason || "no reason given"}` : a.status)
      : null,
    h("span", { class: "an-own-actions" },
      h("button", { type: "button", class: "edit", onclick: () => startEdit(item, a) }, "Edit"),
      h("button", { type: "button", class: "delete", onclick: () => confirmDelete(item, a) },
        "Delete")),
    status);
  return item;
}

function startEdit(item, a) {
  const label = `edit-${a.id}`;
  const box = h("textarea", { id: label, rows: "2", maxlength: String(config.max_chars),
    class: "an-edit-box" });
  box.value = a.sentence;
  const error = h("p", { class: "field-error", id: `${label}-error`, role: "alert" });
  box.setAttribute("aria-describedby", error.id);
  const moveTime = h("button", { type: "button", class: "retime" },
    `Use current time (${fmt(now())})`);
  let timeChange = null;
  moveTime.addEventListener("click", () => {
    timeChange = Math.round(now() * 1000) / 1000;
    moveTime.textContent = `Time: ${fmt(timeChange)} (on save)`;
  });
  const save = async () => {
    const body = { sentence: box.value };
    if (timeChange !== null) body.time_s = timeChange;
    saveBtn.disabled = true;
    error.textContent = "Saving…";
    try {
      const updated = await api(`/annotations/${a.id}`, { method: "PATCH", json: body });
      Object.assign(a, updated);
      renderOwn();
      loadFixes();
      const fresh = $("own-list").querySelector(`li[data-id="${a.id}"]`);
      if (fresh) {
        setStatus(fresh.querySelector(".an-item-status"), "Saved", "ok");
        fresh.querySelector("button.edit").focus();
      }
    } catch (err) {
      saveBtn.disabled = false;
      error.textContent = `Not saved: ${problemsFrom(err).join("; ")}`;
      box.focus();
    }
  };
  const saveBtn = h("button", { type: "button", class: "primary save-edit", onclick: save },
    "Save");
  const cancel = () => {
    renderOwn();
    const fresh = $("own-list").querySelector(`li[data-id="${a.id}"] button.edit`);
    if (fresh) fresh.focus();
  };
  box.addEventListener("keydown", (event) => {
    if (event.key === "Enter" && !event.shiftKey) {
      event.preventDefault();
      event.stopPropagation();
      save();
    } else if (event.key === "Escape") {
      event.preventDefault();
      event.stopPropagation();
      cancel();
    }
  });
  item.replaceChildren(
    h("label", { for: label, class: "an-edit-label" }, `Edit the sentence at ${fmt(a.time_s)}`),
    box, error,
    h("span", { class: "an-own-actions" }, saveBtn,
      h("button", { type: "button", onclick: cancel }, "Cancel"), moveTime),
    h("span", { class: "muted an-edit-keys" }, h("kbd", {}, "Enter"), " saves, ",
      h("kbd", {}, "Esc"), " cancels"));
  item.classList.add("editing");
  box.focus();
}

function confirmDelete(item, a) {
  const status = item.querySelector(".an-item-status");
  const actions = item.querySelector(".an-own-actions");
  const no = h("button", { type: "button", onclick: () => renderOwn() }, "Keep it");
  const yes = h("button", { type: "button", class: "danger", onclick: async () => {
    yes.disabled = true;
    try {
      await api(`/annotations/${a.id}`, { method: "DELETE" });
      state.own = state.own.filter((x) => x.id !== a.id);
      renderOwn();
      toast("Sentence deleted.");
      refreshProgress();
      sentenceBox.focus();
    } catch (err) {
      yes.disabled = false;
      setStatus(status, `Not deleted: ${err.message}`, "error");
    }
  } }, "Delete it");
  actions.replaceChildren(h("span", {}, "Delete this sentence? "), yes, no);
  no.focus();
}

// --- progress ---------------------------------------------------------------------------------
function renderProgress(p) {
  $("p-today").textContent = String(p.today);
  $("p-total").textContent = String(p.total);
  $("p-level").textContent = String(p.level);
  $("p-level-line").textContent =
    `${p.level_title}: ${p.next_level_at - p.total} more for level ${p.level + 1}`;
  const bar = $("p-bar");
  bar.max = p.next_level_at - p.level_at;
  bar.value = p.total - p.level_at;
  $("leaderboard").replaceChildren(...p.leaderboard.map((e) =>
    h("li", { class: e.is_you ? "you" : "" }, h("span", {}, e.name), h("span", {}, e.count))));
  $("p-rank").textContent = p.rank
    ? `You are number ${p.rank} of ${p.n_ranked} this week.`
    : "Write a sentence to join this week's board.";
  renderBatch(p);
}

function renderBatch(p) {
  const size = config.batch_size || 20;
  const done = p.today % size;
  $("batch").textContent = `Task ${done + 1} of ${size} in this batch` +
    (p.today >= size ? ` · ${p.today} sentences today` : "");
  root.dataset.batch = `${done + 1}/${size}`;
}

async function refreshProgress({ afterSave = false } = {}) {
  try {
    const before = state.progress;
    const p = await api(`/progress?utc_offset_min=${-new Date().getTimezoneOffset()}`);
    state.progress = p;
    renderProgress(p);
    const size = config.batch_size || 20;
    const batchDone = afterSave && p.today > 0 && p.today % size === 0 &&
      (!before || p.today > before.today);
    if (batchDone || (afterSave && p.thanks && (!before || p.total > before.total))) {
      const thanks = $("thanks");
      thanks.textContent = [batchDone ? `Batch done: ${size} sentences. Take a break, or keep ` +
        "going: the next batch has started." : "", p.thanks || ""].filter(Boolean).join(" ");
      thanks.hidden = false;
      clearTimeout(thanks._timer);
      thanks._timer = setTimeout(() => { thanks.hidden = true; }, 12000);
    }
  } catch { /* progress is a nicety; the work goes on without it */ }
}

// --- keyboard ---------------------------------------------------------------------------------
document.addEventListener("keydown", (event) => {
  if (event.defaultPrevented || event.isComposing) return;
  const target = event.target;
  const typing = isTextField(target);
  const inSentence = target === sentenceBox;
  const arrow = event.key === "ArrowLeft" ? -1 : event.key === "ArrowRight" ? 1 : 0;

  if (event.code === "Space" && event.ctrlKey) {
    event.preventDefault();
    togglePlay();
    return;
  }
  if ((event.ctrlKey || event.metaKey) && !event.shiftKey && !event.altKey &&
      (event.key === "z" || event.key === "Z") && state.lastSave &&
      (!typing || (inSentence && !sentenceBox.value))) {
    // Typing in a box with text, Ctrl+Z is the box's own undo; otherwise it takes back a save.
    event.preventDefault();
    undoSave();
    return;
  }
  if (event.altKey && !event.ctrlKey && !event.metaKey && !draftBox.hidden &&
      ["KeyA", "KeyE", "KeyD"].includes(event.code)) {
    event.preventDefault(); // the model draft: accept, edit or discard, typing or not
    draftAction({ KeyA: "accept", KeyE: "edit", KeyD: "discard" }[event.code]);
    return;
  }
  if (typing) {
    if (event.key === "Escape") {
      event.preventDefault();
      target.blur();
      $("stage").focus({ preventScroll: true });
    } else if (arrow && event.altKey) {
      event.preventDefault(); // Alt+Left would otherwise go back in history
      step(arrow * (event.shiftKey ? 1 : 1 / fps()));
    } else if (inSentence && event.key === "Enter" && !event.shiftKey) {
      event.preventDefault();
      submit();
    }
    return;
  }
  if (event.ctrlKey || event.metaKey || (event.altKey && !arrow)) return;
  if (event.code === "Space" && !isControl(target)) {
    event.preventDefault();
    togglePlay();
  } else if (arrow && !(target.tagName === "INPUT" && target.type === "radio")) {
    event.preventDefault();
    step(arrow * (event.shiftKey ? 1 : 1 / fps()));
  } else if (event.key === "Enter" && !isControl(target)) {
    event.preventDefault();
    if (sentenceBox.value.trim()) submit();
    else sentenceBox.focus();
  } else if (event.key === "Home" || event.key === "End") {
    event.preventDefault();
    step(event.key === "Home" ? -duration() : duration());
  } else if (event.key === "/") {
    event.preventDefault();
    sentenceBox.focus();
  } else if (event.key === "r" || event.key === "R") {
    event.preventDefault();
    replay();
  } else if (event.key === "n" || event.key === "N") {
    // The skip moves focus into the sentence box while this key is still down: without
    // preventDefault the "n" would be typed into it.
    event.preventDefault();
    $("skip").click();
  } else if (event.key === "m" || event.key === "M") {
    event.preventDefault();
    setMode(state.mode === "task" ? "free" : "task");
  } else if (event.key === "f" || event.key === "F") {
    event.preventDefault(); // the flag moves focus to the sentence box: never type the "f"
    flagClip();
  }
});

// --- sentences a reviewer rejected: the reason, and an edit that sends them back ---------------
async function loadFixes() {
  try {
    const rows = await api("/annotations?status=rejected&limit=100");
    renderFixes(rows);
  } catch { /* the list is a help; the page works without it */ }
}

function renderFixes(rows) {
  $("fix-section").hidden = rows.length === 0;
  $("fix-count").textContent = rows.length ? `(${rows.length})` : "";
  $("fix-list").replaceChildren(...rows.map(fixItem));
}

function fixItem(a) {
  const item = h("li", { class: "an-own-item an-fix-item", "data-id": a.id },
    h("span", { class: "an-fix-where muted" }, `${a.clip_name} · ${fmt(a.time_s)}`),
    h("span", { class: "an-own-text" }, a.sentence),
    h("span", { class: "badge review-rejected" }, `rejected: ${a.review_reason || "no reason"}`),
    h("span", { class: "an-own-actions" },
      h("button", { type: "button", class: "edit", onclick: () => editFix(item, a) }, "Fix it"),
      h("a", { href: url(`/annotate?clip=${a.clip_id}`), class: "an-fix-open" }, "Open the clip")));
  return item;
}

function editFix(item, a) {
  const id = `fix-${a.id}`;
  const box = h("textarea", { id, rows: "2", maxlength: String(config.max_chars),
    class: "an-edit-box" });
  box.value = a.sentence;
  const error = h("p", { class: "field-error", id: `${id}-error`, role: "alert" });
  box.setAttribute("aria-describedby", error.id);
  const save = async () => {
    try {
      await api(`/annotations/${a.id}`, { method: "PATCH", json: { sentence: box.value } });
      toast("Thank you: the sentence goes back for review.");
      const own = state.own.find((x) => x.id === a.id);
      if (own) { own.sentence = box.value; own.status = "pending"; renderOwn(); }
      loadFixes();
      sentenceBox.focus();
    } catch (err) {
      error.textContent = `Not saved: ${problemsFrom(err).join(" · ")}`;
      box.focus();
    }
  };
  box.addEventListener("keydown", (event) => {
    if (event.key === "Enter" && !event.shiftKey) {
      event.preventDefault();
      event.stopPropagation();
      save();
    } else if (event.key === "Escape") {
      event.preventDefault();
      event.stopPropagation();
      loadFixes();
    }
  });
  item.replaceChildren(
    h("label", { for: id, class: "an-edit-label" },
      `Fix: ${a.review_reason || "rejected"} (${a.clip_name}, ${fmt(a.time_s)})`),
    box, error,
    h("span", { class: "an-own-actions" },
      h("button", { type: "button", class: "primary save-fix", onclick: save }, "Save"),
      h("button", { type: "button", onclick: () => loadFixes() }, "Cancel")));
  box.focus();
}

// The instructions stay open until the annotator closes them (remembered in this browser).
function setUpGuide() {
  const guide = $("guide");
  const key = `ms-guide-closed:${config.user_id}`;
  try { guide.open = localStorage.getItem(key) !== "1"; } catch { guide.open = true; }
  guide.addEventListener("toggle", () => {
    try { localStorage.setItem(key, guide.open ? "0" : "1"); } catch { /* a nicety only */ }
  });
}

// --- start ------------------------------------------------------------------------------------
async function start() {
  setUpGuide();
  loadFixes();
  renderProgress(state.progress);
  refreshProgress(); // "today" in this browser's time zone, not the server's
  const saved = stored();
  if (saved) {
    sentenceBox.value = saved.draft || "";
    if (saved.subject) subjectBox.value = saved.subject;
  }
  if (config.clip_id) {
    // /annotate?clip=ID: free mode on that clip.
    try {
      const clip = await api(`/clips/${config.clip_id}`);
      setMode("free");
      setClip(clip, { cue: 0 });
      loadTaskQuietly();
      root.dataset.busy = "false";
      return;
    } catch (error) {
      toast(`Could not open clip ${config.clip_id}: ${error.message}`);
    }
  }
  if (saved && saved.task) {
    // Back to the task this tab was on (a reload must not lose the task or the draft).
    try {
      const clip = await api(`/clips/${saved.task.clip_id}`);
      state.task = { ...saved.task, clip: { ...saved.task.clip, ...clip },
        draft_mode: config.draft_mode };
      root.dataset.task = `${state.task.clip_id}@${state.task.time_s}`;
      if (saved.mode === "free") {
        setMode("free");
        setClip(state.task.clip, { cue: 0 });
      } else setClip(state.task.clip, { cue: cueTime() });
      showPrompt();
      root.dataset.busy = "false";
      if (sentenceBox.value) runCheck();
      offerDraft(state.task);
      return;
    } catch { /* the clip is gone: take a new task */ }
  }
  await loadTask({ initial: true });
  if (sentenceBox.value) runCheck();
}

async function loadTaskQuietly() {
  try {
    state.task = await api("/tasks/next");
  } catch { /* free mode works without a task */ }
}

start();
