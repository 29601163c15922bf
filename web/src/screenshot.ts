/**
 * Screenshots: a PNG of the view, the canvas as it is or rendered off screen at a chosen size,
 * and its download.
 */
import type { DrawParams, Renderer } from "./gl/renderer";

/**
 * A PNG of the view drawn with `p`: the canvas as it is (`refresh` first redraws it if stale), or
 * rendered at `width`×`height` pixels; one side given: the other from the canvas's aspect.
 */
export function screenshotBlob(
  renderer: Renderer,
  p: DrawParams,
  canvas: HTMLCanvasElement,
  refresh: () => void,
  width?: number,
  height?: number,
  /** Draws `p` off screen at w×h, RGBA rows top-down (the app's: its anti-aliasing samples); default one sample. */
  offscreen: (w: number, h: number) => Uint8Array = (w, h) => renderer.renderOffscreen(p, w, h),
): Promise<Blob | null> {
  let source: HTMLCanvasElement = canvas;
  if (width && !height) height = Math.max(1, Math.round((width * canvas.height) / canvas.width));
  if (height && !width) width = Math.max(1, Math.round((height * canvas.width) / canvas.height));
  if (width && height && (width !== canvas.width || height !== canvas.height)) {
    const px = offscreen(width, height);
    source = document.createElement("canvas");
    source.width = width;
    source.height = height;
    source.getContext("2d")!.putImageData(new ImageData(new Uint8ClampedArray(px.buffer as ArrayBuffer), width, height), 0, 0);
  } else {
    refresh(); // the canvas keeps its last frame (preserveDrawingBuffer)
  }
  return new Promise((resolve) => source.toBlob(resolve, "image/png"));
}

/** Save `blob` as a download named after `name` (characters a file name cannot carry become _). */
export function downloadPng(blob: Blob, name: string): void {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = `${name.replace(/[^\w.-]+/g, "_")}.png`;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 10000);
}
