// Clips page, "Import annotations": a dry run of the chosen file first (what would be matched,
// made, added and refused), then the import itself, all or nothing (POST /api/v1/import).
import { ApiError, api, h, toast } from "./api.js";

const form = document.getElementById("import-form");
const fileInput = document.getElementById("import-file");
const formatSelect = document.getElementById("import-format");
const namespaceInput = document.getElementById("import-namespace");
const keepStatus = document.getElementById("import-keep-status");
const checkButton = document.getElementById("import-check");
const commitButton = document.getElementById("import-commit");
const errorEl = document.getElementById("import-error");
const result = document.getElementById("import-result");
const verdict = document.getElementById("import-verdict");
const countsEl = document.getElementById("import-counts");
const refusedBox = document.getElementById("import-refused-box");
const refusedSummary = document.getElementById("import-refused-summary");
const refusedList = document.getElementById("import-refused");

let checked = null; // the choice the last dry run was for: importing needs that very choice

const choice = () => [fileInput.files[0], formatSelect.value, namespaceInput.value.trim(),
  keepStatus.checked];
const sameChoice = (a, b) => a && b && a.every((v, i) => v === b[i]);

function body(commit) {
  const [file, format, namespace, keep] = choice();
  const data = new FormData();
  data.append("file", file, file.name);
  data.append("format", format);
  if (namespace) data.append("namespace", namespace);
  if (keep) data.append("keep_status", "true");
  data.append("commit", commit ? "true" : "false");
  return data;
}

function show(summary) {
  const n = (count, one, many) => `${count} ${count === 1 ? one : many}`;
  verdict.replaceChildren(summary.committed
    ? h("strong", {}, `Imported ${summary.filename}.`)
    : h("strong", {}, `Dry run of ${summary.filename}: nothing written yet.`),
  summary.committed
    ? h("span", {}, " ", h("a", { href: window.location.pathname }, "Show the clips"))
    : " Import writes exactly this, in one transaction.");
  const rows = [
    ["Clips matched", summary.clips_matched.length, summary.clips_matched],
    ["Clips made from the archive's BVH files", summary.clips_created.length,
      summary.clips_created],
    ["Clips not found", summary.clips_unmatched.length, summary.clips_unmatched],
    ["Sentences new", summary.n_sentences],
    ["Sentences already here", summary.n_sentences_present],
    ["Segments new", summary.n_segments],
    ["Segments already here", summary.n_segments_present],
    ["Annotators new", summary.annotators.length, summary.annotators],
    ["Rows refused", summary.n_refused],
  ];
  countsEl.replaceChildren(...rows.flatMap(([label, count, names]) => [
    h("dt", {}, label),
    h("dd", { "data-count": label }, String(count),
      names && names.length ? h("span", { class: "muted" },
        ` · ${names.slice(0, 8).join(", ")}${names.length > 8 ? ", …" : ""}`) : null),
  ]));
  refusedBox.hidden = summary.n_refused === 0;
  refusedSummary.textContent = `${n(summary.n_refused, "row", "rows")} refused`
    + (summary.refused.length < summary.n_refused ? ` (the first ${summary.refused.length})` : "");
  refusedList.replaceChildren(...summary.refused.map((r) =>
    h("li", {}, h("code", {}, r.where), `: ${r.reason}`)));
  result.hidden = false;
}

async function send(commit) {
  errorEl.textContent = "";
  if (!fileInput.files.length) {
    errorEl.textContent = "Choose a file to import first.";
    fileInput.focus();
    return;
  }
  checkButton.disabled = commitButton.disabled = true;
  const label = commit ? commitButton.textContent : checkButton.textContent;
  (commit ? commitButton : checkButton).textContent = commit ? "Importing…" : "Checking…";
  try {
    const summary = await api("/import", { method: "POST", form: body(commit) });
    show(summary);
    if (commit) {
      checked = null;
      toast(`Imported ${summary.n_sentences} sentences and ${summary.n_segments} segments`);
    } else {
      checked = choice();
    }
  } catch (e) {
    errorEl.textContent = e instanceof ApiError ? e.message : `Import failed: ${e}`;
  } finally {
    (commit ? commitButton : checkButton).textContent = label;
    checkButton.disabled = false;
    commitButton.disabled = !sameChoice(checked, choice());
  }
}

form.addEventListener("submit", (event) => {
  event.preventDefault();
  send(false);
});
commitButton.addEventListener("click", () => send(true));
// A changed choice needs its own dry run before it can be imported.
for (const input of [fileInput, formatSelect, namespaceInput, keepStatus]) {
  input.addEventListener("input", () => {
    commitButton.disabled = !sameChoice(checked, choice());
  });
  input.addEventListener("change", () => {
    commitButton.disabled = !sameChoice(checked, choice());
  });
}
