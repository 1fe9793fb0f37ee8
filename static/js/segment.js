// Segment page: the clip's video over a timeline drawn to scale. Positions are frame indices of
// the clip's own rate (a playhead at frame f sits at time f / fps; a segment [start, end) is
// stored as exact frames by the API), so what is marked here is exactly what is saved.
import { ApiError, api, h, toast, toastAction } from "./api.js";
import { url } from "./url.js";

const clip = JSON.parse(document.getElementById("clip-data").textContent);
const FPS = clip.fps;
const N = clip.n_frames; // the playhead runs 0..N (N = the clip's end)
const SPEEDS = [0.25, 0.5, 0.75, 1, 1.5, 2];
const SNAP_PX = 7;
const HANDLE_PX = 6;
const DRAG_PX = 3;
const SEEK_BIAS = 0.3; // seek into the frame, never onto its edge (float rounding)

const $ = (id) => document.getElementById(id);
const el = {
  stage: $("stage"), noVideo: $("no-video"), noVideoText: $("no-video-text"),
  overview: $("overview"), undo: $("undo"), redo: $("redo"),
  pairLink: $("pair-link"), pairResult: $("pairing-result"),
  badge: $("render-badge"), saveState: $("save-state"),
  play: $("play"), back: $("step-back"), fwd: $("step-fwd"), readout: $("time-readout"),
  speed: $("speed"), loop: $("loop"),
  canvas: $("timeline"), wrap: $("timeline-wrap"), tip: $("timeline-tip"),
  snap: $("snap-indicator"), zoomIn: $("zoom-in"), zoomOut: $("zoom-out"), zoomFit: $("zoom-fit"),
  selStart: $("sel-start"), selEnd: $("sel-end"), selText: $("selection-text"),
  selLinks: $("selection-links"), selError: $("selection-error"), selState: $("selection-state"),
  save: $("save-segment"), clear: $("clear-selection"),
  warnings: $("warnings"), segList: $("segment-list"), segCount: $("segment-count"),
  sentList: $("sentence-list"), sentCount: $("sentence-count"),
  propList: $("proposal-list"), propCount: $("proposal-count"), propOrder: $("proposal-order"),
};

// The proposals in time order, or the pieces the model is least sure of first.
const proposalsPath = () => `/clips/${clip.id}/segment-drafts` +
  (el.propOrder.value === "uncertain" ? "?order=uncertain" : "");

const state = {
  frame: 0,
  segments: [], // SegmentPublic, by start
  annotations: [], // AnnotationPublic, by time
  boundaries: [], // frames
  speed: [], curveFps: 15,
  selectedId: null, // a saved segment
  selection: { start: null, end: null }, // the new, unsaved one
  pendingLinks: new Set(),
  proposals: [], // the active model's proposed segments (GET /clips/{id}/segment-drafts)
  selectionDraft: null, // the proposal the new segment started from (accept, adjust)
  loop: false,
  view: { from: 0, to: N }, // frames shown across the timeline
  drag: null,
  snap: null,
  hover: null,
  editing: null, // segment id whose bounds form is open
  busy: 0,
};

const fmtS = (frame) => (frame / FPS).toFixed(3);
const clampFrame = (f) => Math.max(0, Math.min(N, Math.round(f)));
const segById = (id) => state.segments.find((s) => s.id === id) || null;
// Segments are numbered 1..n along the clip (the list's order); the database id stays internal.
const segNo = (seg) => state.segments.findIndex((s) => s.id === seg.id) + 1 || seg.no || "?";
const segName = (seg) => `segment ${segNo(seg)}`;
const plural = (n, one, many = `${one}s`) => `${n} ${n === 1 ? one : many}`;

// --- players: the video, or a clock when there is no video yet -----------------------------
class VideoPlayer {
  constructor(video) { this.video = video; }
  get time() { return this.video.currentTime; }
  get paused() { return this.video.paused; }
  seek(t) {
    const d = this.video.duration;
    this.video.currentTime = Number.isFinite(d) ? Math.min(t, d) : t;
  }
  play() { return this.video.play().catch(() => {}); }
  pause() { this.video.pause(); }
  set rate(r) { this.video.playbackRate = r; }
}

class ClockPlayer {
  constructor(duration) { this.t = 0; this.r = 1; this.running = false; this.duration = duration; }
  get time() {
    if (this.running) {
      const now = performance.now();
      this.t += ((now - this.last) / 1000) * this.r;
      this.last = now;
      if (this.t >= this.duration) { this.t = this.duration; this.running = false; }
    }
    return this.t;
  }
  get paused() { return !this.running; }
  seek(t) { this.t = Math.max(0, Math.min(this.duration, t)); this.last = performance.now(); }
  play() {
    if (this.t >= this.duration) this.t = 0;
    this.running = true;
    this.last = performance.now();
    return Promise.resolve();
  }
  pause() { this.time; this.running = false; }
  set rate(r) { this.time; this.r = r; }
}

let player = new ClockPlayer(clip.duration_s);
let video = null;

function attachVideo(src) {
  video = h("video", { id: "video", src, preload: "auto", muted: "", playsinline: "",
                       "aria-label": `Video of ${clip.name}` });
  video.muted = true;
  video.addEventListener("click", togglePlay);
  video.addEventListener("ended", () => { setFrame(N, { seek: false }); render(); });
  video.addEventListener("pause", updatePlayButton);
  video.addEventListener("play", updatePlayButton);
  video.addEventListener("loadedmetadata", () => seekTo(state.frame));
  el.stage.prepend(video);
  el.noVideo.hidden = true;
  player = new VideoPlayer(video);
  player.rate = Number(el.speed.value);
}

// --- playhead ------------------------------------------------------------------------------
function setFrame(frame, { seek = true } = {}) {
  state.frame = clampFrame(frame);
  if (seek) player.seek(Math.min(state.frame + SEEK_BIAS, N) / FPS);
  keepInView(state.frame);
}

function seekTo(frame) {
  if (!player.paused) player.pause();
  setFrame(frame);
  render();
}

function step(frames) { seekTo(state.frame + frames); }

function loopRange() {
  const seg = segById(state.selectedId);
  if (seg) return { start: seg.start_frame, end: seg.end_frame };
  const { start, end } = state.selection;
  if (start !== null && end !== null && end > start) return { start, end };
  return null;
}

function togglePlay() {
  if (player.paused) {
    const range = state.loop ? loopRange() : null;
    if (range && (state.frame < range.start || state.frame >= range.end)) setFrame(range.start);
    else if (state.frame >= N) setFrame(0);
    player.play();
    requestAnimationFrame(tick);
  } else {
    player.pause();
    // The playhead stays on the frame being shown.
    setFrame(Math.floor(player.time * FPS + 1e-6), { seek: false });
  }
  updatePlayButton();
  render();
}

function tick() {
  if (player.paused) { updatePlayButton(); render(); return; }
  let frame = Math.floor(player.time * FPS + 1e-6);
  const range = state.loop ? loopRange() : null;
  if (range && frame >= range.end) {
    frame = range.start;
    player.seek((frame + SEEK_BIAS) / FPS);
  }
  setFrame(frame, { seek: false });
  render();
  requestAnimationFrame(tick);
}

function updatePlayButton() {
  el.play.textContent = player.paused ? "Play" : "Pause";
  el.play.setAttribute("aria-pressed", String(!player.paused));
}

function setSpeed(value) {
  const speed = SPEEDS.includes(value) ? value : 1;
  el.speed.value = String(speed);
  player.rate = speed;
  toast(`Speed ${speed}×`, 900);
}

function setLoop(on) {
  state.loop = on;
  el.loop.checked = on;
  const range = loopRange();
  if (on && !range) toast("Loop: select a segment or mark a new one first");
  else toast(on ? "Looping the selection" : "Loop off", 1200);
  render();
}

// --- data ----------------------------------------------------------------------------------
function sortSegments() {
  state.segments.sort((a, b) => a.start_frame - b.start_frame || a.id - b.id);
}

async function loadAll() {
  const [segments, annotations, boundaries, proposals] = await Promise.allSettled([
    api(`/clips/${clip.id}/segments`),
    api(`/clips/${clip.id}/annotations?limit=1000`),
    api(`/clips/${clip.id}/boundaries`),
    api(proposalsPath()),
  ]);
  // No model yet, or an older server: the page works without proposals.
  state.proposals = proposals.status === "fulfilled" ? proposals.value : [];
  if (segments.status === "fulfilled") state.segments = segments.value;
  else showSaveState(`Could not load the segments: ${segments.reason.detail || segments.reason}`, true);
  if (annotations.status === "fulfilled") {
    state.annotations = annotations.value.slice().sort((a, b) => a.time_s - b.time_s || a.id - b.id);
  } else {
    showSaveState(`Could not load the sentences: ${annotations.reason.detail || annotations.reason}`, true);
  }
  if (boundaries.status === "fulfilled") {
    state.boundaries = boundaries.value.frames;
    state.speed = boundaries.value.speed;
    state.curveFps = boundaries.value.curve_fps;
  }
  sortSegments();
  el.canvas.dataset.boundaries = state.boundaries.join(",");
  el.canvas.dataset.loaded = "true";
  renderAll();
}

async function refreshSegments() {
  const [segments, proposals] = await Promise.all([
    api(`/clips/${clip.id}/segments`),
    api(proposalsPath()).catch(() => state.proposals),
  ]);
  state.segments = segments;
  state.proposals = proposals;
  sortSegments();
}

// The server's answer goes into the page at once, before "Saved" shows: a key pressed right
// after (Delete, Ctrl+Z) acts on the segment as it now is, not on the one before the change.
function keepSegment(updated) {
  state.segments = state.segments.filter((s) => s.id !== updated.id);
  state.segments.push(updated);
  sortSegments();
}
function dropSegment(id) {
  state.segments = state.segments.filter((s) => s.id !== id);
}

function showSaveState(text, isError = false) {
  el.saveState.textContent = text;
  el.saveState.classList.toggle("error", isError);
}

async function mutate(label, fn) {
  state.busy += 1;
  showSaveState("Saving…");
  try {
    const result = await fn();
    showSaveState(`Saved: ${label}`);
    return result;
  } catch (err) {
    const detail = err instanceof ApiError ? err.detail : String(err);
    showSaveState(`Not saved: ${detail}`, true);
    throw err;
  } finally {
    state.busy -= 1;
  }
}

// --- undo and redo: every change to the segments goes on a history ------------------------
// An entry knows how to undo and redo itself through the API. A deleted segment comes back
// with a new database id; ``alias`` maps the ids entries recorded to the segment's id now.
const history = { undo: [], redo: [], running: false };
const alias = new Map();
const live = (id) => { let x = id; while (alias.has(x)) x = alias.get(x); return x; };
const MAX_HISTORY = 200;

// The server refuses a segment that overlaps another (409) unless allow_overlap says the
// researcher meant it; undo and redo bring back states the researcher already had.
const apiCreate = (start, end, ids, draft = null, allowOverlap = false) =>
  api(`/clips/${clip.id}/segments`, { method: "POST", json: {
    start_s: start / FPS, end_s: end / FPS, annotation_ids: ids, draft,
    allow_overlap: allowOverlap } });
const apiPatch = (id, body) => api(`/segments/${live(id)}`, { method: "PATCH", json: body });
const apiDelete = (id) => api(`/segments/${live(id)}`, { method: "DELETE" });
async function recreate(id, start, end, ids, draft = null) {
  const seg = await apiCreate(start, end, ids, draft, true);
  if (seg.id !== live(id)) alias.set(live(id), seg.id);
  return seg;
}
const boundsBody = (start, end) => ({ start_s: start / FPS, end_s: end / FPS });

function record(entry) {
  history.undo.push(entry);
  if (history.undo.length > MAX_HISTORY) history.undo.shift();
  history.redo.length = 0;
  updateHistoryButtons();
}

function updateHistoryButtons() {
  const last = history.undo[history.undo.length - 1];
  const next = history.redo[history.redo.length - 1];
  el.undo.disabled = !last || history.running;
  el.redo.disabled = !next || history.running;
  el.undo.title = last ? `Undo: ${last.label} (Ctrl+Z)` : "Nothing to undo";
  el.redo.title = next ? `Redo: ${next.label} (Ctrl+Shift+Z)` : "Nothing to redo";
  el.undo.dataset.depth = String(history.undo.length);
  el.redo.dataset.depth = String(history.redo.length);
}

async function travel(kind, entry = null) {
  if (history.running) return;
  const from = kind === "undo" ? history.undo : history.redo;
  const to = kind === "undo" ? history.redo : history.undo;
  if (entry) {
    const at = from.indexOf(entry);
    if (at === -1) return;
    from.splice(at, 1);
  } else entry = from.pop();
  if (!entry) { toast(kind === "undo" ? "Nothing to undo" : "Nothing to redo", 1200); return; }
  history.running = true;
  updateHistoryButtons();
  try {
    await mutate(`${kind === "undo" ? "undone" : "redone"}: ${entry.label}`, async () => {
      await entry[kind]();
      await refreshSegments(); // the page shows the result before it says "Saved"
    });
    to.push(entry);
    toast(`${kind === "undo" ? "Undone" : "Redone"}: ${entry.label}`, 1800);
  } catch (err) {
    toast(`Could not ${kind} ${entry.label}: ${err.detail || err}`, 5000);
  } finally {
    history.running = false;
    await refreshSegments().catch(() => {});
    if (state.selectedId !== null && !segById(state.selectedId)) state.selectedId = null;
    renderAll();
    updateHistoryButtons();
  }
}
const undo = () => travel("undo");
const redo = () => travel("redo");

// --- selection (the new segment) and saved segments ----------------------------------------
function markStart() {
  state.selectedId = null;
  const sel = state.selection;
  sel.start = state.frame;
  if (sel.end !== null && sel.end <= sel.start) sel.end = null;
  el.selError.textContent = "";
  renderAll();
}

function markEnd() {
  state.selectedId = null;
  const sel = state.selection;
  if (sel.start !== null && state.frame < sel.start) {
    sel.end = sel.start;
    sel.start = state.frame;
  } else {
    sel.end = state.frame;
  }
  el.selError.textContent = sel.start === null ? "Mark the start with [ as well." : "";
  if (sel.start !== null && sel.end === sel.start) {
    el.selError.textContent = "Start and end are the same frame: a segment needs at least one frame.";
  }
  renderAll();
}

function clearSelection() {
  state.selection = { start: null, end: null };
  state.selectionDraft = null;
  state.pendingLinks.clear();
  el.selError.textContent = "";
  renderAll();
}

function selectionComplete() {
  const { start, end } = state.selection;
  return start !== null && end !== null && end > start;
}

async function saveSelection({ allowOverlap = false } = {}) {
  if (!selectionComplete()) {
    el.selError.textContent = state.selection.start === null
      ? "Mark the start ([) and the end (]) first, or drag on the timeline."
      : "Mark the end with ] (after the start).";
    return;
  }
  const { start, end } = state.selection;
  const ids = [...state.pendingLinks];
  const p = state.selectionDraft;
  const draft = p && { model_version: p.model_version, start_frame: p.start_frame,
    end_frame: p.end_frame };
  el.save.disabled = true;
  try {
    const seg = await mutate(`segment frames ${start}–${end}`, async () => {
      const made = await apiCreate(start, end, ids, draft, allowOverlap);
      keepSegment(made);
      record({ label: `new segment, frames ${made.start_frame}–${made.end_frame}`,
               undo: () => apiDelete(made.id),
               redo: () => recreate(made.id, made.start_frame, made.end_frame, ids, draft) });
      return made;
    });
    await refreshSegments();
    state.selection = { start: null, end: null };
    state.selectionDraft = null;
    state.pendingLinks.clear();
    state.selectedId = seg.id;
    el.selError.textContent = "";
    toast(`Segment ${segNo(seg)} saved: frames ${seg.start_frame}–${seg.end_frame}`);
  } catch (err) {
    el.selError.textContent = err.detail || String(err);
    if (err.status === 409 && !allowOverlap) {
      // It overlaps a saved segment: the researcher moves a bound, or says they mean it.
      el.selError.textContent = `${err.detail} `;
      el.selError.append(h("button", { type: "button", class: "small", id: "save-overlapping",
        onclick: () => saveSelection({ allowOverlap: true }) }, "Save overlapping anyway"));
    }
  }
  renderAll();
}

// A change to a saved segment; ``entry`` (undo, redo, label) goes on the history if it worked.
async function patchSegment(seg, body, label, entry = null) {
  try {
    await mutate(label, async () => {
      keepSegment(await apiPatch(seg.id, body));
      if (entry) record({ label, ...entry });
    });
  } catch (err) {
    toast(err.detail || String(err), 4000);
  }
  await refreshSegments().catch(() => {});
  renderAll();
}

async function setBounds(seg, start, end) {
  if (start === seg.start_frame && end === seg.end_frame) return;
  const before = boundsBody(seg.start_frame, seg.end_frame);
  const after = boundsBody(start, end);
  await patchSegment(seg, after, `${segName(seg)} now frames ${start}–${end}`,
    { undo: () => apiPatch(seg.id, { ...before, allow_overlap: true }),
      redo: () => apiPatch(seg.id, { ...after, allow_overlap: true }) });
}

// Deleting asks nothing: it can be undone (the toast's Undo, or Ctrl+Z).
async function deleteSegment(seg) {
  const kept = { start: seg.start_frame, end: seg.end_frame,
                 ids: seg.annotations.map((a) => a.id), no: segNo(seg) };
  const label = `${segName(seg)} deleted (frames ${kept.start}–${kept.end})`;
  const entry = { label, undo: () => recreate(seg.id, kept.start, kept.end, kept.ids),
                  redo: () => apiDelete(seg.id) };
  try {
    await mutate(label, async () => {
      await apiDelete(seg.id);
      dropSegment(seg.id);
      record(entry);
    });
    if (state.selectedId === seg.id) state.selectedId = null;
    await refreshSegments();
    toastAction(`Segment ${kept.no} deleted; its sentences stay.`, "Undo",
      () => travel("undo", entry));
  } catch (err) {
    toast(err.detail || String(err), 4000);
  }
  renderAll();
}

// --- bulk pairing: whole clip, suggested boundaries, sentences inside segments -------------
async function pair(action) {
  const actions = [action];
  if (action !== "link_inside" && el.pairLink.checked) actions.push("link_inside");
  const names = { whole_clip: "whole clip as one segment",
                  boundaries: "suggested boundaries as segments",
                  link_inside: "sentences linked inside segments" };
  const buttons = [...document.querySelectorAll("[data-pair-action]")];
  for (const b of buttons) b.disabled = true;
  try {
    let summary = "";
    const result = await mutate(names[action], async () => {
      const done = await api(`/clips/${clip.id}/pairing`, { method: "POST", json: { actions } });
      await refreshSegments();
      const createdIds = new Set(done.created_segment_ids);
      const created = state.segments.filter((s) => createdIds.has(s.id)).map((s) => ({
        id: s.id, start: s.start_frame, end: s.end_frame, ids: s.annotations.map((a) => a.id) }));
      const extra = done.links.filter((l) => !createdIds.has(l.segment_id));
      summary = `${plural(created.length, "segment")} created, ` +
        `${plural(done.links.length, "sentence")} linked`;
      if (created.length || extra.length) recordPairing(names[action], summary, created, extra);
      return done;
    });
    el.pairResult.replaceChildren(summary, ...result.notes.map((n) => h("span", {}, ` · ${n}`)));
    toast(summary);
  } catch (err) {
    el.pairResult.textContent = `Not done: ${err.detail || err}`;
  } finally {
    for (const b of buttons) b.disabled = false;
  }
  renderAll();
}

// Undo removes the segments it created and the links it made to segments already there.
function recordPairing(name, summary, created, extra) {
  record({
    label: `${name} (${summary})`,
    undo: async () => {
      for (const c of created) await apiDelete(c.id);
      for (const l of extra) await apiPatch(l.segment_id, { remove_annotation_ids: [l.annotation_id] });
    },
    redo: async () => {
      for (const c of created) await recreate(c.id, c.start, c.end, c.ids);
      for (const l of extra) await apiPatch(l.segment_id, { add_annotation_ids: [l.annotation_id] });
    },
  });
}

function selectSegment(id, { seek = true } = {}) {
  state.selectedId = id;
  const seg = segById(id);
  if (seg && seek) {
    seekTo(seg.start_frame);
    keepInView(seg.end_frame);
  }
  renderAll();
  el.segList.querySelector(`[data-segment-id="${id}"]`)?.scrollIntoView({ block: "nearest" });
}

function jumpSegment(direction) {
  if (!state.segments.length) { toast("No segments yet"); return; }
  const current = segById(state.selectedId);
  let next;
  if (direction > 0) {
    next = state.segments.find((s) => current ? (s.start_frame > current.start_frame ||
      (s.start_frame === current.start_frame && s.id > current.id)) : s.start_frame >= state.frame);
  } else {
    next = [...state.segments].reverse().find((s) => current ? (s.start_frame < current.start_frame ||
      (s.start_frame === current.start_frame && s.id < current.id)) : s.start_frame < state.frame);
  }
  if (!next) { toast(direction > 0 ? "No later segment" : "No earlier segment", 1200); return; }
  selectSegment(next.id);
}

async function toggleLink(annotation) {
  const seg = segById(state.selectedId);
  if (seg) {
    const linked = seg.annotations.some((a) => a.id === annotation.id);
    const body = linked ? { remove_annotation_ids: [annotation.id] }
      : { add_annotation_ids: [annotation.id] };
    const reverse = linked ? { add_annotation_ids: [annotation.id] }
      : { remove_annotation_ids: [annotation.id] };
    await patchSegment(seg, body, linked ? `sentence unlinked from ${segName(seg)}`
      : `sentence linked to ${segName(seg)}`,
    { undo: () => apiPatch(seg.id, reverse), redo: () => apiPatch(seg.id, body) });
    return;
  }
  if (state.selection.start !== null || state.selection.end !== null) {
    if (state.pendingLinks.has(annotation.id)) state.pendingLinks.delete(annotation.id);
    else state.pendingLinks.add(annotation.id);
    renderAll();
    return;
  }
  toast("Select a segment first (click its bar, or J / K), or mark a new one with [ and ]", 3500);
}

// --- timeline geometry ---------------------------------------------------------------------
const LAYOUT = { axis: 22, curve: 30, markers: 16, boundaries: 10, lane: 18, pad: 6 };
let lanes = new Map(); // segment id -> lane index
let nLanes = 1;

function assignLanes() {
  lanes = new Map();
  const ends = [];
  for (const seg of state.segments) {
    let lane = ends.findIndex((end) => end <= seg.start_frame);
    if (lane === -1) { lane = ends.length; ends.push(0); }
    ends[lane] = seg.end_frame;
    lanes.set(seg.id, lane);
  }
  nLanes = Math.max(1, ends.length);
}

function rows() {
  const curveTop = LAYOUT.axis;
  const markersTop = curveTop + LAYOUT.curve;
  const boundariesTop = markersTop + LAYOUT.markers;
  const lanesTop = boundariesTop + LAYOUT.boundaries;
  const height = lanesTop + nLanes * LAYOUT.lane + LAYOUT.pad;
  return { curveTop, markersTop, boundariesTop, lanesTop, height };
}

function width() { return el.canvas.clientWidth || el.wrap.clientWidth || 800; }
const X0 = 8; // left and right margin
function xOf(frame) {
  const { from, to } = state.view;
  return X0 + ((frame - from) / (to - from)) * (width() - 2 * X0);
}
function frameAtX(x) {
  const { from, to } = state.view;
  return from + ((x - X0) / (width() - 2 * X0)) * (to - from);
}

function keepInView(frame) {
  const { from, to } = state.view;
  if (from === 0 && to === N) return;
  const span = to - from;
  if (frame < from || frame > to) {
    const start = Math.max(0, Math.min(N - span, frame - span * 0.1));
    state.view = { from: start, to: start + span };
  }
}

function zoom(factor, centre = state.frame) {
  const span = Math.max(Math.min(N, 10), Math.min(N, (state.view.to - state.view.from) * factor));
  let from = centre - (centre - state.view.from) * (span / (state.view.to - state.view.from));
  from = Math.max(0, Math.min(N - span, from));
  state.view = { from, to: from + span };
  render();
}

// Snap a frame to the nearest suggested boundary (or another segment's edge) within SNAP_PX.
function snapFrame(frame, { exclude = null } = {}) {
  const x = xOf(frame);
  let best = null;
  const consider = (f, kind, label) => {
    const d = Math.abs(xOf(f) - x);
    if (d <= SNAP_PX && (!best || d < best.d)) best = { frame: f, kind, label, d };
  };
  for (const f of state.boundaries) consider(f, "boundary", `suggested boundary at frame ${f} (${fmtS(f)} s)`);
  for (const seg of state.segments) {
    if (seg.id === exclude) continue;
    consider(seg.start_frame, "edge", `start of ${segName(seg)} (frame ${seg.start_frame})`);
    consider(seg.end_frame, "edge", `end of ${segName(seg)} (frame ${seg.end_frame})`);
  }
  state.snap = best;
  return best ? best.frame : clampFrame(frame);
}

// What is under the pointer: a segment edge, a bar, a sentence marker, a boundary, or nothing.
function hitTest(x, y) {
  const r = rows();
  if (y >= r.lanesTop) {
    const lane = Math.floor((y - r.lanesTop) / LAYOUT.lane);
    const inLane = state.segments.filter((s) => lanes.get(s.id) === lane);
    const ordered = [...inLane].sort((a, b) => (b.id === state.selectedId) - (a.id === state.selectedId));
    for (const seg of ordered) {
      if (Math.abs(x - xOf(seg.start_frame)) <= HANDLE_PX) return { kind: "start", seg };
      if (Math.abs(x - xOf(seg.end_frame)) <= HANDLE_PX) return { kind: "end", seg };
    }
    for (const seg of inLane) {
      if (x > xOf(seg.start_frame) && x < xOf(seg.end_frame)) return { kind: "bar", seg };
    }
  }
  const sel = state.selection;
  if (sel.start !== null && sel.end !== null) {
    if (Math.abs(x - xOf(sel.start)) <= HANDLE_PX) return { kind: "sel-start" };
    if (Math.abs(x - xOf(sel.end)) <= HANDLE_PX) return { kind: "sel-end" };
  }
  if (y >= r.markersTop && y < r.boundariesTop) {
    let best = null;
    for (const a of state.annotations) {
      const d = Math.abs(xOf(a.time_s * FPS) - x);
      if (d <= 6 && (!best || d < best.d)) best = { kind: "marker", annotation: a, d };
    }
    if (best) return best;
  }
  if (y >= r.boundariesTop && y < r.lanesTop) {
    for (const f of state.boundaries) {
      if (Math.abs(xOf(f) - x) <= 5) return { kind: "boundary", frame: f };
    }
  }
  return { kind: "none" };
}

// --- drawing -------------------------------------------------------------------------------
// Colours follow the page's light or dark scheme (app.css variables).
const DARK = window.matchMedia("(prefers-color-scheme: dark)");
let COLORS = themeColors();
function themeColors() {
  const css = getComputedStyle(document.documentElement);
  const v = (name, fallback) => css.getPropertyValue(name).trim() || fallback;
  const dark = DARK.matches;
  return {
    axis: v("--muted", "#5b6676"), grid: v("--line", "#e6e9ef"),
    curve: dark ? "#2b3c5a" : "#c9d6ee", seg: dark ? "#5b8ae0" : "#7aa2e3",
    segSel: v("--accent", "#2f6fdb"), segEmpty: "#e0a63a", overlap: v("--error", "#b3261e"),
    sel: dark ? "rgba(109,158,255,.2)" : "rgba(47,111,219,.16)", selEdge: v("--accent", "#2f6fdb"),
    marker: v("--ok", "#1e7b3a"), markerLinked: v("--muted", "#5b6676"), boundary: "#e07b00",
    playhead: dark ? "#ff6b6b" : "#d22", snap: "#e07b00", text: v("--fg", "#1d2430"),
    barText: "#10151d", selText: dark ? "#0d1420" : "#fff", view: v("--accent", "#2f6fdb"),
  };
}
DARK.addEventListener("change", () => { COLORS = themeColors(); render(); });

function tickStep(pxPerSecond) {
  for (const s of [0.1, 0.2, 0.5, 1, 2, 5, 10, 15, 30, 60, 120, 300]) {
    if (s * pxPerSecond >= 56) return s;
  }
  return 600;
}

function overlapping() {
  const pairs = [];
  for (let i = 0; i < state.segments.length; i++) {
    for (let j = i + 1; j < state.segments.length; j++) {
      const a = state.segments[i], b = state.segments[j];
      const o = Math.min(a.end_frame, b.end_frame) - Math.max(a.start_frame, b.start_frame);
      if (o > 0) pairs.push({ a, b, frames: o });
    }
  }
  return pairs;
}

function render() {
  assignLanes();
  const r = rows();
  const w = width();
  const dpr = window.devicePixelRatio || 1;
  const canvas = el.canvas;
  canvas.style.height = `${r.height}px`;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(r.height * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(r.height * dpr);
  }
  const g = canvas.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, r.height);
  g.font = "11px system-ui, sans-serif";

  // Seconds: ticks and labels, light grid lines through the lanes.
  const { from, to } = state.view;
  const pxPerSecond = (w - 2 * X0) / ((to - from) / FPS);
  const stepS = tickStep(pxPerSecond);
  const minor = stepS / 5;
  g.fillStyle = COLORS.axis;
  g.strokeStyle = COLORS.axis;
  g.textAlign = "center";
  for (let k = Math.ceil(from / FPS / minor); k * minor <= to / FPS + 1e-9; k++) {
    const t = k * minor;
    const x = Math.round(xOf(t * FPS)) + 0.5;
    const major = Math.abs(t / stepS - Math.round(t / stepS)) < 1e-6;
    g.beginPath();
    g.moveTo(x, r.curveTop - (major ? 8 : 4));
    g.lineTo(x, r.curveTop);
    g.stroke();
    if (major) {
      g.fillText(`${Number(t.toFixed(2))} s`, Math.min(Math.max(x, 14), w - 14), 11);
      g.save();
      g.strokeStyle = COLORS.grid;
      g.beginPath();
      g.moveTo(x, r.curveTop);
      g.lineTo(x, r.height);
      g.stroke();
      g.restore();
    }
  }

  // Whole-body speed (what the boundary suggestions are read from), as a faint area.
  if (state.speed.length > 1) {
    const top = Math.max(...state.speed) || 1;
    g.fillStyle = COLORS.curve;
    g.beginPath();
    g.moveTo(xOf(0), r.curveTop + LAYOUT.curve);
    state.speed.forEach((v, k) => {
      g.lineTo(xOf((k / state.curveFps) * FPS), r.curveTop + LAYOUT.curve - (v / top) * (LAYOUT.curve - 4));
    });
    g.lineTo(xOf(((state.speed.length - 1) / state.curveFps) * FPS), r.curveTop + LAYOUT.curve);
    g.closePath();
    g.fill();
  }

  // The model's proposed segments: dashed outlines over the speed band (the list acts on them).
  if (state.proposals.length) {
    g.save();
    g.setLineDash([5, 3]);
    g.strokeStyle = COLORS.selEdge;
    g.lineWidth = 1.5;
    for (const p of state.proposals) {
      const a = xOf(p.start_frame), b = xOf(p.end_frame);
      g.strokeRect(a + 1, r.curveTop + 1.5, Math.max(1, b - a - 2), LAYOUT.curve - 3);
    }
    g.restore();
  }

  // The new segment being marked.
  const sel = state.selection;
  if (sel.start !== null) {
    const a = xOf(sel.start);
    const b = sel.end !== null ? xOf(sel.end) : a;
    g.fillStyle = COLORS.sel;
    g.fillRect(Math.min(a, b), r.curveTop, Math.abs(b - a), r.height - r.curveTop);
    g.strokeStyle = COLORS.selEdge;
    g.lineWidth = 2;
    for (const x of sel.end !== null ? [a, b] : [a]) {
      g.beginPath();
      g.moveTo(x, r.curveTop);
      g.lineTo(x, r.height);
      g.stroke();
    }
    g.lineWidth = 1;
  }

  // Sentence markers at their time (linked ones grey, unlinked green).
  const linkedIds = new Set(state.segments.flatMap((s) => s.annotations.map((a) => a.id)));
  for (const a of state.annotations) {
    const x = xOf(a.time_s * FPS);
    const y = r.markersTop + 2;
    const hovered = state.hover?.kind === "marker" && state.hover.annotation.id === a.id;
    g.fillStyle = linkedIds.has(a.id) ? COLORS.markerLinked : COLORS.marker;
    g.beginPath();
    g.moveTo(x, y + 12);
    g.lineTo(x - (hovered ? 6 : 4.5), y);
    g.lineTo(x + (hovered ? 6 : 4.5), y);
    g.closePath();
    g.fill();
  }

  // Suggested boundaries: small marks, the snapped one highlighted.
  for (const f of state.boundaries) {
    const x = Math.round(xOf(f)) + 0.5;
    const snapped = state.snap?.frame === f && state.drag;
    g.strokeStyle = COLORS.boundary;
    g.lineWidth = snapped ? 3 : 1.5;
    g.beginPath();
    g.moveTo(x, r.boundariesTop + 1);
    g.lineTo(x, r.boundariesTop + LAYOUT.boundaries - 1);
    g.stroke();
    g.lineWidth = 1;
  }

  // Segments as bars in lanes (overlaps go to further lanes and get a red outline).
  const overlapIds = new Set(overlapping().flatMap((p) => [p.a.id, p.b.id]));
  for (const seg of state.segments) {
    const lane = lanes.get(seg.id);
    const y = r.lanesTop + lane * LAYOUT.lane + 2;
    const x0 = xOf(seg.start_frame), x1 = xOf(seg.end_frame);
    const selected = seg.id === state.selectedId;
    g.fillStyle = selected ? COLORS.segSel : seg.annotations.length ? COLORS.seg : COLORS.segEmpty;
    g.fillRect(x0, y, Math.max(1, x1 - x0), LAYOUT.lane - 4);
    if (overlapIds.has(seg.id)) {
      g.strokeStyle = COLORS.overlap;
      g.setLineDash([4, 3]);
      g.strokeRect(x0 + 0.5, y + 0.5, Math.max(1, x1 - x0) - 1, LAYOUT.lane - 5);
      g.setLineDash([]);
    }
    g.fillStyle = selected ? COLORS.selText : COLORS.barText;
    g.textAlign = "left";
    if (x1 - x0 > 26) {
      g.save();
      g.beginPath();
      g.rect(x0, y, x1 - x0, LAYOUT.lane - 4);
      g.clip();
      const n = seg.annotations.length;
      g.fillText(`${segNo(seg)} · ${n ? plural(n, "sentence") : "no sentences"}`, x0 + 4, y + 11);
      g.restore();
    }
    if (selected) {
      g.fillStyle = "#fff";
      g.strokeStyle = COLORS.segSel;
      for (const x of [x0, x1]) {
        g.fillRect(x - 3, y - 1, 6, LAYOUT.lane - 2);
        g.strokeRect(x - 3 + 0.5, y - 0.5, 5, LAYOUT.lane - 3);
      }
    }
  }

  // Snap indicator line while dragging.
  if (state.drag && state.snap) {
    const x = Math.round(xOf(state.snap.frame)) + 0.5;
    g.strokeStyle = COLORS.snap;
    g.setLineDash([3, 3]);
    g.beginPath();
    g.moveTo(x, r.curveTop);
    g.lineTo(x, r.height);
    g.stroke();
    g.setLineDash([]);
  }

  // Playhead.
  const px = Math.round(xOf(state.frame)) + 0.5;
  g.strokeStyle = COLORS.playhead;
  g.fillStyle = COLORS.playhead;
  g.lineWidth = 2;
  g.beginPath();
  g.moveTo(px, r.curveTop - 6);
  g.lineTo(px, r.height);
  g.stroke();
  g.beginPath();
  g.moveTo(px - 5, r.curveTop - 10);
  g.lineTo(px + 5, r.curveTop - 10);
  g.lineTo(px, r.curveTop - 3);
  g.closePath();
  g.fill();
  g.lineWidth = 1;

  renderReadout();
  renderOverview();
}

// --- overview strip: the whole clip, with the zoomed part framed (shown only when zoomed) ----
const OVERVIEW_H = 22;
const zoomed = () => state.view.from > 0.5 || state.view.to < N - 0.5;
const overviewX = (frame) => X0 + (frame / N) * (width() - 2 * X0);

function renderOverview() {
  const canvas = el.overview;
  const show = zoomed();
  canvas.hidden = !show;
  if (!show) return;
  const w = width();
  const dpr = window.devicePixelRatio || 1;
  canvas.style.height = `${OVERVIEW_H}px`;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(OVERVIEW_H * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(OVERVIEW_H * dpr);
  }
  const g = canvas.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, OVERVIEW_H);
  g.fillStyle = COLORS.grid;
  g.fillRect(X0, OVERVIEW_H / 2 - 1, w - 2 * X0, 2);
  for (const seg of state.segments) {
    g.fillStyle = seg.id === state.selectedId ? COLORS.segSel : COLORS.seg;
    const a = overviewX(seg.start_frame), b = overviewX(seg.end_frame);
    g.fillRect(a, 6, Math.max(1, b - a), OVERVIEW_H - 12);
  }
  const a = overviewX(state.view.from), b = overviewX(state.view.to);
  g.strokeStyle = COLORS.view;
  g.lineWidth = 2;
  g.strokeRect(a + 1, 1, Math.max(2, b - a - 2), OVERVIEW_H - 2);
  g.lineWidth = 1;
  g.fillStyle = COLORS.playhead;
  g.fillRect(Math.round(overviewX(state.frame)) - 1, 0, 2, OVERVIEW_H);
  canvas.setAttribute("aria-valuetext",
    `showing frames ${Math.round(state.view.from)} to ${Math.round(state.view.to)} of ${N}`);
}

// Click or drag on the overview: the zoomed window centres on that point of the clip.
function moveViewTo(x) {
  const span = state.view.to - state.view.from;
  const centre = ((x - X0) / (width() - 2 * X0)) * N;
  const from = Math.max(0, Math.min(N - span, centre - span / 2));
  state.view = { from, to: from + span };
  render();
}
let overviewDrag = false;
el.overview.addEventListener("pointerdown", (event) => {
  overviewDrag = true;
  el.overview.setPointerCapture(event.pointerId);
  moveViewTo(event.clientX - el.overview.getBoundingClientRect().left);
});
el.overview.addEventListener("pointermove", (event) => {
  if (overviewDrag) moveViewTo(event.clientX - el.overview.getBoundingClientRect().left);
});
for (const type of ["pointerup", "pointercancel"]) {
  el.overview.addEventListener(type, () => { overviewDrag = false; });
}

function renderReadout() {
  el.readout.textContent = `frame ${state.frame} / ${N} · ${fmtS(state.frame)} s`;
  el.canvas.setAttribute("aria-valuenow", String(state.frame));
  el.canvas.dataset.frame = String(state.frame);
  el.canvas.dataset.view = `${Math.round(state.view.from)}-${Math.round(state.view.to)}`;
  el.canvas.setAttribute("aria-valuetext", `frame ${state.frame}, ${fmtS(state.frame)} seconds`);
  el.snap.textContent = state.drag && state.snap ? `Snapped to the ${state.snap.label}` : "";
  el.snap.classList.toggle("active", Boolean(state.drag && state.snap));
}

// --- lists, selection panel and checks ------------------------------------------------------
function renderSelection() {
  const { start, end } = state.selection;
  el.selStart.value = start ?? "";
  el.selEnd.value = end ?? "";
  const complete = selectionComplete();
  el.save.disabled = !complete;
  if (start === null && end === null) {
    el.selText.replaceChildren("Press ", h("kbd", {}, "["), " at the start and ", h("kbd", {}, "]"),
      " at the end, or drag on the timeline.");
    el.selState.textContent = "";
  } else if (complete) {
    el.selText.textContent = `${fmtS(start)}–${fmtS(end)} s · ${end - start} frames (${fmtS(end - start)} s)`;
    el.selState.textContent = state.selectionDraft
      ? "(the model's proposal, not saved yet: Enter saves)" : "(not saved yet: Enter saves)";
  } else {
    el.selText.textContent = start === null ? `end at frame ${end}: mark the start with [`
      : `start at frame ${start} (${fmtS(start)} s): mark the end with ]`;
    el.selState.textContent = "(not saved)";
  }
  const names = state.annotations.filter((a) => state.pendingLinks.has(a.id));
  el.selLinks.textContent = names.length
    ? `Sentences to link: ${names.map((a) => `“${a.sentence}”`).join(", ")}`
    : "Sentences to link: none yet (click them in the list).";
}

function segmentItem(seg) {
  const selected = seg.id === state.selectedId;
  const frames = seg.end_frame - seg.start_frame;
  const warnings = [...seg.warnings];
  if (!seg.annotations.length) warnings.unshift("no sentences linked");
  const item = h("li", { class: `segment-item${selected ? " selected" : ""}`,
                         "data-segment-id": seg.id },
    h("button", { type: "button", class: "segment-select", "aria-pressed": String(selected),
                  onclick: () => selectSegment(seg.id) },
      h("strong", {}, `Segment ${segNo(seg)}`), ` frames ${seg.start_frame}–${seg.end_frame}`,
      h("span", { class: "muted" }, ` · ${fmtS(seg.start_frame)}–${fmtS(seg.end_frame)} s · ${frames} frames`)),
    h("span", { class: "segment-sentences" }, plural(seg.annotations.length, "sentence"),
      seg.provenance && seg.provenance !== "drawn"
        ? h("span", { class: "badge", "data-provenance": seg.provenance },
          seg.provenance === "draft-accepted" ? ` model v${seg.draft_model}, accepted`
            : ` model v${seg.draft_model}, adjusted`) : null),
    h("span", { class: "segment-buttons" },
      h("button", { type: "button", class: "small", "aria-label": `Edit ${segName(seg)}`,
                    onclick: () => { state.editing = state.editing === seg.id ? null : seg.id; renderLists(); } },
        "Edit"),
      h("button", { type: "button", class: "small danger", "aria-label": `Delete ${segName(seg)}`,
                    onclick: () => deleteSegment(seg) }, "Delete")));
  if (seg.annotations.length) {
    item.append(h("ul", { class: "segment-linked" },
      seg.annotations.map((a) => h("li", {}, `“${a.sentence}”`, h("span", { class: "muted" }, ` — ${a.annotator}`)))));
  }
  if (warnings.length) {
    item.append(h("ul", { class: "segment-warnings" }, warnings.map((w) => h("li", {}, w))));
  }
  if (state.editing === seg.id) item.append(editForm(seg));
  return item;
}

function editForm(seg) {
  const startId = `edit-start-${seg.id}`, endId = `edit-end-${seg.id}`, errId = `edit-error-${seg.id}`;
  const start = h("input", { id: startId, type: "number", min: "0", max: String(N), step: "1",
                             value: String(seg.start_frame), "aria-describedby": errId });
  const end = h("input", { id: endId, type: "number", min: "0", max: String(N), step: "1",
                           value: String(seg.end_frame), "aria-describedby": errId });
  const error = h("p", { id: errId, class: "field-error", role: "alert" });
  const form = h("form", { class: "segment-edit", "aria-label": `Bounds of ${segName(seg)}` },
    h("div", { class: "stack" }, h("label", { for: startId }, "Start frame"), start),
    h("div", { class: "stack" }, h("label", { for: endId }, "End frame (exclusive)"), end),
    h("button", { type: "submit", class: "primary small" }, "Save"),
    h("button", { type: "button", class: "small", onclick: () => { state.editing = null; renderLists(); } }, "Cancel"),
    error);
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const a = Number(start.value), b = Number(end.value);
    if (!Number.isInteger(a) || !Number.isInteger(b) || a < 0 || b > N || b <= a) {
      error.textContent = `Give whole frames with 0 ≤ start < end ≤ ${N}.`;
      return;
    }
    state.editing = null;
    await setBounds(seg, a, b);
  });
  queueMicrotask(() => start.focus());
  return form;
}

function sentenceItem(a, linkedTo, target) {
  const pressed = target.has(a.id);
  const inRange = (() => {
    const seg = segById(state.selectedId);
    return seg && a.time_s * FPS >= seg.start_frame && a.time_s * FPS <= seg.end_frame;
  })();
  return h("li", { class: `sentence-item${pressed ? " linked" : ""}${inRange ? " in-range" : ""}`,
                   "data-annotation-id": a.id },
    h("button", { type: "button", class: "sentence-toggle", "aria-pressed": String(pressed),
                  onclick: () => toggleLink(a),
                  onmouseenter: () => { state.hover = { kind: "marker", annotation: a }; render(); },
                  onmouseleave: () => { state.hover = null; render(); } },
      h("span", { class: "sentence-time" }, `${a.time_s.toFixed(2)} s`),
      h("span", { class: "sentence-text" }, a.sentence),
      h("span", { class: "sentence-meta muted" },
        `${a.annotator}${linkedTo.length ? ` · in ${linkedTo.map((id) => `segment ${segNo({ id })}`).join(", ")}` : " · not linked"}`),
      a.status === "rejected" ? h("span", { class: "sentence-meta badge review-rejected" },
        `rejected: ${a.review_reason || ""}`) : null),
    h("button", { type: "button", class: "small sentence-seek", title: "Move the playhead here",
                  "aria-label": `Go to ${a.time_s.toFixed(2)} s`,
                  onclick: () => seekTo(Math.floor(a.time_s * FPS + 0.5)) }, "▶"));
}

function renderWarnings() {
  const items = [];
  for (const { a, b, frames } of overlapping()) {
    items.push(h("li", { class: "warn", "data-warning": "overlap" },
      `Segments ${segNo(a)} and ${segNo(b)} overlap by ${frames} frames (${fmtS(frames)} s).`));
  }
  for (const seg of state.segments) {
    if (!seg.annotations.length) {
      items.push(h("li", { class: "warn", "data-warning": "empty" },
        `Segment ${segNo(seg)} has no sentences.`));
    }
    for (const w of seg.warnings.filter((w) => !w.startsWith("overlaps"))) {
      items.push(h("li", { class: "warn", "data-warning": "server" }, `Segment ${segNo(seg)}: ${w}.`));
    }
  }
  const linkedIds = new Set(state.segments.flatMap((s) => s.annotations.map((x) => x.id)));
  const unlinked = state.annotations.filter((a) => !linkedIds.has(a.id));
  if (unlinked.length) {
    items.push(h("li", { class: "warn", "data-warning": "unlinked" },
      `${plural(unlinked.length, "sentence is", "sentences are")} not linked to any segment: `,
      ...unlinked.slice(0, 4).flatMap((a, i) => [i ? ", " : "",
        h("a", { href: "#", onclick: (e) => { e.preventDefault(); seekTo(Math.floor(a.time_s * FPS + 0.5)); } },
          `${a.time_s.toFixed(2)} s`)]),
      unlinked.length > 4 ? ", …" : ""));
  }
  if (!items.length) {
    items.push(h("li", { class: "ok" }, state.segments.length
      ? "No problems: no overlaps, every segment has sentences, every sentence is linked."
      : "No segments yet."));
  }
  el.warnings.replaceChildren(...items);
}

function renderLists() {
  el.segCount.textContent = `(${state.segments.length})`;
  el.segList.replaceChildren(...(state.segments.length ? state.segments.map(segmentItem)
    : [h("li", { class: "muted" }, "None yet: mark one with [ and ], or drag on the timeline.")]));
  const seg = segById(state.selectedId);
  const target = seg ? new Set(seg.annotations.map((a) => a.id)) : state.pendingLinks;
  const linkedTo = new Map();
  for (const s of state.segments) {
    for (const a of s.annotations) linkedTo.set(a.id, [...(linkedTo.get(a.id) || []), s.id]);
  }
  el.sentCount.textContent = `(${state.annotations.length})`;
  el.sentList.replaceChildren(...(state.annotations.length
    ? state.annotations.map((a) => sentenceItem(a, linkedTo.get(a.id) || [], target))
    : [h("li", { class: "muted" }, "No sentences for this clip yet.")]));
  const help = document.getElementById("sentence-help");
  help.textContent = seg ? `Click a sentence to link it to ${segName(seg)}, or again to unlink it.`
    : state.selection.start !== null ? "Click sentences to link them to the new segment when it is saved."
      : "Select a segment (or mark a new one), then click sentences to link or unlink them.";
  renderSelection();
  renderWarnings();
}

// --- the model's proposed segments ------------------------------------------------------------
function proposalItem(p) {
  const n = p.annotation_ids.length;
  const said = p.sentence ? `“${p.sentence}”${p.probability === null ? ""
    : ` ${Math.round(p.probability * 100)}% sure`}` : "no sentence annotators may see yet";
  const takeUp = (save) => {
    state.selectedId = null;
    state.selection = { start: p.start_frame, end: p.end_frame };
    state.pendingLinks = new Set(p.annotation_ids);
    state.selectionDraft = p;
    el.selError.textContent = "";
    seekTo(p.start_frame);
    renderAll();
    if (save) saveSelection();
    else el.selStart.focus();
  };
  const reject = async () => {
    try {
      await mutate(`proposal frames ${p.start_frame}–${p.end_frame} rejected`, () =>
        api(`/clips/${clip.id}/segment-drafts/rejections`, { method: "POST", json: {
          model_version: p.model_version, start_frame: p.start_frame, end_frame: p.end_frame } }));
      state.proposals = state.proposals.filter((q) => q !== p);
      if (state.selectionDraft === p) state.selectionDraft = null;
      renderAll();
    } catch (err) {
      toast(err.detail || String(err), 4000);
    }
  };
  return h("li", { class: "proposal", "data-start": String(p.start_frame),
    "data-end": String(p.end_frame) },
    h("span", { class: "proposal-bounds" },
      `frames ${p.start_frame}–${p.end_frame} (${fmtS(p.start_frame)}–${fmtS(p.end_frame)} s)`),
    h("span", { class: "proposal-sentence" }, ` ${said} · ${plural(n, "sentence")} inside`),
    h("span", { class: "proposal-actions" },
      h("button", { type: "button", class: "small", onclick: () => takeUp(true),
        "aria-label": `Accept the proposed segment, frames ${p.start_frame}–${p.end_frame}` },
        "Accept"),
      h("button", { type: "button", class: "small", onclick: () => takeUp(false),
        "aria-label": `Adjust the proposed segment, frames ${p.start_frame}–${p.end_frame}` },
        "Adjust"),
      h("button", { type: "button", class: "small", onclick: reject,
        "aria-label": `Reject the proposed segment, frames ${p.start_frame}–${p.end_frame}` },
        "Reject")));
}

function renderProposals() {
  el.propCount.textContent = `(${state.proposals.length})`;
  el.propList.replaceChildren(...(state.proposals.length ? state.proposals.map(proposalItem)
    : [h("li", { class: "muted" }, "None: no active model has drafted this clip, or every "
      + "piece is marked or rejected.")]));
}

function renderAll() { renderLists(); renderProposals(); render(); }

el.propOrder.addEventListener("change", async () => {
  try {
    state.proposals = await api(proposalsPath());
    renderProposals();
  } catch (err) {
    toast(err.detail || String(err), 4000);
  }
});

// --- pointer on the timeline ----------------------------------------------------------------
function pointerPos(event) {
  const rect = el.canvas.getBoundingClientRect();
  return { x: event.clientX - rect.left, y: event.clientY - rect.top };
}

el.canvas.addEventListener("pointerdown", (event) => {
  if (event.button !== 0) return;
  const { x, y } = pointerPos(event);
  const hit = hitTest(x, y);
  el.canvas.setPointerCapture(event.pointerId);
  if (!player.paused) togglePlay();
  if (hit.kind === "start" || hit.kind === "end") {
    state.selectedId = hit.seg.id;
    state.drag = { kind: hit.kind, seg: hit.seg, x0: x, start: hit.seg.start_frame,
                   end: hit.seg.end_frame, saved: { start: hit.seg.start_frame, end: hit.seg.end_frame } };
  } else if (hit.kind === "sel-start" || hit.kind === "sel-end") {
    state.drag = { kind: hit.kind, x0: x };
  } else if (hit.kind === "bar") {
    state.drag = { kind: "bar", seg: hit.seg, x0: x };
  } else {
    state.drag = { kind: "create", x0: x, anchor: snapFrame(frameAtX(x)), moved: false };
  }
  renderAll();
});

el.canvas.addEventListener("pointermove", (event) => {
  const { x, y } = pointerPos(event);
  const drag = state.drag;
  if (!drag) {
    const hit = hitTest(x, y);
    el.canvas.style.cursor = ["start", "end", "sel-start", "sel-end"].includes(hit.kind) ? "ew-resize"
      : hit.kind === "bar" ? "pointer" : "crosshair";
    const changed = JSON.stringify(hit.annotation?.id ?? hit.frame ?? hit.seg?.id ?? null) !==
      JSON.stringify(state.hover?.annotation?.id ?? state.hover?.frame ?? state.hover?.seg?.id ?? null);
    state.hover = hit.kind === "none" ? null : hit;
    showTip(hit, x, y);
    if (changed) render();
    return;
  }
  hideTip();
  if (drag.kind === "create") {
    if (!drag.moved && Math.abs(x - drag.x0) < DRAG_PX) return;
    drag.moved = true;
    const f = snapFrame(frameAtX(x));
    state.selectedId = null;
    state.selection = { start: Math.min(drag.anchor, f), end: Math.max(drag.anchor, f) };
    if (state.selection.start === state.selection.end) state.selection.end = null;
  } else if (drag.kind === "start" || drag.kind === "end") {
    const f = snapFrame(frameAtX(x), { exclude: drag.seg.id });
    if (drag.kind === "start") drag.start = Math.min(f, drag.end - 1);
    else drag.end = Math.max(f, drag.start + 1);
    const seg = segById(drag.seg.id);
    if (seg) { seg.start_frame = drag.start; seg.end_frame = drag.end; }
    drag.moved = true;
  } else if (drag.kind === "sel-start" || drag.kind === "sel-end") {
    const f = snapFrame(frameAtX(x));
    const sel = state.selection;
    if (drag.kind === "sel-start") sel.start = Math.min(f, sel.end - 1);
    else sel.end = Math.max(f, sel.start + 1);
    drag.moved = true;
  }
  render();
  if (drag.kind === "create" || drag.kind.startsWith("sel")) renderSelection();
});

async function endDrag(event) {
  const drag = state.drag;
  if (!drag) return;
  state.drag = null;
  const { x } = pointerPos(event);
  if (drag.kind === "create" && !drag.moved) {
    state.snap = null;
    seekTo(frameAtX(x));
  } else if (drag.kind === "bar") {
    selectSegment(drag.seg.id, { seek: false });
    seekTo(clampFrame(frameAtX(x)));
  } else if ((drag.kind === "start" || drag.kind === "end") && drag.moved) {
    // The bar was moved live while dragging; compare with the bounds saved before the drag.
    const before = { ...drag.seg, start_frame: drag.saved.start, end_frame: drag.saved.end };
    await setBounds(before, drag.start, drag.end);
  }
  state.snap = null;
  renderAll();
}
el.canvas.addEventListener("pointerup", endDrag);
el.canvas.addEventListener("pointercancel", endDrag);
el.canvas.addEventListener("pointerleave", () => { if (!state.drag) { state.hover = null; hideTip(); render(); } });
el.canvas.addEventListener("wheel", (event) => {
  if (!event.ctrlKey && !event.shiftKey && Math.abs(event.deltaX) < Math.abs(event.deltaY)) return;
  event.preventDefault();
  const { x } = pointerPos(event);
  if (event.ctrlKey) zoom(event.deltaY > 0 ? 1.25 : 0.8, frameAtX(x));
  else {
    const span = state.view.to - state.view.from;
    const shift = ((event.deltaX || event.deltaY) / width()) * span;
    const from = Math.max(0, Math.min(N - span, state.view.from + shift));
    state.view = { from, to: from + span };
    render();
  }
}, { passive: false });

function showTip(hit, x, y) {
  let text = null;
  if (hit.kind === "marker") {
    const a = hit.annotation;
    text = `${a.time_s.toFixed(2)} s · ${a.annotator}: “${a.sentence}”`;
  } else if (hit.kind === "boundary") {
    text = `Suggested boundary: frame ${hit.frame} (${fmtS(hit.frame)} s)`;
  } else if (hit.kind === "bar" || hit.kind === "start" || hit.kind === "end") {
    const s = hit.seg;
    text = `Segment ${segNo(s)}: frames ${s.start_frame}–${s.end_frame} · ${plural(s.annotations.length, "sentence")}` +
      (hit.kind === "bar" ? "" : " (drag to adjust)");
  }
  if (!text) { hideTip(); return; }
  el.tip.textContent = text; // sentences are user text: never HTML
  el.tip.hidden = false;
  const left = Math.min(Math.max(0, x + 12), el.wrap.clientWidth - el.tip.offsetWidth - 4);
  el.tip.style.left = `${left}px`;
  el.tip.style.top = `${y + 14}px`;
}
function hideTip() { el.tip.hidden = true; }

// --- keyboard --------------------------------------------------------------------------------
function isTyping(target) {
  if (!(target instanceof HTMLElement)) return false;
  if (target.isContentEditable) return true;
  if (target.tagName === "TEXTAREA") return true;
  if (target.tagName === "INPUT") return !["checkbox", "radio", "button"].includes(target.type);
  return false;
}

document.addEventListener("keydown", (event) => {
  const mod = event.ctrlKey || event.metaKey;
  if (mod && !event.altKey && ["z", "Z", "y", "Y"].includes(event.key)) {
    if (isTyping(event.target)) return; // a field's own undo
    event.preventDefault();
    if (event.key === "y" || event.key === "Y" || event.shiftKey) redo();
    else undo();
    return;
  }
  if (event.ctrlKey || event.metaKey || event.altKey) return;
  const { key, code, shiftKey } = event;
  const target = event.target;
  if (isTyping(target)) {
    if (key === "Escape") target.blur();
    return;
  }
  const onControl = target instanceof HTMLElement && ["BUTTON", "A", "SELECT"].includes(target.tagName);
  let handled = true;
  if (key === " " || code === "Space") {
    if (target.tagName === "SELECT") return;
    togglePlay();
  } else if (code === "Comma" || key === "," || key === "<") step(shiftKey ? -Math.round(FPS) : -1);
  else if (code === "Period" || key === "." || key === ">") step(shiftKey ? Math.round(FPS) : 1);
  else if (key === "ArrowLeft" && !onControl) step(shiftKey ? -Math.round(FPS) : -1);
  else if (key === "ArrowRight" && !onControl) step(shiftKey ? Math.round(FPS) : 1);
  else if (key === "Home") seekTo(0);
  else if (key === "End") seekTo(N);
  else if (key === "[") markStart();
  else if (key === "]") markEnd();
  else if (key === "{" || key === "}") {
    const seg = segById(state.selectedId);
    if (!seg) toast("Select a segment first (J / K or click its bar)");
    else if (key === "{") {
      if (state.frame >= seg.end_frame) toast("The start must be before the segment's end");
      else setBounds(seg, state.frame, seg.end_frame);
    } else if (state.frame <= seg.start_frame) toast("The end must be after the segment's start");
    else setBounds(seg, seg.start_frame, state.frame);
  } else if (key === "Enter") {
    if (onControl) return; // let the focused button act
    saveSelection();
  } else if (key === "Escape") {
    if (state.selection.start !== null || state.selection.end !== null) clearSelection();
    else { state.selectedId = null; renderAll(); }
  } else if (key === "l" || key === "L") setLoop(!state.loop);
  else if (key === "j" || key === "J" || key === "PageDown") jumpSegment(1);
  else if (key === "k" || key === "K" || key === "PageUp") jumpSegment(-1);
  else if (key === "-" || key === "_") setSpeed(SPEEDS[Math.max(0, SPEEDS.indexOf(Number(el.speed.value)) - 1)]);
  else if (key === "=" || key === "+") setSpeed(SPEEDS[Math.min(SPEEDS.length - 1, SPEEDS.indexOf(Number(el.speed.value)) + 1)]);
  else if (key === "Delete") {
    const seg = segById(state.selectedId);
    if (seg) deleteSegment(seg);
    else handled = false;
  } else handled = false;
  if (handled) event.preventDefault();
});

// --- controls ----------------------------------------------------------------------------------
el.play.addEventListener("click", togglePlay);
el.back.addEventListener("click", () => step(-1));
el.fwd.addEventListener("click", () => step(1));
el.speed.addEventListener("change", () => setSpeed(Number(el.speed.value)));
el.loop.addEventListener("change", () => setLoop(el.loop.checked));
el.save.addEventListener("click", saveSelection);
el.undo.addEventListener("click", undo);
el.redo.addEventListener("click", redo);
for (const button of document.querySelectorAll("[data-pair-action]")) {
  button.addEventListener("click", () => pair(button.dataset.pairAction));
}
el.clear.addEventListener("click", clearSelection);
el.zoomIn.addEventListener("click", () => zoom(0.5));
el.zoomOut.addEventListener("click", () => zoom(2));
el.zoomFit.addEventListener("click", () => { state.view = { from: 0, to: N }; render(); });
for (const [input, key] of [[el.selStart, "start"], [el.selEnd, "end"]]) {
  input.addEventListener("change", () => {
    const value = input.value === "" ? null : Number(input.value);
    if (value !== null && (!Number.isInteger(value) || value < 0 || value > N)) {
      el.selError.textContent = `Frames are whole numbers from 0 to ${N}.`;
      return;
    }
    state.selectedId = null;
    state.selection[key] = value;
    el.selError.textContent = "";
    renderAll();
  });
  input.addEventListener("keydown", (event) => {
    if (event.key === "Enter") {
      input.dispatchEvent(new Event("change"));
      saveSelection();
    }
  });
}
new ResizeObserver(() => render()).observe(el.wrap);

// A clip still rendering: follow its status and attach the video once it is ready.
async function followRender() {
  if (clip.video_url) { attachVideo(url(clip.video_url)); return; }
  let delay = 1500;
  while (["pending", "rendering"].includes(clip.render_status)) {
    await new Promise((resolve) => setTimeout(resolve, delay));
    delay = Math.min(5000, delay * 1.3);
    try {
      Object.assign(clip, await api(`/clips/${clip.id}`));
    } catch { continue; }
    el.badge.textContent = clip.render_status;
    el.badge.className = `badge ${clip.render_status}`;
  }
  if (clip.video_url) { attachVideo(url(clip.video_url)); toast("Video ready"); }
  else if (clip.render_status === "failed") {
    el.noVideoText.textContent = `The video could not be rendered (${clip.render_error || "no reason recorded"}); the timeline works on its own clock.`;
  }
}

updatePlayButton();
updateHistoryButtons();
renderAll();
loadAll();
followRender();
