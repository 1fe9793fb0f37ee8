// Every page: "?" opens (and closes) the overlay listing the page's keyboard shortcuts, which
// the template lists in base.html's help dialog. While it is open, keys go to the dialog only,
// so a page's own shortcuts (Space plays, Delete removes...) do not act behind it.
const dialog = document.getElementById("help-overlay");
const opener = document.getElementById("help-open");

export const isTyping = (el) => Boolean(el && el instanceof HTMLElement && (el.isContentEditable ||
  el.tagName === "TEXTAREA" || el.tagName === "SELECT" ||
  (el.tagName === "INPUT" && !["checkbox", "radio", "button", "submit", "range", "file"]
    .includes(el.type))));

let returnTo = null; // where the keyboard was when the overlay opened
let beforePress = null; // where it was before a press on the "?" button moved it there

function toggle() {
  if (!dialog) return;
  if (dialog.open) dialog.close();
  else {
    returnTo = document.activeElement === opener ? beforePress : document.activeElement;
    dialog.showModal();
  }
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

opener?.addEventListener("pointerdown", () => { beforePress = document.activeElement; });
opener?.addEventListener("click", toggle);
// Closed, the keyboard goes back where it was, so the page's keys work again; never to the "?"
// button itself, where Space (the annotate page's play key) would open the overlay again. After
// the browser's own focus restoration, which would put it on the button.
dialog?.addEventListener("close", () => {
  const back = returnTo;
  returnTo = null;
  setTimeout(() => {
    if (back instanceof HTMLElement && back !== opener && back !== document.body &&
        back.isConnected) {
      back.focus({ preventScroll: true });
    } else if (document.activeElement === opener) {
      opener.blur();
    }
  }, 0);
});
