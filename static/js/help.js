// Every page: "?" opens (and closes) the overlay listing the page's keyboard shortcuts, which
// the template lists in base.html's help dialog. While it is open, keys go to the dialog only,
// so a page's own shortcuts (Space plays, Delete removes...) do not act behind it.
const dialog = document.getElementById("help-overlay");
const opener = document.getElementById("help-open");

export const isTyping = (el) => Boolean(el && el instanceof HTMLElement && (el.isContentEditable ||
  el.tagName === "TEXTAREA" || el.tagName === "SELECT" ||
  (el.tagName === "INPUT" && !["checkbox", "radio", "button", "submit", "range", "file"]
    .includes(el.type))));

function toggle() {
  if (!dialog) return;
  if (dialog.open) dialog.close();
  else dialog.showModal();
}

window.addEventListener("keydown", (event) => {
  if (!dialog) return;
  if (dialog.open) {
    if (event.key === "?") {
      event.preventDefault();
      dialog.close();
    }
    // Keep the page's handlers (on document) out of it; the dialog's own keys still work.
    if (event.key !== "Tab") event.stopPropagation();
    return;
  }
  if (event.key !== "?" || event.ctrlKey || event.metaKey || event.altKey || event.isComposing) {
    return;
  }
  if (isTyping(event.target)) return; // a "?" typed into a sentence is just text
  event.preventDefault();
  event.stopPropagation();
  toggle();
}, true);

opener?.addEventListener("click", toggle);
dialog?.addEventListener("close", () => opener?.focus({ preventScroll: true }));
