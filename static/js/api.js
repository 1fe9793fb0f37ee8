// Small fetch wrapper: JSON in and out, the session's CSRF token on every unsafe request,
// and one error shape ({detail}) turned into an Error with .status and .detail.
import { apiUrl } from "./url.js";

const csrfToken = () => document.querySelector('meta[name="csrf-token"]')?.content || "";

export class ApiError extends Error {
  constructor(status, detail, problems = null) {
    super(typeof detail === "string" ? detail : JSON.stringify(detail));
    this.status = status;
    this.detail = detail;
    // Some 422s list each problem on its own: show those, never split the message.
    this.problems = Array.isArray(problems) ? problems : null;
  }
}

export async function api(path, { method = "GET", json, form, signal } = {}) {
  const headers = {};
  if (method !== "GET" && method !== "HEAD") headers["X-CSRF-Token"] = csrfToken();
  let body;
  if (json !== undefined) {
    headers["Content-Type"] = "application/json";
    body = JSON.stringify(json);
  } else if (form !== undefined) {
    body = form; // FormData: the browser sets the multipart boundary
  }
  const response = await fetch(apiUrl(path), { method, headers, body, signal,
                                          credentials: "same-origin" });
  const type = response.headers.get("content-type") || "";
  // 204 No Content has no body even when labelled JSON.
  const empty = response.status === 204 || response.headers.get("content-length") === "0";
  const data = empty ? null
    : type.includes("application/json") ? await response.json() : await response.text();
  if (!response.ok) {
    let detail = data && data.detail !== undefined ? data.detail : data;
    if (Array.isArray(detail)) detail = detail.map((d) => d.msg || JSON.stringify(d)).join("; ");
    throw new ApiError(response.status, detail, data && data.problems);
  }
  return data;
}

export function toast(message, ms = 2200) {
  const el = document.getElementById("toast");
  if (!el) return;
  el.textContent = message;
  el.classList.remove("has-action");
  el.classList.add("show");
  clearTimeout(el._timer);
  el._timer = setTimeout(() => el.classList.remove("show"), ms);
}

// A toast with one button (e.g. "Undo"), shown long enough to reach it; the button runs
// ``action`` once and hides the toast.
export function toastAction(message, label, action, ms = 8000) {
  const el = document.getElementById("toast");
  if (!el) return;
  const button = document.createElement("button");
  button.type = "button";
  button.className = "toast-action";
  button.textContent = label;
  button.addEventListener("click", () => {
    el.classList.remove("show", "has-action");
    action();
  }, { once: true });
  el.replaceChildren(document.createTextNode(`${message} `), button);
  el.classList.add("show", "has-action");
  clearTimeout(el._timer);
  el._timer = setTimeout(() => el.classList.remove("show", "has-action"), ms);
}

// Create an element: h("li", {class: "x", onclick: fn}, "text", child)
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (key.startsWith("on") && typeof value === "function") el.addEventListener(key.slice(2), value);
    else if (key === "class") el.className = value;
    // Through the CSSOM: a style *attribute* would be inline style, which the CSP refuses.
    else if (key === "style") el.style.cssText = value;
    else if (value !== undefined && value !== null && value !== false) el.setAttribute(key, value);
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return el;
}

// Ask before a change that is hard to take back; resolves true when confirmed. A modal
// <dialog>, not window.confirm, so it is styled, labelled and works in every browser test.
export function confirmAction(message, confirmLabel = "Confirm", { danger = false } = {}) {
  return new Promise((resolve) => {
    const dialog = h("dialog", { class: "confirm-dialog", "aria-label": "Confirm" },
      h("p", { class: "confirm-text" }, message));
    const yes = h("button", { type: "button", class: danger ? "danger confirm-yes" : "primary confirm-yes" },
      confirmLabel);
    const no = h("button", { type: "button", class: "confirm-no" }, "Cancel");
    dialog.append(h("div", { class: "confirm-actions" }, no, yes));
    let answer = false;
    yes.addEventListener("click", () => { answer = true; dialog.close(); });
    no.addEventListener("click", () => dialog.close());
    dialog.addEventListener("close", () => { dialog.remove(); resolve(answer); });
    document.body.append(dialog);
    dialog.showModal();
    no.focus(); // the safe choice has the focus: Enter alone does not confirm
  });
}
