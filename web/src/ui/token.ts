/**
 * The token dialog (index.html `#token-dialog`): asked once and kept in sessionStorage by the
 * caller. Uploads ask for it (writes need it); a `--private` server's catalogue asks for it too
 * (reads need it there), each with its own reason in the dialog.
 */
import { el } from "../dom";

/** Why the dialog asks, shown above the input. */
export const TOKEN_REASONS = {
  upload: "Uploading needs the server's write token",
  read: "This server is private: reading its datasets needs the server's token",
} as const;

/** Ask for the token in the page's dialog; null when the user cancels. */
export function askToken(reason: keyof typeof TOKEN_REASONS, okLabel = reason === "upload" ? "Upload" : "Open"): Promise<string | null> {
  const dialog = el<HTMLDialogElement>("token-dialog");
  const form = el<HTMLFormElement>("token-form");
  const input = el<HTMLInputElement>("token-input");
  const cancel = el<HTMLButtonElement>("token-cancel");
  el<HTMLElement>("token-reason").textContent = TOKEN_REASONS[reason];
  el<HTMLButtonElement>("token-ok").textContent = okLabel;
  dialog.dataset.reason = reason;
  return new Promise((resolve) => {
    const finish = (value: string | null) => {
      form.removeEventListener("submit", onSubmit);
      cancel.removeEventListener("click", onCancel);
      dialog.removeEventListener("cancel", onCancel);
      if (dialog.open) dialog.close();
      resolve(value);
    };
    const onSubmit = (e: Event) => {
      e.preventDefault();
      finish(input.value.trim() || null);
    };
    const onCancel = (e: Event) => {
      e.preventDefault();
      finish(null);
    };
    form.addEventListener("submit", onSubmit);
    cancel.addEventListener("click", onCancel);
    dialog.addEventListener("cancel", onCancel);
    input.value = "";
    dialog.showModal();
    input.focus();
  });
}
