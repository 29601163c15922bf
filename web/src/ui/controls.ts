/**
 * Pointer and keyboard controls on the canvas: orbit (left drag / one finger), pan (right or
 * middle drag, shift-drag, two fingers), zoom (wheel, +/−; pinch, about the fingers), arrows orbit, shift+arrows pan,
 * Ctrl- or Alt-drag places the point light.
 * Each gesture maps to a pure camera function; `apply` receives the new view.
 */
import { orbit, pan, zoom, type ViewState } from "../camera";

export interface ControlTarget {
  view(): ViewState | null;
  apply(v: ViewState): void;
  /** The cursor moved over the canvas (CSS pixels) or left it (null). */
  hover(x: number, y: number): void;
  leave(): void;
  maxDistance(): number;
  /** Ctrl/Alt-drag: put the point light above the terrain under (x, y) CSS pixels. */
  placeLight(x: number, y: number): void;
  /** Where the target (the orbit centre) is drawn: CSS pixels from the canvas's top left. */
  targetPixel(): [number, number];
}

export function attachControls(canvas: HTMLCanvasElement, t: ControlTarget): void {
  const pointers = new Map<number, { x: number; y: number; button: number; shift: boolean; light: boolean }>();
  let pinch: { d: number; cx: number; cy: number } | null = null;
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  canvas.addEventListener("pointerdown", (e) => {
    canvas.setPointerCapture(e.pointerId);
    const light = e.button === 0 && (e.ctrlKey || e.altKey);
    pointers.set(e.pointerId, { x: e.clientX, y: e.clientY, button: e.button, shift: e.shiftKey, light });
    canvas.focus();
    if (light) {
      const rect = canvas.getBoundingClientRect();
      t.placeLight(e.clientX - rect.left, e.clientY - rect.top);
    }
    if (pointers.size === 2) pinch = pinchOf(pointers);
  });
  const end = (e: PointerEvent) => {
    pointers.delete(e.pointerId);
    if (pointers.size < 2) pinch = null;
  };
  canvas.addEventListener("pointerup", end);
  canvas.addEventListener("pointercancel", end);
  canvas.addEventListener("pointerleave", () => t.leave());
  canvas.addEventListener("pointermove", (e) => {
    const rect = canvas.getBoundingClientRect();
    t.hover(e.clientX - rect.left, e.clientY - rect.top);
    const p = pointers.get(e.pointerId);
    const v = t.view();
    if (!p || !v) return;
    const dx = e.clientX - p.x;
    const dy = e.clientY - p.y;
    p.x = e.clientX;
    p.y = e.clientY;
    if (pointers.size === 2 && pinch) {
      // zoom about the fingers' midpoint and let it carry the ground with it: the point under the
      // old midpoint (o0 pixels from where the target is drawn) sits at o0 / f after the zoom by
      // f and is dragged to the new midpoint o1. Each finger's move is one such step, so a pinch
      // whose midpoint ends where it began leaves that point where it was.
      const now = pinchOf(pointers);
      const zoomed = zoom(v, pinch.d / Math.max(1, now.d), t.maxDistance());
      const f = zoomed.distance / v.distance;
      const [tx, ty] = t.targetPixel();
      const ox = rect.left + tx;
      const oy = rect.top + ty;
      const next = pan(zoomed, now.cx - ox - (pinch.cx - ox) / f, now.cy - oy - (pinch.cy - oy) / f, rect.height);
      pinch = now;
      t.apply(next);
    } else if (pointers.size === 1 && p.light) {
      t.placeLight(e.clientX - rect.left, e.clientY - rect.top);
    } else if (pointers.size === 1) {
      const panning = p.button === 2 || p.button === 1 || p.shift;
      t.apply(panning ? pan(v, dx, dy, rect.height) : orbit(v, dx, dy));
    }
  });
  canvas.addEventListener(
    "wheel",
    (e) => {
      e.preventDefault();
      const v = t.view();
      if (!v) return;
      const lines = e.deltaMode === 1 ? 16 : e.deltaMode === 2 ? 400 : 1;
      t.apply(zoom(v, Math.exp((e.deltaY * lines) / 500), t.maxDistance()));
    },
    { passive: false },
  );
  canvas.addEventListener("keydown", (e) => {
    const v = t.view();
    if (!v) return;
    const rect = canvas.getBoundingClientRect();
    const step = 20;
    let next: ViewState | null = null;
    switch (e.key) {
      case "ArrowLeft":
        next = e.shiftKey ? pan(v, step, 0, rect.height) : orbit(v, -step, 0);
        break;
      case "ArrowRight":
        next = e.shiftKey ? pan(v, -step, 0, rect.height) : orbit(v, step, 0);
        break;
      case "ArrowUp":
        next = e.shiftKey ? pan(v, 0, step, rect.height) : orbit(v, 0, step);
        break;
      case "ArrowDown":
        next = e.shiftKey ? pan(v, 0, -step, rect.height) : orbit(v, 0, -step);
        break;
      case "+":
      case "=":
        next = zoom(v, 1 / 1.2, t.maxDistance());
        break;
      case "-":
      case "_":
        next = zoom(v, 1.2, t.maxDistance());
        break;
    }
    if (next) {
      e.preventDefault();
      t.apply(next);
    }
  });
}

function pinchOf(pointers: Map<number, { x: number; y: number }>): { d: number; cx: number; cy: number } {
  const [a, b] = [...pointers.values()];
  return { d: Math.hypot(a.x - b.x, a.y - b.y), cx: (a.x + b.x) / 2, cy: (a.y + b.y) / 2 };
}
