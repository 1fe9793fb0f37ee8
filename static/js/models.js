// Models page: start a training run, follow it live, read the history of runs with their
// metrics, activate a model version. Everything goes through the JSON API.
import { api, h, toast } from "./api.js";
import { barChart, lineChart, reliabilityChart } from "./charts.js";

const POLL_MS = 1000;
const DONE = new Set(["succeeded", "failed"]);
const $ = (id) => document.getElementById(id);
// Runs whose details are open / were closed by the user, kept across refreshes.
const openRuns = new Set();
const closedRuns = new Set();
let shownRuns = ""; // the runs JSON last drawn: redraw only on change (keeps focus and scroll)
let tracking = null; // id of the run being polled

// --- formatting ---------------------------------------------------------------------------
// The API sends UTC timestamps, sometimes without an offset; read those as UTC.
const parseTime = (s) => (s ? new Date(/[zZ]|[+-]\d\d:?\d\d$/.test(s) ? s : `${s}Z`) : null);
function when(s) {
  const d = parseTime(s);
  return d ? d.toLocaleString(undefined, { dateStyle: "medium", timeStyle: "medium" }) : "—";
}
function seconds(s) {
  if (s === null || s === undefined || Number.isNaN(s)) return "—";
  if (s < 1) return `${Math.round(s * 1000)} ms`;
  if (s < 120) return `${s.toFixed(1)} s`;
  return `${Math.floor(s / 60)} min ${Math.round(s % 60)} s`;
}
const pct = (x) => (x === null || x === undefined ? "—" : `${(100 * x).toFixed(1)} %`);
const num = (x, d = 3) => (x === null || x === undefined ? "—" : Number(x).toFixed(d));

function duration(run) {
  const a = parseTime(run.started_at), b = parseTime(run.finished_at);
  return a && b ? (b - a) / 1000 : null;
}

// Metrics as a run records them (app.training.runs): accuracy_at_k (list, k = 1..), bleu4,
// rouge_l, symbol_accuracy, label_accuracy, calibration_error (top sentence) and
// calibration_error_top_k, brier_top_k, reliability_top_k (bins), not_sure_wrong and
// not_sure_right, n_test_segments, exact_match_ceiling, describe_ms_p50; or
// evaluation "unavailable" with a reason when there were too few clips to hold any out.
export function readMetrics(metrics) {
  const m = metrics || {};
  let acc = m.accuracy_at_k;
  if (!Array.isArray(acc)) {
    acc = [];
    for (let k = 1; `accuracy@${k}` in m; k += 1) acc.push(m[`accuracy@${k}`]);
  }
  return {
    accuracy: acc.map(Number),
    bleu4: m.bleu4 ?? null,
    rougeL: m.rouge_l ?? null,
    symbolAccuracy: m.symbol_accuracy ?? null,
    labelAccuracy: m.label_accuracy ?? null,
    ece: m.calibration_error ?? null,
    eceTopK: m.calibration_error_top_k ?? null,
    brier: m.brier_top_k ?? null,
    reliability: Array.isArray(m.reliability_top_k) ? m.reliability_top_k : [],
    notSureWrong: m.not_sure_wrong ?? null,
    notSureRight: m.not_sure_right ?? null,
    rightWhen: m.right_when ?? "label",
    nTest: m.n_test_segments ?? null,
    ceiling: m.exact_match_ceiling ?? null,
    describeMs: m.describe_ms_p50 ?? null,
    nSymbols: m.n_symbols ?? null,
    nReused: m.n_symbols_reused ?? null,
    unavailable: m.evaluation === "unavailable" ? (m.reason || "no held-out test") : null,
  };
}

const badge = (status) => h("span", { class: `badge ${status}` }, status);

// --- progress -----------------------------------------------------------------------------
function showProgress(run) {
  const box = $("run-progress");
  box.hidden = false;
  box.dataset.status = run.status;
  $("progress-run").textContent = `#${run.id}`;
  const stage = run.status === "queued" ? "queued, waiting for a worker" : run.stage || run.status;
  $("progress-stage").textContent = DONE.has(run.status) ? run.status : stage;
  const bar = $("run-progress-bar");
  const value = run.status === "succeeded" ? 1 : Math.max(0, Math.min(1, run.progress || 0));
  bar.value = value;
  bar.textContent = `${Math.round(value * 100)} %`;
  let text = `${Math.round(value * 100)} %`;
  if (run.status === "failed") text = `failed: ${run.error || "no error recorded"}`;
  else if (run.status === "succeeded") text = "done";
  $("progress-text").textContent = text;
}

const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

async function track(runId) {
  if (tracking === runId) return;
  tracking = runId;
  $("start-training").disabled = true;
  let run = null;
  while (tracking === runId) {
    try {
      run = await api(`/training-runs/${runId}`);
      $("train-error").textContent = "";
    } catch (e) {
      $("train-error").textContent = `Could not read run #${runId}: ${e.message}`;
      await sleep(POLL_MS * 3);
      continue;
    }
    showProgress(run);
    if (DONE.has(run.status)) break;
    await sleep(POLL_MS);
  }
  tracking = null;
  $("start-training").disabled = false;
  if (run && DONE.has(run.status)) {
    openRuns.add(run.id);
    toast(run.status === "succeeded" ? `Run #${run.id} succeeded` : `Run #${run.id} failed`);
    await refresh();
// Runs can also start without this page (auto-training, other researchers): look now and then.
setInterval(() => { if (tracking === null && !document.hidden) refreshRuns(); }, 15000);
  }
}

async function startTraining() {
  const button = $("start-training");
  if (button.disabled) return;
  button.disabled = true;
  $("train-error").textContent = "";
  try {
    const run = await api("/training-runs", { method: "POST", json: {} });
    toast(`Run #${run.id} queued`);
    showProgress(run);
    await refreshRuns();
    track(run.id);
  } catch (e) {
    $("train-error").textContent = e.message;
    button.disabled = false;
  }
}

// --- runs ---------------------------------------------------------------------------------
function metricsBlock(run) {
  const m = readMetrics(run.metrics);
  if (m.unavailable) {
    return h("p", { class: "muted run-metrics-none" }, "No test metrics: ", m.unavailable, ".");
  }
  if (!m.accuracy.length && m.bleu4 === null) {
    return run.status === "succeeded" ? h("p", { class: "muted" }, "No metrics recorded.") : null;
  }
  const items = m.accuracy.map((value, i) => ({ label: `@${i + 1}`, value,
    title: `accuracy@${i + 1}: ${pct(value)}` }));
  const chart = barChart(items, { label: `Run ${run.id}: accuracy at 1 to ${items.length}`,
    max: 1, format: (v) => `${Math.round(v * 100)}%`, className: "accuracy-chart",
    barWidth: 30, gap: 12 });
  const fact = (label, value, key) => [h("dt", {}, label), h("dd", { "data-metric": key }, value)];
  const shown = m.reliability.reduce((total, b) => total + b.n, 0);
  const reliability = m.reliability.length ? h("figure", { class: "reliability-figure" },
    reliabilityChart(m.reliability, { label: `Run ${run.id}: reliability of the probabilities` +
      ` shown for ${shown} test sentences` }),
    h("figcaption", {}, "Probability shown against how often those sentences were right (",
      m.rightWhen === "crowd" ? "the held-out clip's own crowd wrote that meaning"
        : "they describe the clip's labelled motion",
      m.eceTopK !== null ? `; ECE ${num(m.eceTopK)})` : ")")) : null;
  return h("div", { class: "run-metrics" },
    h("figure", {}, chart,
      h("figcaption", {}, "Accuracy@k: a reference sentence among the top k")),
    reliability,
    h("dl", { class: "metric-numbers" },
      fact("BLEU-4", num(m.bleu4), "bleu4"),
      fact("ROUGE-L", num(m.rougeL), "rouge_l"),
      fact("Symbol accuracy", pct(m.symbolAccuracy), "symbol_accuracy"),
      m.labelAccuracy !== null ? fact("Label accuracy", pct(m.labelAccuracy), "label_accuracy")
        : null,
      m.ece !== null ? fact("Calibration error, top sentence", num(m.ece), "ece") : null,
      m.eceTopK !== null ? fact("Calibration error, all shown", num(m.eceTopK), "ece_top_k")
        : null,
      m.brier !== null ? fact("Brier score", num(m.brier), "brier") : null,
      m.notSureWrong !== null ? fact("“Not sure” on wrong answers", pct(m.notSureWrong),
        "not_sure_wrong") : null,
      m.notSureRight !== null ? fact("“Not sure” on right answers", pct(m.notSureRight),
        "not_sure_right") : null,
      m.ceiling !== null ? fact("Exact-match ceiling", pct(m.ceiling), "ceiling") : null,
      m.nTest !== null ? fact("Test segments", m.nTest, "n_test") : null,
      m.nSymbols !== null ? fact("Symbols", m.nReused ? `${m.nSymbols} (${m.nReused} reused)`
        : m.nSymbols, "n_symbols") : null,
      m.describeMs !== null ? fact("Describe p50", `${Number(m.describeMs).toFixed(1)} ms`,
        "describe_ms") : null));
}

function timingsBlock(run) {
  const timings = run.timings || {};
  const entries = Object.entries(timings)
    .filter(([stage, v]) => stage !== "total" && typeof v === "number");
  if (!entries.length) return null;
  const sum = entries.reduce((s, [, v]) => s + v, 0);
  const total = typeof timings.total === "number" ? timings.total : sum;
  return h("div", { class: "run-timings" },
    h("h4", {}, `Timings · ${seconds(total)} in all`),
    h("ol", { class: "stage-list" }, entries.map(([stage, s]) =>
      h("li", {}, h("span", { class: "stage" }, stage.replaceAll("_", " ")),
        h("span", { class: "stage-bar", style: `--share:${total ? s / total : 0}` }),
        h("span", { class: "stage-time" }, seconds(s))))));
}

function runItem(run, isLatest) {
  const details = h("details", { class: "run", id: `run-${run.id}`, "data-status": run.status });
  if (openRuns.has(run.id) || (isLatest && !closedRuns.has(run.id))) details.open = true;
  details.addEventListener("toggle", () => {
    if (details.open) {
      openRuns.add(run.id);
      closedRuns.delete(run.id);
    } else {
      openRuns.delete(run.id);
      closedRuns.add(run.id);
    }
  });
  const pairs = run.n_pairs != null ? `${run.n_pairs} pairs` : null;
  const segs = run.n_segments != null ? `${run.n_segments} segments` : null;
  details.append(
    h("summary", {},
      h("strong", {}, `Run #${run.id}`), " ", badge(run.status),
      run.activated === false ? [" ", h("span", { class: "badge kept-inactive" }, "kept inactive")]
        : null,
      h("span", { class: "muted" }, ` ${run.trigger || "manual"} · created ${when(run.created_at)}`),
      duration(run) !== null ? h("span", { class: "muted" }, ` · took ${seconds(duration(run))}`)
        : null),
    h("div", { class: "run-body" },
      h("dl", { class: "run-facts" },
        h("dt", {}, "Trigger"), h("dd", {}, run.trigger || "manual"),
        h("dt", {}, "Created"), h("dd", {}, when(run.created_at)),
        h("dt", {}, "Started"), h("dd", {}, when(run.started_at)),
        h("dt", {}, "Finished"), h("dd", {}, when(run.finished_at)),
        pairs || segs ? [h("dt", {}, "Data"), h("dd", {}, [segs, pairs].filter(Boolean).join(", "))]
          : null,
        !DONE.has(run.status) ? [h("dt", {}, "Progress"),
          h("dd", {}, `${Math.round((run.progress || 0) * 100)} % · ${run.stage || run.status}`)]
          : null),
      run.error ? h("p", { class: "run-error", role: "note" }, h("strong", {}, "Error: "),
        run.error) : null,
      run.activation_reason ? h("p", {
        class: run.activated ? "run-activation muted" : "run-activation run-kept",
        role: "note",
      }, h("strong", {}, run.activated ? "Activated: " : "Not activated: "),
      run.activation_reason) : null,
      timingsBlock(run),
      metricsBlock(run)));
  return details;
}

function trend(runs) {
  const points = runs.filter((r) => r.status === "succeeded")
    .map((r) => ({ x: r.id, y: readMetrics(r.metrics).accuracy[0] }))
    .filter((p) => typeof p.y === "number").sort((a, b) => a.x - b.x);
  const box = $("run-trend");
  box.replaceChildren();
  if (points.length < 2) return;
  box.append(h("figure", {}, lineChart(points, { label: "Accuracy@1 over runs", yMax: 1,
    format: (v) => `${Math.round(v * 100)}%`, xFormat: (x) => `run ${x}` }),
  h("figcaption", {}, "Accuracy@1 of each succeeded run")));
}

async function refreshRuns() {
  try {
    const runs = await api("/training-runs");
    runs.sort((a, b) => b.id - a.id);
    $("runs-error").textContent = "";
    const json = JSON.stringify(runs);
    if (json === shownRuns) return;
    shownRuns = json;
    const list = $("runs");
    list.replaceChildren(...(runs.length ? runs.map((r, i) => runItem(r, i === 0))
      : [h("p", { class: "muted" }, "No training runs yet. Start one above.")]));
    trend(runs);
    const live = runs.find((r) => !DONE.has(r.status));
    if (live && tracking === null) {
      showProgress(live);
      track(live.id);
    }
  } catch (e) {
    $("runs-error").textContent = `Could not load the runs: ${e.message}`;
  }
}

// --- model versions -----------------------------------------------------------------------
async function activate(version, button) {
  button.disabled = true;
  try {
    await api(`/models/${version.id}/activate`, { method: "POST" });
    toast(`Version ${version.id} is now active`);
    await refreshModels();
    document.querySelector(`#model-${version.id} .state`)?.focus();
  } catch (e) {
    $("models-error").textContent = `Could not activate version ${version.id}: ${e.message}`;
    button.disabled = false;
  }
}

function modelRow(version) {
  const m = readMetrics(version.metrics);
  const state = version.is_active
    ? h("span", { class: "badge active state", tabindex: "-1" }, "active")
    : h("button", { type: "button", class: "state activate", "aria-label":
        `Activate version ${version.id}`, onclick: (e) => activate(version, e.currentTarget) },
      "Activate");
  return h("tr", { id: `model-${version.id}`, class: version.is_active ? "active" : "",
    "aria-current": version.is_active ? "true" : null },
  h("td", {}, h("strong", {}, `v${version.id}`)),
  h("td", {}, version.run_id != null ? h("a", { href: `#run-${version.run_id}`,
    onclick: () => { openRuns.add(version.run_id); const d = $(`run-${version.run_id}`);
      if (d) d.open = true; } }, `#${version.run_id}`) : "—"),
  h("td", {}, version.n_symbols ?? "—"),
  h("td", {}, pct(m.accuracy[0])),
  h("td", {}, num(m.bleu4)),
  h("td", {}, when(version.created_at)),
  h("td", {}, state));
}

async function refreshModels() {
  const body = $("models-table").tBodies[0];
  try {
    const versions = await api("/models");
    versions.sort((a, b) => b.id - a.id);
    $("models-error").textContent = "";
    body.replaceChildren(...(versions.length ? versions.map(modelRow)
      : [h("tr", {}, h("td", { colspan: 7, class: "muted" },
        "No model yet: the first successful run makes one."))]));
  } catch (e) {
    $("models-error").textContent = `Could not load the model versions: ${e.message}`;
  }
}

async function refresh() {
  await Promise.all([refreshRuns(), refreshModels()]);
}

$("start-training").addEventListener("click", startTraining);
document.addEventListener("keydown", (e) => {
  const typing = e.target.closest("input, textarea, select, [contenteditable]");
  if (e.key === "t" && !typing && !e.ctrlKey && !e.metaKey && !e.altKey) {
    e.preventDefault();
    startTraining();
  }
});
refresh();
// Runs can also start without this page (auto-training, other researchers): look now and then.
setInterval(() => { if (tracking === null && !document.hidden) refreshRuns(); }, 15000);
