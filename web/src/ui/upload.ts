/**
 * Upload: drag a file onto the page or pick one → token (asked once, kept in sessionStorage) →
 * XHR upload with a progress bar → the ingest job's progress (SSE) → `onDone(datasetId)`.
 * Server errors are shown in the server's words.
 */
import { ApiError, followJob, getToken, readAccess, setToken, uploadFile } from "../api";
import { el } from "../dom";
import { askToken } from "./token";

export interface UploadHooks {
  onDone(datasetId: string): void;
  onCatalogueChanged(): void;
}

export interface Uploader {
  upload(file: File): Promise<void>;
  /** "idle" | "uploading" | "ingesting" | "done" | "failed", for the test hook. */
  state: string;
  error: string | null;
}

export function attachUpload(hooks: UploadHooks): Uploader {
  const box = el<HTMLElement>("upload-state");
  const label = el<HTMLElement>("upload-label");
  const bar = el<HTMLProgressElement>("upload-progress");
  const errorBox = el<HTMLElement>("upload-error");
  const overlay = el<HTMLElement>("drop-overlay");
  const input = el<HTMLInputElement>("file-input");

  const showError = (msg: string) => {
    errorBox.textContent = msg;
    errorBox.hidden = false;
    box.hidden = true;
  };

  const uploader: Uploader = {
    state: "idle",
    error: null,
    async upload(file: File) {
      errorBox.hidden = true;
      uploader.error = null;
      for (let attempt = 0; attempt < 2; attempt++) {
        if (!getToken()) {
          const token = await askToken("upload");
          if (!token) {
            uploader.state = "idle";
            return;
          }
          setToken(token);
        }
        uploader.state = "uploading";
        box.hidden = false;
        label.textContent = `Uploading ${file.name}…`;
        bar.value = 0;
        try {
          const accepted = await uploadFile(file, (sent, total) => {
            bar.value = total > 0 ? sent / total : 0;
            label.textContent = `Uploading ${file.name}: ${Math.round((100 * sent) / Math.max(1, total))} %`;
          });
          uploader.state = "ingesting";
          hooks.onCatalogueChanged();
          label.textContent = `Ingesting ${file.name}…`;
          bar.value = 0;
          const final = await followJob(accepted.jobUrl, (s) => {
            bar.value = s.progress;
            label.textContent = `Ingesting ${file.name}: ${Math.round(100 * s.progress)} %${s.message ? ` — ${s.message}` : ""}`;
          });
          hooks.onCatalogueChanged();
          if (final.state === "done") {
            uploader.state = "done";
            label.textContent = `${file.name} is ready.`;
            bar.value = 1;
            hooks.onDone(accepted.datasetId);
          } else {
            uploader.state = "failed";
            uploader.error = final.error ?? final.message ?? "the ingest failed";
            showError(`${file.name}: ${uploader.error}`);
          }
          return;
        } catch (e) {
          const err = e as ApiError;
          if (err.status === 401 && attempt === 0) {
            setToken(null); // wrong or stale token: ask again once
            readAccess.reset();
            continue;
          }
          uploader.state = "failed";
          uploader.error = err.message;
          showError(`${file.name}: ${err.message}`);
          return;
        }
      }
    },
  };

  input.addEventListener("change", () => {
    const f = input.files?.[0];
    input.value = "";
    if (f) void uploader.upload(f);
  });
  let depth = 0;
  window.addEventListener("dragenter", (e) => {
    if (!e.dataTransfer?.types.includes("Files")) return;
    depth++;
    overlay.hidden = false;
  });
  window.addEventListener("dragleave", () => {
    depth = Math.max(0, depth - 1);
    if (depth === 0) overlay.hidden = true;
  });
  window.addEventListener("dragover", (e) => e.preventDefault());
  window.addEventListener("drop", (e) => {
    e.preventDefault();
    depth = 0;
    overlay.hidden = true;
    const f = e.dataTransfer?.files?.[0];
    if (f) void uploader.upload(f);
  });
  return uploader;
}
