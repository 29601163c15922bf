/**
 * Click-to-measure on the canvas and the elevation profile of the line: a small box at the stage's
 * lower left (clear of the settings panel's column) with a "measure" toggle. While it is on, a
 * click (a press and release without a drag) adds the ground point under the cursor to the line;
 * the box shows the line's geodesic length
 * (measure.ts, GeographicLib) and a canvas plot of the terrain along it, with min, max, ascent and
 * descent. Drags still orbit and pan (ui/controls.ts); Escape or "clear" empties the line.
 *
 * The app gives it three things (MeasureHooks): the ground under a CSS pixel (its CPU pick), the
 * ground's height at a point (metres; the streamed cut's or the texture's heights), and, to mark
 * the line's points on the canvas, the CSS pixel of a ground point.
 */
import { vec4, type mat4 } from "gl-matrix";
import { heightScale, type TexelFrame } from "../frames";
import { elevationProfile, formatDistance, plotLines, polylineLength, type LonLat, type Profile } from "../measure";

/** Samples along the line in the profile. */
export const PROFILE_SAMPLES = 256;
/** A press and release further apart than this (CSS px) is a drag, not a click. */
const CLICK_SLOP_PX = 4;

export interface MeasureHooks {
  /** The ground under CSS pixel (x, y) of the canvas, or null. */
  pick(x: number, y: number): { lon: number; lat: number; elevation: number } | null;
  /** The ground's height (metres) at (lon°, lat°), or null where there is none. */
  heightAt(lon: number, lat: number): number | null;
  /** The CSS pixel of a ground point on the canvas, or null when it is not in view. */
  toScreen?(lon: number, lat: number, height: number): [number, number] | null;
}

export interface MeasureTool {
  /** The line's points (degrees) and its profile, for tests and the page. */
  points(): readonly LonLat[];
  profile(): Profile | null;
  /** Add a ground point (the click handler's path, also for tests). */
  add(p: LonLat): void;
  clear(): void;
  /** Re-place the point markers after the view moved (call after each frame). */
  redraw(): void;
}

export function attachMeasure(canvas: HTMLCanvasElement, stage: HTMLElement, hooks: MeasureHooks): MeasureTool {
  const pts: LonLat[] = [];
  let profile: Profile | null = null;
  let on = false;

  const box = document.createElement("div");
  box.className = "hud measure";
  Object.assign(box.style, { left: "10px", bottom: "80px", whiteSpace: "normal", maxWidth: "320px", pointerEvents: "auto" });
  const head = document.createElement("div");
  const toggle = document.createElement("button");
  toggle.type = "button";
  toggle.textContent = "measure";
  toggle.title = "click points on the terrain to measure along the ground";
  const clearBtn = document.createElement("button");
  clearBtn.type = "button";
  clearBtn.textContent = "clear";
  const text = document.createElement("span");
  text.className = "measure-text";
  head.append(toggle, " ", clearBtn, " ", text);
  const plot = document.createElement("canvas");
  plot.className = "measure-plot";
  plot.width = 300;
  plot.height = 110;
  Object.assign(plot.style, { display: "none", width: "300px", height: "110px", marginTop: "4px" });
  const stats = document.createElement("div");
  stats.className = "measure-stats";
  box.append(head, plot, stats);
  stage.appendChild(box);
  const markers = document.createElement("div");
  Object.assign(markers.style, { position: "absolute", inset: "0", pointerEvents: "none" });
  stage.appendChild(markers);

  toggle.addEventListener("click", () => {
    on = !on;
    toggle.textContent = on ? "measuring (click the terrain)" : "measure";
    canvas.style.cursor = on ? "crosshair" : "";
  });
  clearBtn.addEventListener("click", () => clear());
  canvas.addEventListener("keydown", (e) => {
    if (on && e.key === "Escape") clear();
  });

  let down: { x: number; y: number; id: number } | null = null;
  canvas.addEventListener("pointerdown", (e) => {
    if (on && e.button === 0 && !e.ctrlKey && !e.altKey && !e.shiftKey) down = { x: e.clientX, y: e.clientY, id: e.pointerId };
  });
  canvas.addEventListener("pointerup", (e) => {
    const d = down;
    down = null;
    if (!on || !d || d.id !== e.pointerId || Math.hypot(e.clientX - d.x, e.clientY - d.y) > CLICK_SLOP_PX) return;
    const r = canvas.getBoundingClientRect();
    const g = hooks.pick(e.clientX - r.left, e.clientY - r.top);
    if (g) add({ lon: g.lon, lat: g.lat });
    else text.textContent = "no terrain there";
  });

  function add(p: LonLat): void {
    pts.push(p);
    update();
  }

  function clear(): void {
    pts.length = 0;
    update();
  }

  function update(): void {
    profile = pts.length >= 2 ? elevationProfile(pts, PROFILE_SAMPLES, hooks.heightAt) : null;
    const len = polylineLength(pts).total;
    text.textContent = pts.length === 0 ? "" : `${pts.length} point${pts.length > 1 ? "s" : ""} · ${formatDistance(len)}`;
    plot.style.display = profile ? "block" : "none";
    stats.textContent = profile ? profileText(profile) : "";
    if (profile) drawPlot(plot, profile);
    redraw();
  }

  function redraw(): void {
    markers.replaceChildren();
    if (!hooks.toScreen) return;
    for (const [i, p] of pts.entries()) {
      const h = hooks.heightAt(p.lon, p.lat);
      const xy = h === null ? null : hooks.toScreen(p.lon, p.lat, h);
      if (!xy) continue;
      const m = document.createElement("div");
      m.textContent = String(i + 1);
      Object.assign(m.style, {
        position: "absolute", left: `${xy[0] - 7}px`, top: `${xy[1] - 7}px`, width: "14px", height: "14px",
        borderRadius: "7px", background: "#c2185b", color: "#fff", font: "10px/14px system-ui", textAlign: "center",
      });
      markers.appendChild(m);
    }
  }

  return { points: () => pts, profile: () => profile, add, clear, redraw };
}

/** The profile's numbers as one line (metres). */
export function profileText(p: Profile): string {
  if (p.min === null || p.max === null) return `${formatDistance(p.length)} along the ground · no terrain under the line`;
  return `min ${p.min.toFixed(1)} m · max ${p.max.toFixed(1)} m · ascent ${p.ascent.toFixed(1)} m · descent ${p.descent.toFixed(1)} m`;
}

function drawPlot(c: HTMLCanvasElement, p: Profile): void {
  const ctx = c.getContext("2d");
  if (!ctx) return;
  const w = c.width;
  const h = c.height;
  ctx.clearRect(0, 0, w, h);
  const pl = plotLines(p, w, h, 6);
  if (!pl) return;
  ctx.fillStyle = "rgba(58, 120, 194, 0.15)";
  ctx.strokeStyle = "#3a78c2";
  ctx.lineWidth = 1.5;
  for (const line of pl.lines) {
    ctx.beginPath();
    line.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
    ctx.stroke();
    ctx.lineTo(line[line.length - 1][0], h - 6);
    ctx.lineTo(line[0][0], h - 6);
    ctx.closePath();
    ctx.fill();
  }
  ctx.fillStyle = "#1d232a";
  ctx.font = "10px system-ui";
  ctx.fillText(`${p.max!.toFixed(0)} m`, 8, 14);
  ctx.fillText(`${p.min!.toFixed(0)} m`, 8, h - 10);
  const label = formatDistance(p.length);
  ctx.fillText(label, w - 8 - ctx.measureText(label).width, h - 10);
}

/** CSS pixel of heightfield point `p` (texels) under view-projection `vp`; null behind the eye or off the canvas. */
export function projectToCss(vp: mat4, css: [number, number], p: ArrayLike<number>): [number, number] | null {
  const q = vec4.transformMat4(vec4.create(), [p[0], p[1], p[2], 1], vp);
  if (!(q[3] > 0)) return null;
  const x = ((q[0] / q[3] + 1) / 2) * css[0];
  const y = ((1 - q[1] / q[3]) / 2) * css[1];
  return x >= 0 && y >= 0 && x <= css[0] && y <= css[1] ? [x, y] : null;
}
