/**
 * The split view's controls: a "split view" checkbox in the settings panel and, while it is on, a
 * vertical divider over the canvas (an HTML element; the renderer draws classic left of it and
 * the exact mode right, split.ts) with a label on each side. The divider is a slider: drag its
 * handle (pointer events on the handle only, so drags on the canvas still orbit), or focus it and
 * use the arrow keys (1 %, with Shift 10 %), Home and End. Its place is `Settings.split` (a
 * fraction of the canvas width), which the URL hash keeps as `sv=`.
 */
import type GUI from "lil-gui";
import type { Settings } from "../settings";
import { clampSplit, SPLIT_DEFAULT, splitFromPointer, splitLabels } from "../split";

export interface SplitView {
  /** Re-place the divider and its labels (call after each frame and after settings changed elsewhere). */
  redraw(): void;
  /** The divider element (tests drag its handle). */
  readonly element: HTMLElement;
}

export function attachSplitView(gui: GUI, stage: HTMLElement, canvas: HTMLCanvasElement, settings: Settings, onChange: (key: "split") => void): SplitView {
  let last = settings.split ?? SPLIT_DEFAULT; // where the divider comes back when turned on again
  const set = (f: number | null) => {
    settings.split = f === null ? null : clampSplit(f);
    if (settings.split !== null) last = settings.split;
    redraw();
    onChange("split");
  };
  // the checkbox reads and writes Settings.split through this proxy (the panel's refresh re-reads it)
  const proxy = {
    get on() {
      return settings.split !== null;
    },
    set on(v: boolean) {
      if (v !== (settings.split !== null)) set(v ? last : null);
    },
  };
  gui.add(proxy, "on").name("split view: classic | exact");

  const root = document.createElement("div");
  root.className = "split-divider";
  root.hidden = true;
  const line = document.createElement("div");
  line.className = "split-line";
  const handle = document.createElement("div");
  handle.className = "split-handle";
  handle.tabIndex = 0;
  handle.setAttribute("role", "slider");
  handle.setAttribute("aria-label", "split view divider: classic left, exact right");
  handle.setAttribute("aria-valuemin", "0");
  handle.setAttribute("aria-valuemax", "100");
  const left = document.createElement("span");
  left.className = "split-label split-label-left";
  const right = document.createElement("span");
  right.className = "split-label split-label-right";
  root.append(line, handle, left, right);
  // right after the canvas: the toolbar, the HUDs and the panel stay drawn over the labels
  stage.insertBefore(root, canvas.nextSibling);

  let dragging: number | null = null;
  const follow = (e: PointerEvent) => {
    const r = canvas.getBoundingClientRect();
    set(splitFromPointer(e.clientX, r.left, r.width));
  };
  handle.addEventListener("pointerdown", (e) => {
    if (e.button !== 0) return;
    e.preventDefault();
    dragging = e.pointerId;
    handle.setPointerCapture(e.pointerId);
    handle.focus();
  });
  handle.addEventListener("pointermove", (e) => {
    if (dragging === e.pointerId) follow(e);
  });
  const end = (e: PointerEvent) => {
    if (dragging !== e.pointerId) return;
    follow(e);
    dragging = null;
  };
  handle.addEventListener("pointerup", end);
  handle.addEventListener("pointercancel", (e) => {
    if (dragging === e.pointerId) dragging = null;
  });
  handle.addEventListener("keydown", (e) => {
    const f = settings.split;
    if (f === null) return;
    const step = e.shiftKey ? 0.1 : 0.01;
    const to = { ArrowLeft: f - step, ArrowRight: f + step, Home: 0, End: 1 }[e.key];
    if (to === undefined) return;
    e.preventDefault();
    set(to);
  });

  function redraw(): void {
    const f = settings.split;
    root.hidden = f === null;
    if (f === null) return;
    last = f;
    // the canvas's box inside the stage (CSS px): the divider sits at the fraction of its width
    const x = canvas.offsetLeft + f * canvas.clientWidth;
    Object.assign(root.style, { left: `${x}px`, top: `${canvas.offsetTop}px`, height: `${canvas.clientHeight}px` });
    const labels = splitLabels(settings.mode);
    left.textContent = labels.left;
    right.textContent = labels.right;
    handle.setAttribute("aria-valuenow", String(Math.round(f * 100)));
    handle.setAttribute("aria-valuetext", `${Math.round(f * 100)} %: ${labels.left} left, ${labels.right} right`);
  }
  redraw();
  return { redraw, element: root };
}
