// Admin page: users and roles, API tokens (shown once), dataset statistics and exports.
// Every name, sentence and word from the server is added as a text node (h(), charts.js).
import { api, confirmAction, h, toast } from "./api.js";
import { url } from "./url.js";
import { hBarChart, histogram } from "./charts.js";

const $ = (id) => document.getElementById(id);
const ROLES = [...$("new-role").options].map((o) => o.value);
const ROLE_MEANS = {
  annotator: "They will only write sentences.",
  researcher: "They can upload clips, mark segments, review sentences and train models.",
  admin: "They can do everything, including managing users and exporting the dataset.",
};
let users = [];

const parseTime = (s) => (s ? new Date(/[zZ]|[+-]\d\d:?\d\d$/.test(s) ? s : `${s}Z`) : null);
function when(s) {
  const d = parseTime(s);
  return d ? d.toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" }) : "—";
}
const fixed = (x, d = 2) => (x === null || x === undefined ? "—" : Number(x).toFixed(d));
const pct = (x) => (x === null || x === undefined ? "—" : `${Math.round(100 * x)} %`);

function setFieldError(input, errorId, message) {
  $(errorId).textContent = message;
  if (message) input.setAttribute("aria-invalid", "true"); else input.removeAttribute("aria-invalid");
}

// --- users --------------------------------------------------------------------------------
function userRow(user) {
  const error = h("p", { class: "field-error row-error", role: "alert", id: `user-${user.id}-error` });
  const role = h("select", { "aria-label": `Role of ${user.name}`, "aria-describedby": error.id,
    "data-user": user.id, class: "role-select" },
  ROLES.map((r) => h("option", { value: r, selected: r === user.role ? "" : null }, r)));
  role.addEventListener("change", async () => {
    error.textContent = "";
    const sure = await confirmAction(`Make ${user.name} ${role.value === "admin" ? "an" : "a"} ` +
      `${role.value}? ${ROLE_MEANS[role.value] || ""}`, `Make ${role.value}`);
    if (!sure) {
      role.value = user.role;
      role.focus();
      return;
    }
    try {
      const updated = await api(`/users/${user.id}`, { method: "PATCH", json: { role: role.value } });
      Object.assign(user, updated);
      toast(`${user.name} is now ${updated.role}`);
    } catch (e) {
      role.value = user.role;
      error.textContent = e.message;
    }
  });
  const toggle = h("button", { type: "button", class: user.is_active ? "danger-outline" : "",
    "aria-label": `${user.is_active ? "Deactivate" : "Reactivate"} ${user.name}` },
  user.is_active ? "Deactivate" : "Reactivate");
  toggle.addEventListener("click", async () => {
    error.textContent = "";
    if (user.is_active && !await confirmAction(`Deactivate ${user.name}? They can no longer ` +
      "sign in and their API tokens stop working; their sentences stay.", "Deactivate",
    { danger: true })) {
      toggle.focus();
      return;
    }
    toggle.disabled = true;
    try {
      await api(`/users/${user.id}`, { method: "PATCH", json: { is_active: !user.is_active } });
      toast(`${user.name} ${user.is_active ? "deactivated" : "reactivated"}`);
      await loadUsers();
      document.querySelector(`#user-${user.id} button`)?.focus();
    } catch (e) {
      error.textContent = e.message;
      toggle.disabled = false;
    }
  });
  const tokens = h("button", { type: "button", "aria-label": `API tokens of ${user.name}`,
    onclick: () => { $("token-user").value = String(user.id); loadTokens(); $("token-name").focus(); } },
  "Tokens");
  const sessions = h("button", { type: "button", "aria-label": `Browser sessions of ${user.name}`,
    onclick: () => { $("session-user").value = String(user.id); loadSessions(); $("session-user").focus(); } },
  "Sessions");
  return h("tr", { id: `user-${user.id}`, class: user.is_active ? "" : "inactive" },
    h("td", {}, h("strong", {}, user.name)),
    h("td", {}, role),
    h("td", {}, h("span", { class: `badge ${user.is_active ? "succeeded" : "failed"}` },
      user.is_active ? "active" : "deactivated")),
    h("td", {}, when(user.created_at)),
    h("td", { class: "actions" }, toggle, " ", tokens, " ", sessions, error));
}

async function loadUsers() {
  try {
    users = await api("/users?limit=1000");
    $("users-error").textContent = "";
    $("users-table").tBodies[0].replaceChildren(...users.map(userRow));
    const select = $("token-user");
    const chosen = select.value;
    select.replaceChildren(...users.map((u) => h("option", { value: u.id },
      `${u.name} (${u.role}${u.is_active ? "" : ", deactivated"})`)));
    if (chosen && users.some((u) => String(u.id) === chosen)) select.value = chosen;
    const sessionSelect = $("session-user");
    const sessionChosen = sessionSelect.value;
    sessionSelect.replaceChildren(...users.map((u) => h("option", { value: u.id }, u.name)));
    if (sessionChosen && users.some((u) => String(u.id) === sessionChosen)) {
      sessionSelect.value = sessionChosen;
    }
  } catch (e) {
    $("users-error").textContent = `Could not load the users: ${e.message}`;
  }
}

async function createUser(event) {
  event.preventDefault();
  const name = $("new-name"), role = $("new-role"), password = $("new-password");
  for (const [input, id] of [[name, "new-name-error"], [role, "new-role-error"],
    [password, "new-password-error"]]) setFieldError(input, id, "");
  const value = name.value.trim();
  // Check everything, show every problem at once, and put the focus on the first.
  const problems = [];
  if (!value) problems.push([name, "new-name-error", "Give the user a name."]);
  else if (!/^[A-Za-z0-9._-]+$/.test(value)) {
    problems.push([name, "new-name-error", "Use only letters, digits, “-”, “_” or “.”."]);
  }
  if (password.value && password.value.length < 8) {
    problems.push([password, "new-password-error", "A password needs at least 8 characters."]);
  }
  if (!ROLES.includes(role.value)) problems.push([role, "new-role-error", "Choose a role."]);
  for (const [input, errorId, message] of problems) setFieldError(input, errorId, message);
  if (problems.length) {
    problems[0][0].focus();
    return;
  }
  try {
    const user = await api("/users", { method: "POST", json: { name: value, role: role.value,
      password: password.value || null } });
    toast(`Created ${user.name} (${user.role})`);
    event.target.reset();
    await loadUsers();
    name.focus();
  } catch (e) {
    const message = e.message;
    if (/password/i.test(message)) setFieldError(password, "new-password-error", message);
    else if (/role/i.test(message)) setFieldError(role, "new-role-error", message);
    else setFieldError(name, "new-name-error", message);
  }
}

// --- tokens -------------------------------------------------------------------------------
// DELETE answers 204 with an empty body that FastAPI still labels application/json, which
// api.js tries to parse: that SyntaxError means the request succeeded. (Drop this once api.js
// returns null for 204.)
async function apiDelete(path) {
  try {
    await api(path, { method: "DELETE" });
  } catch (e) {
    if (!(e instanceof SyntaxError)) throw e;
  }
}

async function loadTokens() {
  const userId = $("token-user").value;
  const body = $("tokens-table").tBodies[0];
  $("token-user-error").textContent = "";
  if (!userId) {
    body.replaceChildren();
    return;
  }
  try {
    const tokens = await api(`/users/${userId}/tokens`);
    body.replaceChildren(...(tokens.length ? tokens.map((t) => {
      const revoke = t.revoked ? null : h("button", { type: "button", "aria-label":
        `Revoke token ${t.name}`, class: "danger-outline" }, "Revoke");
      revoke?.addEventListener("click", async () => {
        revoke.disabled = true;
        try {
          await apiDelete(`/tokens/${t.id}`);
          toast(`Token ${t.name} revoked`);
          await loadTokens();
        } catch (e) {
          $("token-user-error").textContent = e.message;
          revoke.disabled = false;
        }
      });
      return h("tr", { id: `token-${t.id}` }, h("td", {}, t.name), h("td", {}, when(t.created_at)),
        h("td", {}, when(t.last_used_at)),
        h("td", {}, h("span", { class: `badge ${t.revoked ? "failed" : "succeeded"}` },
          t.revoked ? "revoked" : "valid")),
        h("td", {}, revoke));
    }) : [h("tr", {}, h("td", { colspan: 5, class: "muted" }, "No tokens."))]));
  } catch (e) {
    $("token-user-error").textContent = e.message;
  }
}

async function issueToken(event) {
  event.preventDefault();
  const userId = $("token-user").value;
  const name = $("token-name");
  setFieldError(name, "token-name-error", "");
  if (!userId) {
    $("token-user-error").textContent = "Choose a user first.";
    return;
  }
  if (!name.value.trim()) {
    setFieldError(name, "token-name-error", "Give the token a name (e.g. what it is for).");
    name.focus();
    return;
  }
  try {
    const issued = await api(`/users/${userId}/tokens`, { method: "POST",
      json: { name: name.value.trim() } });
    $("issued-token").hidden = false;
    const field = $("issued-token-value");
    field.value = issued.token;
    field.focus();
    field.select();
    await loadTokens();
  } catch (e) {
    setFieldError(name, "token-name-error", e.message);
  }
}

async function copyToken() {
  const field = $("issued-token-value");
  try {
    await navigator.clipboard.writeText(field.value);
    toast("Token copied");
  } catch {
    field.select();
    toast("Press Ctrl+C to copy the selected token");
  }
}

// --- sessions -----------------------------------------------------------------------------
async function loadSessions() {
  const userId = $("session-user").value;
  const body = $("sessions-table").tBodies[0];
  $("sessions-error").textContent = "";
  if (!userId) {
    body.replaceChildren();
    return;
  }
  try {
    const sessions = await api(`/users/${userId}/sessions`);
    body.replaceChildren(...(sessions.length ? sessions.map((s) => {
      const end = s.active ? h("button", { type: "button", class: "danger-outline",
        "aria-label": `End the session signed in ${when(s.created_at)}` }, "End") : null;
      end?.addEventListener("click", async () => {
        end.disabled = true;
        try {
          await apiDelete(`/sessions/${s.id}`);
          toast("Session ended");
          await loadSessions();
        } catch (e) {
          $("sessions-error").textContent = e.message;
          end.disabled = false;
        }
      });
      const state = s.active ? "active" : s.revoked_at ? "ended" : "expired";
      return h("tr", { id: `session-${s.id}` }, h("td", {}, when(s.created_at)),
        h("td", {}, when(s.last_seen_at)), h("td", {}, when(s.expires_at)),
        h("td", {}, s.address || "—"),
        h("td", { class: "user-agent", title: s.user_agent || "" }, s.user_agent || "—"),
        h("td", {}, h("span", { class: `badge ${s.active ? "succeeded" : "failed"}` }, state)),
        h("td", {}, end));
    }) : [h("tr", {}, h("td", { colspan: 7, class: "muted" }, "No sessions."))]));
  } catch (e) {
    $("sessions-error").textContent = e.message;
  }
}

async function endAllSessions() {
  const userId = $("session-user").value;
  if (!userId) return;
  try {
    await api(`/users/${userId}/sessions/revoke`, { method: "POST" });
    toast("Signed out everywhere");
    await loadSessions();
  } catch (e) {
    $("sessions-error").textContent = e.message;
  }
}

// --- statistics ---------------------------------------------------------------------------
const binLabel = (b) => (b.hi === null ? `${b.lo}+` : b.hi === b.lo ? `${b.lo}` : `${b.lo}–${b.hi}`);

function summary(s, unit = "") {
  if (!s || !s.n) return "no data";
  return `mean ${fixed(s.mean, 1)}${unit} · median ${fixed(s.median, 1)}${unit} · ` +
    `${fixed(s.min, 0)}–${fixed(s.max, 0)}${unit} (n = ${s.n})`;
}

const figure = (caption, chart, id) => h("figure", { id }, chart, h("figcaption", {}, caption));

function statsView(stats) {
  const c = stats.counts;
  const tile = (label, value, id) => h("div", { class: "stat", id }, h("span", { class: "stat-value" },
    value), h("span", { class: "stat-label" }, label));
  const tiles = h("div", { class: "stat-tiles" },
    tile("clips", c.clips, "stat-clips"),
    tile("annotated clips", c.annotated_clips, "stat-annotated-clips"),
    tile("segments", c.segments, "stat-segments"),
    tile("segments with sentences", c.segments_with_sentences, "stat-segments-linked"),
    tile("sentences", c.annotations, "stat-sentences"),
    tile("training pairs", c.pairs, "stat-pairs"),
    tile("annotators", c.annotators, "stat-annotators"),
    tile("vocabulary (words)", stats.vocabulary_size, "stat-vocabulary"));
  const charts = h("div", { class: "stat-charts" },
    figure(`Sentences per clip: ${summary(stats.sentences_per_clip)}`,
      histogram(stats.sentences_per_clip_histogram.map((b) => ({ label: binLabel(b), count: b.count })),
        { label: "Histogram of sentences per clip", xLabel: "sentences per clip", yLabel: "clips",
          className: "sentences-per-clip" }), "hist-sentences-per-clip"),
    figure(`Words per sentence: ${summary(stats.words_per_sentence)}`,
      histogram(stats.words_per_sentence_histogram.map((b) => ({ label: binLabel(b), count: b.count })),
        { label: "Histogram of words per sentence", xLabel: "words per sentence", yLabel: "sentences",
          binWidth: 24, className: "words-per-sentence" }), "hist-words-per-sentence"),
    stats.annotators.length ? figure("Sentences per annotator",
      hBarChart(stats.annotators.map((a) => ({ label: a.annotator, value: a.n_sentences,
        title: `${a.annotator}: ${a.n_sentences} sentences, ${a.n_linked} linked` })),
      { label: "Sentences per annotator", className: "per-annotator" }), "bars-per-annotator")
      : null,
    stats.top_words.length ? figure("Most frequent words",
      hBarChart(stats.top_words.slice(0, 12).map((w) => ({ label: w.word, value: w.count })),
        { label: "Most frequent words", labelWidth: 110, rowHeight: 18, className: "top-words" }),
      "bars-top-words") : null);

  const a = stats.agreement;
  const PAIR_KINDS = { typed: "both typed", "draft-edited": "with an edited draft",
    "draft-accepted": "with an accepted draft" };
  const agreement = h("div", { class: "agreement" },
    h("h3", {}, "Agreement between annotators of the same segment"),
    a.n_pairs ? h("dl", { class: "metric-numbers" },
      h("dt", {}, "Compared"), h("dd", {}, `${a.n_pairs} sentence pairs on ${a.n_segments_compared} segments`),
      h("dt", {}, "ROUGE-L"), h("dd", {}, summary(a.rouge_l)),
      h("dt", {}, "Word overlap (Jaccard)"), h("dd", {}, summary(a.jaccard)),
      h("dt", {}, "BLEU-2"), h("dd", {}, summary(a.bleu2)),
      h("dt", {}, "Timestamp distance"), h("dd", {}, summary(a.time_diff_s, " s")),
      h("dt", {}, "Timestamps inside their segment"), h("dd", {}, pct(a.time_inside_segment)),
      // Once drafts are in use: agreement with the model's voice is not the crowd agreeing.
      ...((a.by_provenance || []).some((row) => row.provenance !== "typed")
        ? a.by_provenance.flatMap((row) => [
          h("dt", {}, `ROUGE-L, ${PAIR_KINDS[row.provenance] || row.provenance}`),
          h("dd", { "data-provenance": row.provenance }, `${summary(row.rouge_l)} (${row.n_pairs} pairs)`)])
        : []))
      : h("p", { class: "muted" }, "No segment has sentences from two annotators yet."),
    stats.annotators.length ? h("div", { class: "table-scroll" }, h("table", { class: "annotators-table", id: "annotators-table" },
      h("thead", {}, h("tr", {}, ["Annotator", "Sentences", "Linked", "Words (mean)",
        "ROUGE-L", "Jaccard", "Time diff", "Flags"].map((t) => h("th", { scope: "col" }, t)))),
      h("tbody", {}, stats.annotators.map((row) => h("tr", { class: row.flags.length ? "flagged" : "" },
        h("td", {}, row.annotator), h("td", {}, row.n_sentences), h("td", {}, row.n_linked),
        h("td", {}, fixed(row.mean_words, 1)), h("td", {}, fixed(row.mean_rouge_l)),
        h("td", {}, fixed(row.mean_jaccard)),
        h("td", {}, row.mean_time_diff_s === null ? "—" : `${fixed(row.mean_time_diff_s, 1)} s`),
        h("td", {}, row.flags.map((f) => h("span", { class: "badge failed" }, f)),
          row.flags.length ? h("a", { class: "review-link", href:
            url(`/review?annotator=${encodeURIComponent(row.annotator)}`) }, " review their sentences")
            : null)))))) : null);

  const outliers = h("div", { class: "outliers" },
    h("h3", {}, `Length outliers (${stats.n_length_outliers})`),
    stats.length_fences ? h("p", { class: "muted small" },
      `Sentences outside ${fixed(stats.length_fences[0], 1)}–${fixed(stats.length_fences[1], 1)}` +
      " words (Tukey fences).") : null,
    stats.length_outliers.length ? h("div", { class: "table-scroll" }, h("table", { id: "outliers-table" },
      h("thead", {}, h("tr", {}, ["Sentence", "Words", "Kind", "Annotator"]
        .map((t) => h("th", { scope: "col" }, t)))),
      h("tbody", {}, stats.length_outliers.map((o) => h("tr", {},
        h("td", { class: "sentence-cell" }, o.sentence), h("td", {}, o.n_words),
        h("td", {}, o.kind), h("td", {}, o.annotator))))))
      : h("p", { class: "muted" }, "None."));
  // A large dataset: the counts are live, the rest is the worker's latest computation.
  let asOf = null;
  if (stats.as_of || stats.refreshing) {
    const rest = stats.as_of ? `the rest as of ${when(stats.as_of)}` : "the rest is being computed";
    const again = stats.as_of && stats.refreshing ? " (being recomputed)" : "";
    asOf = h("p", { class: "muted small", id: "stats-as-of" }, `Counts are live; ${rest}${again}.`);
  }
  const columns = h("div", { class: "stat-columns" }, agreement, outliers);
  return [asOf, tiles, charts, columns].filter(Boolean);
}

async function loadStats() {
  try {
    const stats = await api("/stats");
    $("stats-error").textContent = "";
    $("stats").replaceChildren(...statsView(stats));
  } catch (e) {
    $("stats-error").textContent = `Could not load the statistics: ${e.message}`;
  }
}

// --- annotator instructions ----------------------------------------------------------------
// Examples are edited one a line, "sentence | why".
const exampleLines = (examples) => examples.map((e) => (e.why ? `${e.sentence} | ${e.why}` : e.sentence))
  .join("\n");
const parseExamples = (text) => text.split("\n").map((line) => line.trim()).filter(Boolean)
  .map((line) => {
    const [sentence, ...why] = line.split("|");
    return { sentence: sentence.trim(), why: why.join("|").trim() };
  });

async function loadGuidance() {
  try {
    const g = await api("/guidance");
    $("guide-instructions").value = g.instructions;
    $("guide-good").value = exampleLines(g.good_examples);
    $("guide-bad").value = exampleLines(g.bad_examples);
    $("guide-state").textContent = g.is_default ? "The built-in text (not edited yet)."
      : `Last edited by ${g.updated_by || "?"} on ${when(g.updated_at)}.`;
  } catch (e) {
    $("guide-error").textContent = `Could not load the instructions: ${e.message}`;
  }
}

async function saveGuidance(event) {
  event.preventDefault();
  $("guide-error").replaceChildren();
  try {
    await api("/guidance", { method: "PUT", json: {
      instructions: $("guide-instructions").value,
      good_examples: parseExamples($("guide-good").value),
      bad_examples: parseExamples($("guide-bad").value),
    } });
    toast("Instructions saved: annotators see them on their next task");
    await loadGuidance();
  } catch (e) {
    const problems = e.problems && e.problems.length ? e.problems : [e.message];
    $("guide-error").replaceChildren(h("ul", {}, problems.map((p) => h("li", {}, p))));
  }
}

const STRATEGY_MEANS = {
  "least-annotated": "The clip with the fewest sentences per second; with a trained model, clips "
    + "whose sentences it finds perplexing or that it describes differently from the crowd.",
  random: "Any clip, at random: the baseline to compare the others with.",
  uncertain: "Every clip first reaches the coverage floor; then the clip the active model is "
    + "least sure of (1 − the probability of its best sentence), scored by the worker.",
};

function showStrategyMeaning() {
  $("strategy-means").textContent = STRATEGY_MEANS[$("strategy-choice").value] || "";
  $("strategy-floor").disabled = $("strategy-choice").value !== "uncertain";
}

async function loadStrategy() {
  try {
    const s = await api("/task-strategy");
    $("strategy-choice").value = s.strategy;
    $("strategy-floor").value = s.coverage_floor;
    $("draft-mode").value = s.draft_mode;
    const who = s.is_default ? "The server's setting (MOTIONSCRIBE_TASK_STRATEGY)."
      : `Set by ${s.updated_by || "?"} on ${when(s.updated_at)}.`;
    $("strategy-state").textContent = `${who} The active model has scored ${s.n_scored} of `
      + `${s.n_clips} rendered clips.`;
    showStrategyMeaning();
  } catch (e) {
    $("strategy-error").textContent = `Could not load the task strategy: ${e.message}`;
  }
}

async function saveStrategy(event) {
  event.preventDefault();
  const floor = $("strategy-floor");
  setFieldError(floor, "strategy-error", "");
  const value = Number(floor.value);
  if (!Number.isInteger(value) || value < 0 || value > 100) {
    setFieldError(floor, "strategy-error", "The coverage floor is a whole number from 0 to 100.");
    floor.focus();
    return;
  }
  try {
    await api("/task-strategy", { method: "PUT", json: {
      strategy: $("strategy-choice").value, coverage_floor: value,
      draft_mode: $("draft-mode").value } });
    toast("Task strategy saved: it applies from the next task");
    await loadStrategy();
  } catch (e) {
    setFieldError(floor, "strategy-error", e.message);
  }
}

$("strategy-form").addEventListener("submit", saveStrategy);
$("strategy-choice").addEventListener("change", showStrategyMeaning);
loadStrategy();
$("guidance-form").addEventListener("submit", saveGuidance);
loadGuidance();
$("create-user").addEventListener("submit", createUser);
$("issue-token").addEventListener("submit", issueToken);
$("token-user").addEventListener("change", () => { $("issued-token").hidden = true; loadTokens(); });
$("copy-token").addEventListener("click", copyToken);
$("session-user").addEventListener("change", loadSessions);
$("end-all-sessions").addEventListener("click", endAllSessions);
loadUsers().then(() => { loadTokens(); loadSessions(); });
loadStats();

// --- exports: what they hold --------------------------------------------------------------
// The choices go into every export link's query; the summary (GET /export/summary, the same
// query) says what the pairs export would hold, or what is wrong, before anything downloads.
const EXPORTS = { "export-csv": "dataset.csv", "export-zip": "dataset.zip",
  "export-humanml3d": "humanml3d.zip", "export-kit": "kit.zip", "export-elan": "elan.zip",
  "export-label-studio": "label-studio.zip" };
let exportSeq = 0;

function exportQuery() {
  const params = new URLSearchParams();
  const put = (name, value) => { if (value) params.set(name, value); };
  put("status", $("export-status").value);
  put("annotator", $("export-annotator").value.trim());
  put("since", $("export-since").value);
  put("until", $("export-until").value);
  put("part", $("export-part").value);
  return params;
}

async function updateExports() {
  const seq = ++exportSeq;
  const params = exportQuery();
  for (const [id, file] of Object.entries(EXPORTS)) {
    const own = new URLSearchParams(params);
    if ($("export-unlinked").checked && (file === "dataset.csv" || file === "dataset.zip")) {
      own.set("include", "unlinked");
    }
    const query = own.toString();
    $(id).href = url(`/api/v1/export/${file}${query ? `?${query}` : ""}`);
  }
  const since = $("export-since").value;
  const until = $("export-until").value;
  if (since && until && until < since) {
    $("export-summary").textContent = "";
    $("export-error").textContent = "The end date comes before the start: nothing would go out.";
    for (const id of Object.keys(EXPORTS)) $(id).setAttribute("aria-disabled", "true");
    return;
  }
  const withUnlinked = new URLSearchParams(params);
  if ($("export-unlinked").checked) withUnlinked.set("include", "unlinked");
  try {
    const counts = await api(`/export/summary?${withUnlinked}`);
    if (seq !== exportSeq) return;
    $("export-error").textContent = "";
    $("export-summary").textContent = `The pairs export holds ${counts.sentences} ` +
      `sentence${counts.sentences === 1 ? "" : "s"} in ${counts.segments} segment` +
      `${counts.segments === 1 ? "" : "s"} of ${counts.clips} clip${counts.clips === 1 ? "" : "s"}` +
      ` by ${counts.annotators} annotator${counts.annotators === 1 ? "" : "s"}.`;
    for (const id of Object.keys(EXPORTS)) $(id).removeAttribute("aria-disabled");
  } catch (error) {
    if (seq !== exportSeq) return;
    $("export-summary").textContent = "";
    $("export-error").textContent = error.detail || String(error);
    for (const id of Object.keys(EXPORTS)) $(id).setAttribute("aria-disabled", "true");
  }
}

for (const id of ["export-status", "export-since", "export-until", "export-part",
  "export-unlinked"]) {
  $(id).addEventListener("change", updateExports);
}
let exportTimer = null;
$("export-annotator").addEventListener("input", () => {
  clearTimeout(exportTimer);
  exportTimer = setTimeout(updateExports, 300);
});
$("export-choice").addEventListener("submit", (event) => event.preventDefault());
// A choice the server refused downloads nothing (the links would fetch an error).
for (const id of Object.keys(EXPORTS)) {
  $(id).addEventListener("click", (event) => {
    if ($(id).getAttribute("aria-disabled") === "true") event.preventDefault();
  });
}
updateExports();

// --- gold clips and annotator quality --------------------------------------------------------
async function loadGold() {
  try {
    const [clips, quality] = await Promise.all([api("/gold-clips"), api("/stats/annotators")]);
    $("gold-clips").replaceChildren(...(clips.length ? clips.map((c) => h("li", {},
      h("a", { href: url(`/clips/${c.clip_id}/segment`) }, `${c.clip_id} · ${c.name}`),
      ` · ${c.n_references} reference sentence${c.n_references === 1 ? "" : "s"}`))
      : [h("li", { class: "muted" }, "No gold clip yet.")]));
    const rated = quality.filter((q) => q.gold_agreement !== null);
    $("quality-chart").replaceChildren(...(rated.length ? [hBarChart(
      rated.map((q) => ({ label: q.annotator, value: q.gold_agreement })),
      { label: "Agreement with the gold sentences per annotator", max: 1,
        format: (v) => `${Math.round(v * 100)} %`, className: "quality-chart" })] : []));
    $("quality-table").querySelector("tbody").replaceChildren(...quality.map((q) => h("tr",
      { "data-annotator": q.annotator },
      h("td", {}, q.annotator), h("td", {}, String(q.n_sentences)), h("td", {}, String(q.n_gold)),
      h("td", {}, pct(q.gold_agreement)),
      h("td", {}, q.median_task_s === null ? "—" : `${q.median_task_s.toFixed(0)} s`),
      h("td", {}, pct(q.skip_rate)))));
  } catch (err) {
    $("gold-error").textContent = err.detail || String(err);
  }
}

async function markGold(gold) {
  const id = Number($("gold-clip").value);
  $("gold-error").textContent = "";
  if (!Number.isInteger(id) || id < 1) {
    $("gold-error").textContent = "Give the clip's id (the number on the Clips page).";
    return;
  }
  try {
    const clip = await api(`/clips/${id}/gold`, { method: "PUT", json: { gold } });
    toast(gold ? `Clip ${clip.clip_id} is gold` : `Clip ${clip.clip_id} is no longer gold`);
    await loadGold();
  } catch (err) {
    $("gold-error").textContent = err.detail || String(err);
  }
}
$("gold-form").addEventListener("submit", (event) => { event.preventDefault(); markGold(true); });
$("gold-unmark").addEventListener("click", () => markGold(false));
loadGold();
