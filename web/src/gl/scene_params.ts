/**
 * The scene parameters the browser sends to stream.fragment.glsl (the one program both hosts
 * draw terrain with: issue 13 item 5, "one path"), from the one source both hosts read:
 * web/shaders/scene.json (the headless twin is
 * server/headless/scene_params.py; tests/render/test_scene_params_parity.py holds the two to the
 * same uniform values). Pure: no GL here; renderer.ts uploads what these functions return.
 *
 * Lengths in texels, heightfield space (x = column, y = row from the south, z up; the stream
 * program's frame units); heights here are already multiplied by the height scale.
 */
import { mat4 } from "gl-matrix";
import { eyeOf, orthoHalfHeight, type ScreenShift, viewMatrix, type ViewState } from "../camera";
import scene from "../../shaders/scene.json";

export const SCENE = scene;

export type EnumKind = keyof typeof scene.enums;

/** The shader code of `name` (a canonical name or one of its aliases, e.g. shadows "off"); throws on an unknown name. */
export function enumCode(kind: EnumKind, name: string): number {
  const aliases = (scene.aliases as Record<string, Record<string, string>>)[kind] ?? {};
  const i = (scene.enums[kind] as readonly string[]).indexOf(aliases[name] ?? name);
  if (i < 0) throw new Error(`${kind} must be one of ${scene.enums[kind].join(", ")}, got ${JSON.stringify(name)}`);
  return i;
}

/** The canonical spelling of `name` (an alias resolved). */
export function canonicalName(kind: EnumKind, name: string): string {
  return ((scene.aliases as Record<string, Record<string, string>>)[kind] ?? {})[name] ?? name;
}

export type Vec3 = [number, number, number];
export interface Box {
  min: Vec3;
  max: Vec3;
}

/**
 * The box the rays are clipped to: x, y over `cells` (wrap: scene.json's wrapPeriods map sides
 * around, `wrapSize` the samples), z from floorPad below the lowest of terrain and water (null: no
 * water) to topPad above the highest.
 */
export function rayBox(zmin: number, zmax: number, cells: [number, number], water: number | null, wrapSize: [number, number] | null = null): Box {
  const lo = water === null ? zmin : Math.min(zmin, water);
  const hi = water === null ? zmax : Math.max(zmax, water);
  const b: Box = { min: [0, 0, lo - scene.box.floorPad], max: [cells[0], cells[1], hi + scene.box.topPad] };
  if (wrapSize) {
    const ext = scene.box.wrapPeriods * Math.max(wrapSize[0], wrapSize[1]);
    b.min[0] = -ext;
    b.min[1] = -ext;
    b.max[0] = wrapSize[0] + ext;
    b.max[1] = wrapSize[1] + ext;
  }
  return b;
}

/** The box drawn: the ray box grown by drawMarginFraction × its largest side + drawMargin. */
export function drawBox(b: Box): Box {
  const side = Math.max(b.max[0] - b.min[0], b.max[1] - b.min[1], b.max[2] - b.min[2]);
  const m = scene.box.drawMarginFraction * side + scene.box.drawMargin;
  return { min: b.min.map((v) => v - m) as Vec3, max: b.max.map((v) => v + m) as Vec3 };
}

/**
 * Near and far plane distances (texels along `forward`, a unit vector) enclosing the drawn box:
 * far = farScale × the farthest corner's depth (at least 0) + farPad; perspective near =
 * nearFraction × the eye's distance to the box (inside: to its nearest face), clamped to
 * [nearMinOfFar, nearMaxOfFar] × far; orthographic near = orthoNear (scene.json nearFar).
 */
export function nearFar(eye: ArrayLike<number>, forward: ArrayLike<number>, draw: Box, ortho: boolean): [number, number] {
  const nf = scene.nearFar;
  let deepest = -Infinity;
  for (const x of [draw.min[0], draw.max[0]])
    for (const y of [draw.min[1], draw.max[1]])
      for (const z of [draw.min[2], draw.max[2]]) {
        const d = (x - eye[0]) * forward[0] + (y - eye[1]) * forward[1] + (z - eye[2]) * forward[2];
        deepest = Math.max(deepest, d);
      }
  const far = nf.farScale * Math.max(deepest, 0) + nf.farPad;
  if (ortho) return [nf.orthoNear, far];
  const inside = [0, 1, 2].every((k) => eye[k] > draw.min[k] && eye[k] < draw.max[k]);
  let dist: number;
  if (inside) dist = Math.min(...[0, 1, 2].map((k) => Math.min(eye[k] - draw.min[k], draw.max[k] - eye[k])));
  else dist = Math.hypot(...[0, 1, 2].map((k) => eye[k] - Math.min(Math.max(eye[k], draw.min[k]), draw.max[k])));
  const near = Math.min(Math.max(nf.nearFraction * dist, nf.nearMinOfFar * far), nf.nearMaxOfFar * far);
  return [near, far];
}

/**
 * The view-projection of `v` with the near/far rule over the drawn box (as the headless
 * camera.view_projection); `shift` moves the picture by that NDC offset (camera.ts ScreenShift).
 */
export function boxViewProjection(v: ViewState, aspect: number, draw: Box, shift: ScreenShift = [0, 0]): mat4 {
  const eye = eyeOf(v);
  const f = [0, 1, 2].map((k) => v.target[k] - eye[k]);
  const n = Math.hypot(f[0], f[1], f[2]);
  const ortho = v.projection === "orthographic";
  const [near, far] = nearFar(eye, f.map((c) => c / n), draw, ortho);
  const p = mat4.create();
  if (ortho) {
    const hh = orthoHalfHeight(v);
    mat4.ortho(p, -hh * aspect, hh * aspect, -hh, hh, near, far);
  } else mat4.perspective(p, (v.fovy * Math.PI) / 180, aspect, near, far);
  if (shift[0] !== 0 || shift[1] !== 0) mat4.multiply(p, mat4.fromTranslation(mat4.create(), [shift[0], shift[1], 0]), p);
  return mat4.multiply(mat4.create(), p, viewMatrix(v));
}

/** The fetch count the heat map draws as full heat. */
export function heatMax(levels: number, surface: string): number {
  const h = scene.heatMax;
  return h.perLevel * Math.max(levels, h.minLevels) * (surface === "bilinear" ? h.bilinearFactor : 1);
}

/** One uniform: the gl.uniform* suffix and its values (matrices column-major, as gl-matrix keeps them). */
export type Uniform = ["1i" | "2i" | "1f" | "2f" | "3f" | "m4", number[]];
export type Uniforms = Record<string, Uniform>;

/** What both programs take besides their data: the camera, the viewport and the effect settings. */
export interface ViewInput {
  eye: ArrayLike<number>;
  viewDir: ArrayLike<number>;
  ortho: boolean;
  viewProj: ArrayLike<number>;
  invViewProj: ArrayLike<number>;
  viewport: [number, number];
  /** The stream program's sub-pixel ray offset (pixels, aaJitter(k)); default the pixel centre [0, 0]. */
  jitter?: [number, number];
  /** uPixelSpread (`pixelSpread`): radians a pixel (perspective) or frame units a pixel (orthographic). */
  pixelSpread: number;
}

/**
 * uPixelSpread (docs/imagery.md "Sampling"; scene_params.py pixel_spread): perspective,
 * 2 tan(fovy / 2) / viewport height (radians a pixel: the colour footprint at distance d is d ×
 * this); orthographic, the view's height (2 · orthoHalfHeight, frame units) / viewport height.
 */
export function pixelSpread(v: ViewState, viewportHeight: number): number {
  if (v.projection === "orthographic") return (2 * orthoHalfHeight(v)) / viewportHeight;
  return (2 * Math.tan((v.fovy * (Math.PI / 180)) / 2)) / viewportHeight;
}

/** The plastic number g (g^3 = g + 1): the R2 sequence's generator. */
const PLASTIC = 1.324717957244746;

/**
 * Anti-aliasing sample k's offset from the pixel centre (pixels, in [-0.5, 0.5)^2): the R2
 * low-discrepancy sequence (Roberts 2018), frac(0.5 + k (1/g, 1/g^2)) - 0.5, so sample 0 is the
 * centre; the headless host's aa_jitter is the same formula in doubles.
 */
export function aaJitter(k: number): [number, number] {
  const frac = (x: number) => x - Math.floor(x);
  return [frac(0.5 + k / PLASTIC) - 0.5, frac(0.5 + k / (PLASTIC * PLASTIC)) - 0.5];
}

export interface EffectInput {
  mode: string;
  surface: string;
  shadows: string;
  debug: string;
  /** "sun" or "point". */
  light: string;
  /** sun: the unit direction towards it; point: its position (texels). */
  lightVector: Vec3;
  water: boolean;
  /** Texels (already × the height scale). */
  waterLevel: number;
  /** Haze and the sun in the sky (the stream program; absent: scene.json's atmosphere default). */
  atmosphere?: boolean;
}

function effects(e: EffectInput): Uniforms {
  const d = scene.defaults;
  return {
    uShadowMode: ["1i", [enumCode("shadows", e.shadows)]],
    uLightKind: ["1i", [enumCode("light", e.light)]],
    uLightTexel: ["3f", [...e.lightVector]],
    uAmbient: ["1f", [d.ambient]],
    uTranslucency: ["1f", [d.translucency]],
    uPenumbraK: ["1f", [d.penumbraK]],
    uPenumbraMinT: ["1f", [d.penumbraMinT]],
    uWater: ["1i", [e.water ? 1 : 0]],
    uWaterLevel: ["1f", [e.water ? e.waterLevel : d.waterLevel]],
    uWaterColour: ["3f", [...d.waterColour]],
    uWaterTint: ["1f", [d.waterTint]],
    uDebug: ["1i", [enumCode("debug", e.debug)]],
  };
}

function view(v: ViewInput, draw: Box): Uniforms {
  return {
    uPixelSpread: ["1f", [v.pixelSpread]],
    uDrawMin: ["3f", [...draw.min]],
    uDrawMax: ["3f", [...draw.max]],
    uViewProj: ["m4", Array.from(v.viewProj)],
    uInvViewProj: ["m4", Array.from(v.invViewProj)],
    uViewport: ["2f", [...v.viewport]],
    uCameraTexel: ["3f", Array.from(v.eye)],
    uOrtho: ["1i", [v.ortho ? 1 : 0]],
    uViewDir: ["3f", Array.from(v.viewDir)],
  };
}

/** The stream program's frame: the window (frame units), the set's heights (frame units), its pages. */
export interface StreamTerrain {
  width: number;
  height: number;
  zmin: number;
  zmax: number;
  tileSize: number;
  hasColour: boolean;
  /** A tileable set: the window repeats (uWrap, period copies; docs/streaming.md "Wrap"; default false). */
  wrap?: boolean;
  /** Ground metres of one frame unit along x, y (the haze's path lengths; default 1). */
  metresPerUnit?: number;
  /** Frame units of z per metre of height: exaggeration / metres per texel (the haze's scale height; default 1). */
  heightScale?: number;
}

/** The stream program's box: the window (wrap: and wrapPeriods periods beyond every side) × [its floor (uZFloor), its top]. */
export function streamBox(t: StreamTerrain, e: Pick<EffectInput, "water" | "waterLevel">): Box {
  return rayBox(t.zmin, t.zmax, [t.width, t.height], e.water ? e.waterLevel : null, t.wrap ? [t.width, t.height] : null);
}

/** Every value uniform of stream.fragment.glsl / box.vertex.glsl (samplers aside). */
export function streamUniforms(t: StreamTerrain, e: EffectInput, v: ViewInput): Uniforms {
  const box = streamBox(t, e);
  const levels = Math.round(Math.log2(t.tileSize));
  return {
    uWrap: ["1i", [t.wrap ? 1 : 0]],
    uPeriod: ["2f", [t.width, t.height]],
    uWrapMin: ["2f", [box.min[0], box.min[1]]],
    uWrapMax: ["2f", [box.max[0], box.max[1]]],
    uHasColour: ["1i", [t.hasColour ? 1 : 0]],
    uTileSize: ["1i", [t.tileSize]],
    uZFloor: ["1f", [box.min[2]]],
    uZTop: ["1f", [t.zmax]],
    uMaxSteps: ["1i", [scene.defaults.streamMaxSteps]],
    uClassicSteps: ["1i", [scene.defaults.classicSteps]],
    uLevels: ["1i", [levels]],
    uSurface: ["1i", [enumCode("surface", e.surface)]],
    uMode: ["1i", [enumCode("mode", e.mode)]],
    ...view(v, drawBox(box)),
    uJitter: ["2f", [...(v.jitter ?? [0, 0])]],
    uSun: ["3f", e.light === "point" ? [0, 0, 1] : [...e.lightVector]],
    ...effects(e),
    uHeatMax: ["1f", [heatMax(levels, e.surface)]],
    ...atmosphereUniforms(e.atmosphere ?? scene.atmosphere.default, t.metresPerUnit ?? 1, t.heightScale ?? 1),
  };
}

/**
 * The stream program's atmosphere uniforms (scene.json "atmosphere"; server/headless/scene_params.py
 * atmosphere_uniforms): uHaze = (extinction per frame unit at z = 0: extinctionPerMetre ×
 * `metresPerUnit`, the scale height in frame units: scaleHeightMetres × `heightScale`), the sun
 * disc's outer and inner radius as cosines, its colour and the glow's.
 */
export function atmosphereUniforms(on: boolean, metresPerUnit: number, heightScale: number): Uniforms {
  const a = scene.atmosphere;
  const r = (a.sunDiscRadiusDeg * Math.PI) / 180;
  return {
    uAtmosphere: ["1i", [on ? 1 : 0]],
    uHaze: ["2f", [a.extinctionPerMetre * metresPerUnit, a.scaleHeightMetres * heightScale]],
    uSunDisc: ["2f", [Math.cos(r), Math.cos(r * (1 - a.sunDiscEdge))]],
    uSunColour: ["3f", [...a.sunColour]],
    uGlowColour: ["3f", [...a.glowColour]],
    uGlowExponent: ["1f", [a.glowExponent]],
  };
}

/** Upload `values` to the program in use (`loc`: its uniform locations). */
export function setUniforms(gl: WebGL2RenderingContext, loc: (name: string) => WebGLUniformLocation | null, values: Uniforms): void {
  for (const [name, [kind, v]] of Object.entries(values)) {
    const u = loc(name);
    if (kind === "1i") gl.uniform1i(u, v[0]);
    else if (kind === "2i") gl.uniform2i(u, v[0], v[1]);
    else if (kind === "1f") gl.uniform1f(u, v[0]);
    else if (kind === "2f") gl.uniform2f(u, v[0], v[1]);
    else if (kind === "3f") gl.uniform3f(u, v[0], v[1], v[2]);
    else gl.uniformMatrix4fv(u, false, v);
  }
}

/** The clear colour under the box: the sky's horizon colour (_stream_sky.glsl's skyGradient for d.z ≤ 0), opaque. */
export function clearColour(): [number, number, number, number] {
  const [r, g, b] = scene.sky.horizon;
  return [r, g, b, 1];
}
