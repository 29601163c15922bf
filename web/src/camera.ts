/**
 * The orbit camera (pure math, gl-matrix). All positions are in heightfield space: texel units,
 * x = column (east), y = row from the south (north), z up; right-handed.
 */
import { glMatrix, mat4, vec3, vec4 } from "gl-matrix";

// Float64 matrices: the cursor readouts unproject through these, and float32 loses sub-texel
// precision on big maps. (WebGL takes plain arrays for uniforms just as well.)
glMatrix.setMatrixArrayType(Array);

export type Projection = "perspective" | "orthographic";

/**
 * How a view looks, the same in either frame (texels or the ground). Azimuths in the viewer are
 * bearings, degrees clockwise from north, for the camera as for the sun (Settings.sunAzimuth);
 * only the URL hash keeps its own (hash.ts `hashAzimuth` converts).
 */
export interface ViewAngles {
  /** Bearing of the eye seen from the target: degrees clockwise from north (+y); 180 = eye to the south. */
  azimuth: number;
  /** Eye angle above the horizontal through the target, degrees, within ±MAX_ELEVATION. */
  elevation: number;
  /** Vertical field of view, degrees. */
  fovy: number;
  projection: Projection;
}

/** A view in heightfield space (texels): what the renderer and the controls work in. */
export interface ViewState extends ViewAngles {
  /** The orbit centre, heightfield space (texels). */
  target: [number, number, number];
  /** Eye-to-target distance in texels (also sets the orthographic height with `fovy`). */
  distance: number;
}

export const MAX_ELEVATION = 89.5;
export const MIN_DISTANCE = 0.5;

export interface Ray {
  /** Ray origin, heightfield space. */
  origin: vec3;
  /** Unit direction, heightfield space. */
  direction: vec3;
}

/** The size of the scene the camera frames: the heightfield box [0,w]×[0,h]×[zmin,zmax] in texels. */
export interface SceneBox {
  width: number;
  height: number;
  zmin: number;
  zmax: number;
}

const DEG = Math.PI / 180;

/**
 * Where on the canvas the view may put the scene: the canvas's aspect (width / height) and the
 * unobstructed rectangle in NDC (x0 < x1, y0 < y1 within [−1, 1]; a panel over part of the canvas
 * leaves the rest).
 */
export interface Framing {
  aspect: number;
  visible: { x0: number; x1: number; y0: number; y1: number };
}

/**
 * Where the target is drawn, as an NDC offset from the canvas centre (a lens shift: the picture
 * moves, the camera does not turn). Zero: the canvas centre.
 */
export type ScreenShift = [number, number];

/** The shift that draws the target at the centre of the framing's unobstructed rectangle. */
export function framingShift(f: Framing): ScreenShift {
  return [(f.visible.x0 + f.visible.x1) / 2, (f.visible.y0 + f.visible.y1) / 2];
}

/**
 * The default view (from the south at 45°: bearing 180°) fitted to the visible part of the canvas: the box's eight
 * corners project inside `framing.visible`, filling its width or its height to a 5 % margin, and
 * centred in it. The target moves sideways in the screen plane (so the box need not sit at the
 * canvas centre); the distance is what makes it fit. Without a framing: the whole box from 1.1×
 * the bounding sphere, target at the box centre.
 */
export function defaultView(box: SceneBox, framing?: Framing): ViewState {
  const fovy = 45;
  const radius = 0.5 * Math.hypot(box.width, box.height, box.zmax - box.zmin);
  const v: ViewState = {
    target: [box.width / 2, box.height / 2, (box.zmin + box.zmax) / 2],
    distance: (1.1 * radius) / Math.sin((fovy * DEG) / 2),
    azimuth: 180,
    elevation: 45,
    fovy,
    projection: "perspective",
  };
  return framing ? fitView(v, box, framing) : v;
}

/** The corners' NDC bounding rectangle under view `v` (perspective or orthographic). */
export function projectedBounds(
  v: ViewState,
  box: SceneBox,
  aspect: number,
  shift: ScreenShift = [0, 0],
): { x0: number; x1: number; y0: number; y1: number } {
  const size = Math.hypot(box.width, box.height, box.zmax - box.zmin);
  const vp = viewProjection(v, aspect, size, shift);
  const b = { x0: Infinity, x1: -Infinity, y0: Infinity, y1: -Infinity };
  for (const x of [0, box.width])
    for (const y of [0, box.height])
      for (const z of [box.zmin, box.zmax]) {
        const q = vec4.transformMat4(vec4.create(), vec4.fromValues(x, y, z, 1), vp);
        const nx = q[0] / q[3];
        const ny = q[1] / q[3];
        b.x0 = Math.min(b.x0, nx);
        b.x1 = Math.max(b.x1, nx);
        b.y0 = Math.min(b.y0, ny);
        b.y1 = Math.max(b.y1, ny);
      }
  return b;
}

/**
 * Keep `v`'s orientation and fit the box into `framing.visible` with a 5 % margin, drawn with the
 * framing's shift (so the target, about which the view orbits, stays at the box centre and is
 * drawn at the room's centre): scale the distance by the projected size's ratio to the room and
 * slide the target in the screen plane until the projected rectangle's centre is the room's
 * centre (a few fixed-point steps; only the perspective's asymmetry moves it, a little).
 */
export function fitView(v: ViewState, box: SceneBox, framing: Framing): ViewState {
  const { aspect, visible: r } = framing;
  const shift = framingShift(framing);
  const roomW = 0.95 * (r.x1 - r.x0);
  const roomH = 0.95 * (r.y1 - r.y0);
  if (!(roomW > 0 && roomH > 0 && aspect > 0)) return v;
  let cur = { ...v, target: [...v.target] as [number, number, number] };
  for (let i = 0; i < 30; i++) {
    const b = projectedBounds(cur, box, aspect, shift);
    const grow = Math.max((b.x1 - b.x0) / roomW, (b.y1 - b.y0) / roomH);
    const dx = (r.x0 + r.x1) / 2 - (b.x0 + b.x1) / 2; // NDC the picture must move by
    const dy = (r.y0 + r.y1) / 2 - (b.y0 + b.y1) / 2;
    if (Math.abs(grow - 1) < 1e-4 && Math.abs(dx) < 1e-4 && Math.abs(dy) < 1e-4) break;
    // moving the target by +1 texel along the camera's right moves the picture by −1/(hh·aspect) NDC
    const hh = orthoHalfHeight(cur);
    const m = viewMatrix(cur);
    const right = [m[0], m[4], m[8]];
    const up = [m[1], m[5], m[9]];
    const sx = -dx * hh * aspect;
    const sy = -dy * hh;
    cur = {
      ...cur,
      distance: cur.distance * grow,
      target: [0, 1, 2].map((k) => cur.target[k] + sx * right[k] + sy * up[k]) as [number, number, number],
    };
  }
  return cur;
}

/** The eye position, heightfield space. */
export function eyeOf(v: ViewState): vec3 {
  const el = v.elevation * DEG;
  const az = v.azimuth * DEG;
  return vec3.fromValues(
    v.target[0] + v.distance * Math.cos(el) * Math.sin(az),
    v.target[1] + v.distance * Math.cos(el) * Math.cos(az),
    v.target[2] + v.distance * Math.sin(el),
  );
}

/** Half the orthographic view height in texels: the perspective view's height at the target. */
export function orthoHalfHeight(v: ViewState): number {
  return v.distance * Math.tan((v.fovy * DEG) / 2);
}

export function viewMatrix(v: ViewState): mat4 {
  return mat4.lookAt(mat4.create(), eyeOf(v), vec3.fromValues(...v.target), vec3.fromValues(0, 0, 1));
}

/**
 * Projection for a box of diagonal `sceneSize` texels. Perspective: near grows with distance so
 * depth keeps its precision; orthographic: the near plane sits behind the eye so the whole scene
 * is in front of it. `shift` moves the picture by that NDC offset (x_ndc + shift[0]: a
 * translation of clip x by shift[0]·w), so the target is drawn there.
 */
export function projectionMatrix(v: ViewState, aspect: number, sceneSize: number, shift: ScreenShift = [0, 0]): mat4 {
  const far = v.distance + 2 * sceneSize;
  let p: mat4;
  if (v.projection === "orthographic") {
    const hh = orthoHalfHeight(v);
    p = mat4.ortho(mat4.create(), -hh * aspect, hh * aspect, -hh, hh, -2 * sceneSize, far);
  } else {
    const near = Math.max(1e-3 * v.distance, 1e-2);
    p = mat4.perspective(mat4.create(), v.fovy * DEG, aspect, near, far);
  }
  if (shift[0] === 0 && shift[1] === 0) return p;
  return mat4.multiply(mat4.create(), mat4.fromTranslation(mat4.create(), [shift[0], shift[1], 0]), p);
}

export function viewProjection(v: ViewState, aspect: number, sceneSize: number, shift: ScreenShift = [0, 0]): mat4 {
  return mat4.multiply(mat4.create(), projectionMatrix(v, aspect, sceneSize, shift), viewMatrix(v));
}

/**
 * The view ray through normalised device coordinates (ndcX, ndcY ∈ [−1, 1], +y up): unprojected
 * from the near and far planes, so it matches what the box's fragments see. Perspective rays start
 * at the eye; orthographic rays start on the near plane.
 */
export function rayAt(
  v: ViewState,
  aspect: number,
  sceneSize: number,
  ndcX: number,
  ndcY: number,
  shift: ScreenShift = [0, 0],
): Ray {
  const inv = mat4.invert(mat4.create(), viewProjection(v, aspect, sceneSize, shift));
  if (!inv) throw new Error(`camera matrix is singular (distance ${v.distance}, fovy ${v.fovy})`);
  const unproject = (z: number): vec3 => {
    const p = vec4.transformMat4(vec4.create(), vec4.fromValues(ndcX, ndcY, z, 1), inv);
    return vec3.fromValues(p[0] / p[3], p[1] / p[3], p[2] / p[3]);
  };
  const near = unproject(-1);
  const far = unproject(1);
  const direction = vec3.normalize(vec3.create(), vec3.subtract(vec3.create(), far, near));
  const origin = v.projection === "perspective" ? eyeOf(v) : near;
  return { origin, direction };
}

/** Pixel (x right, y down, CSS pixels of a canvas w×h) → NDC, at the pixel's centre. */
export function pixelToNdc(px: number, py: number, w: number, h: number): [number, number] {
  return [((px + 0.5) / w) * 2 - 1, 1 - ((py + 0.5) / h) * 2];
}

function clampElevation(e: number): number {
  return Math.max(-MAX_ELEVATION, Math.min(MAX_ELEVATION, e));
}

/**
 * Orbit by a drag of (dx, dy) pixels: 0.3° a pixel; dragging right turns the scene right (the
 * eye's bearing grows). The bearing comes back within (−180°, 180°], as hash.ts reads it.
 */
export function orbit(v: ViewState, dx: number, dy: number, degPerPixel = 0.3): ViewState {
  let az = (v.azimuth + dx * degPerPixel) % 360;
  if (az > 180) az -= 360;
  if (az <= -180) az += 360;
  return { ...v, azimuth: az, elevation: clampElevation(v.elevation + dy * degPerPixel) };
}

/**
 * Pan so that the point under the cursor follows a drag of (dx, dy) CSS pixels on a viewport
 * `viewportHeight` pixels tall: the target moves in the camera's screen plane.
 */
export function pan(v: ViewState, dx: number, dy: number, viewportHeight: number): ViewState {
  const perPixel = (2 * orthoHalfHeight(v)) / Math.max(1, viewportHeight);
  const m = viewMatrix(v); // rows of the rotation are the camera's right, up, back axes
  const right = [m[0], m[4], m[8]];
  const up = [m[1], m[5], m[9]];
  const t = v.target;
  return {
    ...v,
    target: [
      t[0] - (dx * right[0] - dy * up[0]) * perPixel,
      t[1] - (dx * right[1] - dy * up[1]) * perPixel,
      t[2] - (dx * right[2] - dy * up[2]) * perPixel,
    ],
  };
}

/** Zoom: multiply the distance by `factor` (< 1 moves in), kept within [MIN_DISTANCE, maxDistance]. */
export function zoom(v: ViewState, factor: number, maxDistance = Infinity): ViewState {
  return { ...v, distance: Math.max(MIN_DISTANCE, Math.min(maxDistance, v.distance * factor)) };
}

/** The camera as the headless renderer's CAMERA.json describes one (heightfield space). */
export function cameraJson(v: ViewState): Record<string, unknown> {
  const eye = eyeOf(v);
  const base = { eye: [eye[0], eye[1], eye[2]], target: [...v.target], up: [0, 0, 1] };
  return v.projection === "orthographic"
    ? { projection: "orthographic", ...base, ortho_height: 2 * orthoHalfHeight(v) }
    : { projection: "perspective", ...base, fovy_deg: v.fovy };
}
