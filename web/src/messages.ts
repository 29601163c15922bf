/**
 * The message box over the canvas (index.html `#message`): what went wrong, in words, with a
 * Retry button where retrying can help. A fatal message (the GPU is gone) stays up.
 */
import { el } from "./dom";

let fatal = false;

/** Show `text`; `retry`: a Retry button that hides the box and calls it. */
export function showMessage(text: string, retry?: () => void): void {
  const box = el<HTMLElement>("message");
  box.replaceChildren(document.createTextNode(text));
  if (retry) {
    const b = Object.assign(document.createElement("button"), { type: "button", textContent: "Retry" });
    b.addEventListener("click", () => {
      box.hidden = true;
      retry();
    });
    box.append(document.createElement("br"), b);
  }
  box.hidden = false;
}

/** Show `text` and keep it up: `clearMessage` no longer hides the box. */
export function showFatal(text: string, retry?: () => void): void {
  fatal = true;
  showMessage(text, retry);
}

/** Hide the box, unless a fatal message is up. */
export function clearMessage(): void {
  if (!fatal) el<HTMLElement>("message").hidden = true;
}
