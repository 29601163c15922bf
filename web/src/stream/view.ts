/**
 * What residency needs of a camera, and the screen-space error metric.
 *
 * Error metric (perspective): a texel of size t frame units whose nearest point to the eye is at
 * Euclidean distance d spans at most  t · f / d  pixels, f = canvasHeight / (2 · tan(fovy / 2))
 * (pixels per radian at the picture's centre). d is taken to the closest point of the node's
 * height-bounded box, so every point a ray can meet inside the node is at least that far: the
 * metric bounds the texel's angular size wherever a ray meets the node. (Off the axis the
 * projection stretches a radian by up to sec²θ: `strict` streamCamera folds the picture
 * corner's sec²θ into f, a bound everywhere on the screen, at some 3× the pages for 45° fovy.)
 * Orthographic: every texel spans t · canvasHeight / (2 · halfHeight) pixels, at any distance.
 */
import { eyeOf, orthoHalfHeight, viewProjection, type Projection, type SceneBox, type ScreenShift, type ViewState } from "../camera";
import type { Rect } from "./quadtree";

export interface StreamCamera {
  /** Eye position, streaming frame (perspective; ignored for distance in orthographic). */
  eye: [number, number, number];
  /** Column-major 4×4 (gl-matrix): streaming frame → clip space. */
  viewProj: ArrayLike<number>;
  projection: Projection;
  /** Perspective: pixels per radian (f above); orthographic: pixels per frame unit. */
  pixelScale: number;
  /** The drawing buffer, pixels. */
  width: number;
  height: number;
}

/** A node's box in the frame: its rectangle and a height range that bounds it (frame units). */
export interface Box3 extends Rect {
  z0: number;
  z1: number;
}

/**
 * The residency camera of a viewer view on a `width` × `height` pixel canvas; `box` is the
 * scene box in the streaming frame (sets the far plane as camera.ts does). strict: fold the
 * corner's off-axis stretch sec²θ into pixelScale (see the module comment).
 */
export function streamCamera(
  v: ViewState,
  width: number,
  height: number,
  box: SceneBox,
  shift: ScreenShift = [0, 0],
  strict = false,
): StreamCamera {
  if (!(width > 0 && height > 0)) throw new Error(`canvas must be positive pixels, got ${width} x ${height}`);
  const aspect = width / height;
  const size = Math.hypot(box.width, box.height, box.zmax - box.zmin);
  const vp = viewProjection(v, aspect, size, shift);
  const e = eyeOf(v);
  let pixelScale: number;
  if (v.projection === "orthographic") pixelScale = height / (2 * orthoHalfHeight(v));
  else {
    const tanHalf = Math.tan((v.fovy * Math.PI) / 360);
    pixelScale = height / (2 * tanHalf);
    if (strict) {
      // the farthest corner from the axis, shift included: tan²θ = (tanX² + tanY²)
      const tx = tanHalf * aspect * (1 + Math.abs(shift[0]));
      const ty = tanHalf * (1 + Math.abs(shift[1]));
      pixelScale *= 1 + tx * tx + ty * ty;
    }
  }
  return { eye: [e[0], e[1], e[2]], viewProj: vp as ArrayLike<number>, projection: v.projection, pixelScale, width, height };
}

/** The projected size in pixels of a texel of `texel` frame units at distance `distance`. */
export function projectedTexelPx(cam: StreamCamera, texel: number, distance: number): number {
  if (cam.projection === "orthographic") return texel * cam.pixelScale;
  return distance > 0 ? (texel * cam.pixelScale) / distance : Infinity;
}

/** Euclidean distance from `p` to the nearest point of the box (0 inside). */
export function closestDistance(p: readonly number[], b: Box3): number {
  const dx = Math.max(b.x0 - p[0], 0, p[0] - b.x1);
  const dy = Math.max(b.y0 - p[1], 0, p[1] - b.y1);
  const dz = Math.max(b.z0 - p[2], 0, p[2] - b.z1);
  return Math.hypot(dx, dy, dz);
}

/**
 * The eight corners of the box in clip space, into `out` (32 numbers: x, y, z, w per corner).
 * Clip coordinates are linear in each frame axis, so each corner is the sum of three column
 * terms and the translation: no allocation (residency calls this for every node it visits).
 */
export function clipCorners(vp: ArrayLike<number>, b: Box3, out: Float64Array = new Float64Array(32)): Float64Array {
  let k = 0;
  for (let ix = 0; ix < 2; ix++) {
    const x = ix ? b.x1 : b.x0;
    for (let iy = 0; iy < 2; iy++) {
      const y = iy ? b.y1 : b.y0;
      for (let iz = 0; iz < 2; iz++) {
        const z = iz ? b.z1 : b.z0;
        for (let r = 0; r < 4; r++) out[k + r] = vp[r] * x + vp[4 + r] * y + vp[8 + r] * z + vp[12 + r];
        k += 4;
      }
    }
  }
  return out;
}

/** Conservative frustum test on clip corners (see boxVisible). */
export function clipVisible(c: Float64Array): boolean {
  for (let axis = 0; axis < 3; axis++) {
    let below = true;
    let above = true;
    for (let k = 0; k < 32; k += 4) {
      const v = c[k + axis];
      const w = c[k + 3];
      if (!(v < -w)) below = false;
      if (!(v > w)) above = false;
    }
    if (below || above) return false;
  }
  return true;
}

/** Pixels of the clip corners' screen rectangle (see screenAreaPx). */
export function clipAreaPx(cam: StreamCamera, c: Float64Array): number {
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity; // prettier-ignore
  for (let k = 0; k < 32; k += 4) {
    const w = c[k + 3];
    if (w <= 0) return cam.width * cam.height;
    const nx = c[k] / w;
    const ny = c[k + 1] / w;
    if (nx < x0) x0 = nx;
    if (nx > x1) x1 = nx;
    if (ny < y0) y0 = ny;
    if (ny > y1) y1 = ny;
  }
  const w = Math.max(0, Math.min(1, x1) - Math.max(-1, x0));
  const h = Math.max(0, Math.min(1, y1) - Math.max(-1, y0));
  return (w / 2) * cam.width * (h / 2) * cam.height;
}

const scratch = new Float64Array(32);

/**
 * Conservative frustum test: false only when all eight corners of the box lie outside one
 * clip plane (−w ≤ x, y, z ≤ w), so a box the view sees is never culled.
 */
export function boxVisible(vp: ArrayLike<number>, b: Box3): boolean {
  return clipVisible(clipCorners(vp, b, scratch));
}

/**
 * Pixels the box's screen rectangle covers (its corners' bounding rectangle clipped to the
 * canvas); the whole canvas where a corner lies behind the eye.
 */
export function screenAreaPx(cam: StreamCamera, b: Box3): number {
  return clipAreaPx(cam, clipCorners(cam.viewProj, b, scratch));
}
