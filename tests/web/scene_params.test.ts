/**
 * web/src/gl/scene_params.ts: the scene parameters from web/shaders/scene.json. With
 * HEIGHTCAST_SCENE_CASES=<in.json> and HEIGHTCAST_SCENE_DUMP=<out.json> it also writes the uniform
 * values the browser host sets for the shared cases, which tests/render/test_scene_params_parity.py
 * compares with the headless host's.
 */
import { readFileSync, writeFileSync } from "node:fs";
import { resolve } from "node:path";
import { mat4, vec3 } from "gl-matrix";
import { describe, expect, it } from "vitest";
import { eyeOf, orthoHalfHeight, type ViewState } from "../../web/src/camera";
import { Renderer } from "../../web/src/gl/renderer";
import {
  type Box,
  boxViewProjection,
  drawBox,
  enumCode,
  heatMax,
  pixelSpread,
  rayBox,
  SCENE,
  streamBox,
  streamUniforms,
  type EffectInput,
  type ViewInput,
} from "../../web/src/gl/scene_params";
import { DEBUG_VIEWS, LIGHTS, MODES, SHADOWS, SURFACES, type Settings } from "../../web/src/settings";

describe("scene parameters", () => {
  it("gives every name the viewer's settings offer the code of its place in scene.json (aliases off, fetches)", () => {
    const lists = { mode: MODES, surface: SURFACES, shadows: SHADOWS, light: LIGHTS, debug: DEBUG_VIEWS } as const;
    for (const [kind, names] of Object.entries(lists)) {
      names.forEach((n, i) => expect(enumCode(kind as keyof typeof lists, n), `${kind} ${n}`).toBe(i));
    }
    expect(enumCode("shadows", "off")).toBe(enumCode("shadows", "none"));
    expect(enumCode("debug", "fetches")).toBe(enumCode("debug", "heat"));
    expect(() => enumCode("mode", "march")).toThrow(/mode must be one of classic, dda, maxmip, got "march"/);
  });

  it("pads the box one floor texel below terrain and water and a hundredth above, the draw box by 1 % + 0.5", () => {
    const b = rayBox(2, 9, [71, 55], null);
    expect(b).toEqual({ min: [0, 0, 2 - SCENE.box.floorPad], max: [71, 55, 9 + SCENE.box.topPad] });
    const w = rayBox(2, 9, [71, 55], -3);
    expect(w.min[2]).toBe(-4);
    expect(rayBox(2, 9, [71, 55], 12).max[2]).toBeCloseTo(12.01, 12);
    const d = drawBox(b);
    expect(d.min[0]).toBeCloseTo(-(0.01 * 71 + 0.5), 12);
    expect(d.max[2]).toBeCloseTo(9.01 + 0.01 * 71 + 0.5, 12);
    const wrap = rayBox(0, 1, [64, 32], null, [64, 32]);
    expect(wrap.min[0]).toBe(-128);
    expect(wrap.max[1]).toBe(32 + 128);
    expect(heatMax(7, "bilinear")).toBe(8 * 7 * 4);
    expect(heatMax(0, "voxel")).toBe(8);
  });
});

// ---- the dump for the parity test ------------------------------------------------------------

interface StreamCase {
  name: string;
  width: number;
  height: number;
  min: number;
  max: number;
  colour: boolean;
  heightScale: number;
  settings: Partial<Settings> & { pointLightTexel?: [number, number, number] };
  view: ViewState;
  viewport: [number, number];
  tileSize: number;
  /** Ground metres per frame unit (the atmosphere's scale). */
  metresPerUnit?: number;
  /** A tileable set (default false). */
  wrap?: boolean;
}

function effectInput(s: StreamCase["settings"], heightScale: number, box: () => { max: number[] }): EffectInput {
  const point = s.light === "point";
  // renderer.ts defaultPointLight: above the box centre, lifted by half the longer side
  const lift = () => {
    const b = box();
    return [b.max[0] / 2, b.max[1] / 2, b.max[2] + SCENE.defaults.pointLightLift * Math.max(b.max[0], b.max[1])] as [number, number, number];
  };
  return {
    mode: s.mode ?? "maxmip",
    surface: s.surface ?? "bilinear",
    shadows: s.shadows ?? "off",
    debug: s.debug ?? "none",
    light: s.light ?? "sun",
    lightVector: point ? (s.pointLightTexel ?? lift()) : Renderer.sunDirection(s.sunAzimuth ?? 315, s.sunElevation ?? 35),
    water: s.water ?? false,
    waterLevel: (s.waterLevel ?? 0) * heightScale,
    atmosphere: s.atmosphere ?? true,
  };
}

/** What renderer.ts draw() computes for the view (boxViewProjection over the draw box, eye and direction). */
function viewInput(v: ViewState, viewport: [number, number], box: { min: number[]; max: number[] }): ViewInput {
  const vp = boxViewProjection(v, viewport[0] / viewport[1], drawBox(box as Box));
  const eye = eyeOf(v);
  const dir = vec3.normalize(vec3.create(), vec3.subtract(vec3.create(), vec3.fromValues(...v.target), eye));
  return { eye, viewDir: dir, ortho: v.projection === "orthographic", viewProj: vp, invViewProj: mat4.invert(mat4.create(), vp)!, viewport, pixelSpread: pixelSpread(v, viewport[1]) };
}

function camera(c: StreamCase, e: EffectInput): Record<string, unknown> {
  const eye = Array.from(eyeOf(c.view));
  const cam: Record<string, unknown> = {
    projection: c.view.projection,
    eye,
    target: [...c.view.target],
    up: [0, 0, 1],
    fovy_deg: c.view.fovy,
    ortho_height: 2 * orthoHalfHeight(c.view),
    light: e.light === "point"
      ? { kind: "point", position: e.lightVector, shadows: e.shadows }
      : { kind: "sun", direction: e.lightVector, shadows: e.shadows },
  };
  if (e.water) cam.water = { level: e.waterLevel };
  cam.atmosphere = e.atmosphere;
  return cam;
}

const casesPath = process.env.HEIGHTCAST_SCENE_CASES;
const dumpPath = process.env.HEIGHTCAST_SCENE_DUMP;

const VIEW: ViewState = { target: [30, 20, 5], distance: 120, azimuth: 200, elevation: 35, fovy: 45, projection: "perspective" };
const BUILT_IN = {
  stream: [{ name: "built_in", width: 1000, height: 600, min: 0, max: 40, tileSize: 256, colour: true, heightScale: 1, settings: { light: "point" }, view: VIEW, viewport: [320, 200] }],
} as { stream: StreamCase[] };

/** The non-sampler uniforms a program's two stages declare. */
function declared(...files: string[]): string[] {
  const names = new Set<string>();
  for (const f of files) {
    const src = readFileSync(resolve(__dirname, "../../web/shaders", f), "utf-8");
    for (const m of src.matchAll(/^uniform\s+(?:(?:lowp|mediump|highp)\s+)?(\w+)\s+(\w+)\s*;/gm)) if (!m[1].startsWith("sampler")) names.add(m[2]);
  }
  return [...names].sort();
}

describe("scene parameter uniforms", () => {
  it("set exactly the value uniforms each program declares; with HEIGHTCAST_SCENE_CASES/_DUMP, dump the shared cases", () => {
    const cases = casesPath ? (JSON.parse(readFileSync(casesPath, "utf-8")) as { stream: StreamCase[] }) : BUILT_IN;
    const out: Record<string, unknown> = { stream: {} };
    for (const c of cases.stream) {
      const t = { width: c.width, height: c.height, zmin: c.min * c.heightScale, zmax: c.max * c.heightScale, tileSize: c.tileSize, hasColour: c.colour,
        metresPerUnit: c.metresPerUnit ?? 1, heightScale: c.heightScale, wrap: c.wrap ?? false };
      const e0 = effectInput(c.settings, c.heightScale, () => streamBox(t, { water: c.settings.water ?? false, waterLevel: (c.settings.waterLevel ?? 0) * c.heightScale }));
      const u = streamUniforms(t, e0, viewInput(c.view, c.viewport, streamBox(t, e0)));
      (out.stream as Record<string, unknown>)[c.name] = { uniforms: u, camera: camera(c, e0), debug: e0.debug };
    }
    if (dumpPath) writeFileSync(dumpPath, JSON.stringify(out));
    expect(Object.keys(out.stream as object).length).toBe(cases.stream.length);
    const names = Object.keys(((out.stream as Record<string, { uniforms: object }>)[cases.stream[0].name]).uniforms).sort();
    expect(names).toEqual(declared("box.vertex.glsl", "stream.fragment.glsl"));
  });
});
