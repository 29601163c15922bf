import { vec3 } from "gl-matrix";
import { describe, expect, it } from "vitest";
import { eyeOf, rayAt, type ViewState } from "../../web/src/camera";
import { heightScale, type TexelFrame } from "../../web/src/frames";
import { castRay } from "../../web/src/raycast_cpu";
import { pick, readoutDistance, readoutText, scaleBar, type PickCaster, type PickScene } from "../../web/src/readout";
import { windowForBounds } from "../../web/src/tiles";

/** A caster over one array of heights (metres) in frame `f` (raycast_cpu's cast), reporting `zoom`. */
function heightfieldCaster(level: { heights: Float32Array; min: number; max: number }, f: TexelFrame, zoom: number): PickCaster {
  const hf = { heights: level.heights, width: f.win.width, height: f.win.height, scale: heightScale(f), min: level.min, max: level.max };
  return (o, d) => {
    const hit = castRay(hf, f.surface, o, d);
    return hit ? { position: hit.position, cell: hit.cell, zoom } : null;
  };
}

const win = windowForBounds([-98.25, 33.15, -98.1, 33.3], 11, 256);
const W = win.width;
const H = win.height;
const view = (projection: "perspective" | "orthographic"): ViewState => ({
  target: [W / 2, H / 2, 4],
  distance: 200,
  azimuth: -70,
  elevation: 40,
  fovy: 45,
  projection,
});

describe("readout distance", () => {
  // exaggeration 1: a texel vector is metresPerTexel metres whatever its direction
  const f = { metresPerTexel: 50, exaggeration: 1 };

  it("measures an orthographic hit from the eye's plane along the ray, not from the eye (off the centre)", () => {
    const v = view("orthographic");
    const ray = rayAt(v, 1.5, 1000, 0.8, -0.6); // a pixel far from the centre
    const eye = eyeOf(v);
    const hit = vec3.scaleAndAdd(vec3.create(), ray.origin, ray.direction, 2600);
    // along the (view) direction from the plane through the eye
    const expected = 50 * vec3.dot(vec3.subtract(vec3.create(), hit, eye), ray.direction);
    expect(expected).toBeGreaterThan(0);
    expect(readoutDistance(v, ray, hit, f)).toBeCloseTo(expected, 6);
    // which is shorter than the eye's distance (the hit is to the side of the eye's line)
    expect(50 * vec3.distance(hit, eye) - expected).toBeGreaterThan(100);
  });

  it("measures a perspective hit from the eye", () => {
    const v = view("perspective");
    const ray = rayAt(v, 1.5, 1000, 0.8, -0.6);
    const hit = vec3.scaleAndAdd(vec3.create(), ray.origin, ray.direction, 150);
    expect(readoutDistance(v, ray, hit, f)).toBeCloseTo(50 * 150, 6);
  });

  it("gives metres with the exaggeration taken out of z", () => {
    const v: ViewState = { ...view("perspective"), elevation: 89.5 };
    const eye = eyeOf(v);
    const ray = { origin: eye, direction: vec3.fromValues(0, 0, -1) };
    const hit = [eye[0], eye[1], eye[2] - 30];
    // 30 texels of z at 4× exaggeration and 50 m per texel: 30 / (4 / 50) = 375 m
    expect(readoutDistance(v, ray, hit, { metresPerTexel: 50, exaggeration: 4 })).toBeCloseTo(375, 9);
  });
});

describe("pick", () => {
  // a flat map 100 m up; exaggeration 1 so metres are the same along every axis
  const frame: TexelFrame = { win, metresPerTexel: 50, exaggeration: 1, surface: "bilinear" };
  const s = 1 / 50;
  const level = { heights: new Float32Array(W * H).fill(100), min: 100, max: 100 };
  const scene = (v: ViewState): PickScene => ({
    view: v,
    shift: [-0.2, 0],
    frame,
    cast: heightfieldCaster(level, frame, 9),
    box: { min: [0, 0, 100 * s - 1], max: [W - 1, H - 1, 100 * s + 1] },
    css: [600, 400],
    device: [1200, 800],
  });

  it("reads the ground's height and place under a pixel", () => {
    const v = view("perspective");
    const rd = pick(scene(v), 240, 200)!;
    expect(rd).not.toBeNull();
    expect(rd.elevation).toBeCloseTo(100, 4);
    expect(rd.position[2]).toBeCloseTo(100 * s, 6);
    expect(rd.zoom).toBe(9);
    expect(rd.lon).toBeGreaterThan(-98.25);
    expect(rd.lon).toBeLessThan(-98.1);
    expect(rd.lat).toBeGreaterThan(33.15);
    expect(rd.lat).toBeLessThan(33.3);
    expect(readoutText(rd)).toMatch(/^elevation 100\.0 m\n\d+\.\d{5}° N {2}\d+\.\d{5}° W\ndistance [\d.]+ k?m$/);
  });

  it("orthographic: pixels along a row over flat ground are all as far from the eye's plane", () => {
    // the eye's plane is tilted only about the screen's x axis: along a row the distance to flat
    // ground is the same at every pixel (from the eye itself it would grow away from the centre)
    const v = { ...view("orthographic"), distance: 100, azimuth: -90, target: [W / 2, H / 2, 100 * s] as [number, number, number] };
    const row = [60, 180, 240, 300, 420, 540].map((x) => pick(scene(v), x, 250)!);
    for (const rd of row) expect(rd).not.toBeNull();
    for (const rd of row) expect(rd.distance).toBeCloseTo(row[0].distance, 3);
    // and none is the eye's distance to its hit (except on the eye's own line)
    const eye = eyeOf(v);
    const fromEye = row.map((rd) => 50 * vec3.distance(eye, vec3.fromValues(...rd.position)));
    expect(Math.max(...fromEye) - Math.min(...fromEye)).toBeGreaterThan(100);
  });

  it("misses where there is no terrain", () => {
    const v = { ...view("perspective"), elevation: 10, azimuth: 90 };
    expect(pick(scene(v), 300, 5)).toBeNull(); // the sky above the horizon
  });
});

describe("scale bar", () => {
  it("is a round length of at most about 120 px", () => {
    const v = view("perspective");
    const b = scaleBar(v, 50, 400);
    expect(b.label).toMatch(/^(1|2|5)(0*)( m| km)$|^(1|2|5)0* m$/);
    const metres = Number(b.label.split(" ")[0]) * (b.label.endsWith("km") ? 1000 : 1);
    const perPx = ((2 * 200 * Math.tan((22.5 * Math.PI) / 180)) / 400) * 50;
    expect(b.px).toBe(Math.round(metres / perPx));
    expect(b.px).toBeLessThanOrEqual(121);
    expect(b.px).toBeGreaterThan(120 / 5 - 1);
  });
});
