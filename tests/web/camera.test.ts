import { mat4, vec3, vec4 } from "gl-matrix";
import { describe, expect, it } from "vitest";
import {
  cameraJson,
  defaultView,
  eyeOf,
  fitView,
  framingShift,
  MAX_ELEVATION,
  orbit,
  pan,
  pixelToNdc,
  projectedBounds,
  rayAt,
  viewProjection,
  zoom,
  type ViewState,
} from "../../web/src/camera";

const box = { width: 400, height: 300, zmin: 0, zmax: 50 };
const scene = Math.hypot(400, 300, 50);

function distanceToRay(p: vec3, o: vec3, d: vec3): number {
  const op = vec3.subtract(vec3.create(), p, o);
  const along = vec3.dot(op, d);
  return vec3.length(vec3.scaleAndAdd(vec3.create(), op, d, -along));
}

function project(v: ViewState, aspect: number, p: vec3, shift: [number, number] = [0, 0]): [number, number] {
  const q = vec4.transformMat4(vec4.create(), vec4.fromValues(p[0], p[1], p[2], 1), viewProjection(v, aspect, scene, shift));
  return [q[0] / q[3], q[1] / q[3]];
}

describe("camera", () => {
  it("puts the default eye south of the box, 45° up, looking at its centre", () => {
    const v = defaultView(box);
    const eye = eyeOf(v);
    expect(eye[0]).toBeCloseTo(200, 6);
    expect(eye[1]).toBeLessThan(0);
    expect(eye[2] - v.target[2]).toBeCloseTo(v.distance * Math.SQRT1_2, 6);
    expect(v.target[1] - eye[1]).toBeCloseTo(v.distance * Math.SQRT1_2, 6);
    expect(vec3.distance(eye, vec3.fromValues(...v.target))).toBeCloseTo(v.distance, 6);
  });

  for (const projection of ["perspective", "orthographic"] as const) {
    it(`fits the default view into the visible part of the canvas, centred, filling it (${projection})`, () => {
      // a 990×800 canvas with a panel over its right 280 px: NDC x up to 1 − 2·280/990
      for (const b of [box, { width: 1024, height: 1024, zmin: 10, zmax: 200 }, { width: 1200, height: 1500, zmin: -5, zmax: 30 }]) {
        const framing = { aspect: 990 / 800, visible: { x0: -1, x1: 1 - (2 * 280) / 990, y0: -1, y1: 1 } };
        const v = fitView({ ...defaultView(b), projection }, b, framing);
        const p = projectedBounds(v, b, framing.aspect, framingShift(framing));
        const r = framing.visible;
        expect(p.x0).toBeGreaterThanOrEqual(r.x0);
        expect(p.x1).toBeLessThanOrEqual(r.x1);
        expect(p.y0).toBeGreaterThanOrEqual(r.y0);
        expect(p.y1).toBeLessThanOrEqual(r.y1);
        // centred, and filling the room's width or height to the 5 % margin
        expect((p.x0 + p.x1) / 2).toBeCloseTo((r.x0 + r.x1) / 2, 3);
        expect((p.y0 + p.y1) / 2).toBeCloseTo((r.y0 + r.y1) / 2, 3);
        expect(Math.max((p.x1 - p.x0) / (r.x1 - r.x0), (p.y1 - p.y0) / (r.y1 - r.y0))).toBeCloseTo(0.95, 3);
        // the orientation is the default one
        expect(v.azimuth).toBe(180);
        expect(v.elevation).toBe(45);
        // the target, the orbit centre, stays near the box's centre (only the perspective's
        // asymmetry moves it) and is drawn at the room's centre
        const side = Math.max(b.width, b.height);
        expect(Math.abs(v.target[0] - b.width / 2)).toBeLessThan(0.05 * side);
        expect(Math.abs(v.target[1] - b.height / 2)).toBeLessThan(0.1 * side);
        const [tx, ty] = project(v, framing.aspect, vec3.fromValues(...v.target), framingShift(framing));
        expect(tx).toBeCloseTo((r.x0 + r.x1) / 2, 6);
        expect(ty).toBeCloseTo((r.y0 + r.y1) / 2, 6);
      }
    });

    it(`casts the ray through the shifted centre through the target (${projection})`, () => {
      const v: ViewState = { ...defaultView(box), projection, azimuth: 60, elevation: 20 };
      const shift: [number, number] = [-0.3, 0.1];
      const r = rayAt(v, 1.5, scene, shift[0], shift[1], shift);
      expect(distanceToRay(vec3.fromValues(...v.target), r.origin, r.direction)).toBeLessThan(1e-6 * scene);
      // and a shift moves the whole picture by that much in NDC
      for (const p of [vec3.fromValues(10, 20, 5), vec3.fromValues(390, 280, 40)]) {
        const [a, b] = project(v, 1.5, p);
        const [c, d] = project(v, 1.5, p, shift);
        expect(c - a).toBeCloseTo(shift[0], 9);
        expect(d - b).toBeCloseTo(shift[1], 9);
      }
    });

    it(`casts the centre ray through the target (${projection})`, () => {
      const v: ViewState = { ...defaultView(box), projection, azimuth: 60, elevation: 20 };
      const r = rayAt(v, 1.5, scene, 0, 0);
      expect(vec3.length(r.direction)).toBeCloseTo(1, 9);
      expect(distanceToRay(vec3.fromValues(...v.target), r.origin, r.direction)).toBeLessThan(1e-6 * scene);
    });

    it(`casts, through the NDC where a point projects, a ray that passes through it (${projection})`, () => {
      const v: ViewState = { ...defaultView(box), projection, azimuth: 210, elevation: 35 };
      for (const p of [vec3.fromValues(10, 20, 5), vec3.fromValues(390, 280, 40), vec3.fromValues(200, 0, 0)]) {
        const [nx, ny] = project(v, 1.25, p);
        const r = rayAt(v, 1.25, scene, nx, ny);
        expect(distanceToRay(p, r.origin, r.direction)).toBeLessThan(1e-6 * scene);
        // in front of the origin
        expect(vec3.dot(vec3.subtract(vec3.create(), p, r.origin), r.direction)).toBeGreaterThan(0);
      }
    });
  }

  it("makes orthographic rays parallel and perspective rays diverge from the eye", () => {
    const v = defaultView(box);
    const o = { ...v, projection: "orthographic" as const };
    const a = rayAt(o, 1, scene, -0.9, 0.7);
    const b = rayAt(o, 1, scene, 0.8, -0.6);
    expect(vec3.dot(a.direction, b.direction)).toBeCloseTo(1, 9);
    const pa = rayAt(v, 1, scene, -0.9, 0.7);
    const pb = rayAt(v, 1, scene, 0.8, -0.6);
    expect(vec3.distance(pa.origin, eyeOf(v))).toBeLessThan(1e-9 * scene);
    expect(vec3.dot(pa.direction, pb.direction)).toBeLessThan(0.99);
  });

  it("orbits by the drag and clamps the elevation short of the pole", () => {
    const v = { ...defaultView(box), azimuth: 10 };
    const o = orbit(v, 100, 0);
    expect(o.azimuth).toBeCloseTo(v.azimuth + 30, 9);
    expect(orbit(v, 0, 10000).elevation).toBe(MAX_ELEVATION);
    expect(orbit(v, 0, -10000).elevation).toBe(-MAX_ELEVATION);
    for (const dx of [3000, -3000, -700]) {
      const a = orbit(v, dx, 0).azimuth;
      expect(a).toBeGreaterThan(-180);
      expect(a).toBeLessThanOrEqual(180);
      expect(Math.cos(((a - v.azimuth - 0.3 * dx) * Math.PI) / 180)).toBeCloseTo(1, 9);
    }
  });

  it("reads the azimuth as a bearing, clockwise from north, as the sun's", () => {
    for (const [bearing, dx, dy] of [[0, 0, 1], [90, 1, 0], [180, 0, -1], [270, -1, 0], [45, Math.SQRT1_2, Math.SQRT1_2]]) {
      const v: ViewState = { ...defaultView(box), azimuth: bearing, elevation: 0 };
      const e = eyeOf(v);
      expect((e[0] - v.target[0]) / v.distance).toBeCloseTo(dx, 9);
      expect((e[1] - v.target[1]) / v.distance).toBeCloseTo(dy, 9);
    }
  });

  it("pans so that the point on the target plane under the cursor follows the drag", () => {
    const v: ViewState = { ...defaultView(box), azimuth: 80, elevation: 40 };
    const heightPx = 600;
    const aspect = 1.5;
    const target = vec3.fromValues(...v.target);
    const p = pan(v, 30, -20, heightPx);
    const [nx, ny] = project(p, aspect, target);
    // NDC per pixel is 2 / height vertically; x uses the same pixel size scaled by aspect
    expect(nx * (heightPx * aspect) / 2).toBeCloseTo(30, 6);
    expect(ny * heightPx / 2).toBeCloseTo(20, 6);
  });

  it("zooms by a factor within limits", () => {
    const v = defaultView(box);
    expect(zoom(v, 0.5).distance).toBeCloseTo(v.distance / 2, 9);
    expect(zoom(v, 1e-9).distance).toBeGreaterThan(0);
    expect(zoom(v, 10, 1000).distance).toBe(1000);
  });

  it("maps pixel centres to NDC with +y up", () => {
    expect(pixelToNdc(0, 0, 100, 50)).toEqual([-0.99, 0.98]);
    expect(pixelToNdc(99, 49, 100, 50)).toEqual([0.99, -0.98]);
  });

  it("describes itself as the headless renderer's CAMERA.json", () => {
    const v = defaultView(box);
    const c = cameraJson(v) as { eye: number[]; target: number[]; fovy_deg: number; projection: string };
    expect(c.projection).toBe("perspective");
    expect(c.fovy_deg).toBe(45);
    const o = cameraJson({ ...v, projection: "orthographic" }) as { ortho_height: number };
    expect(o.ortho_height).toBeCloseTo(2 * v.distance * Math.tan(Math.PI / 8), 9);
    expect(mat4).toBeDefined();
  });
});
