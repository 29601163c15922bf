/**
 * Imagery at its own resolution, the viewer's CPU half (docs/imagery.md): the colour mips
 * (web/src/stream/colour_mips.ts), the budget with refinement layers (stream/budget.ts), the colour
 * node table and the height table's field 7 (stream/node_table.ts) and the refinement selection
 * (stream/imagery.ts), each against the headless host's Python on the same inputs (the venv's
 * Python prints its numbers; every value must be equal), or against B2's committed fixture.
 */
import { spawnSync } from "node:child_process";
import { existsSync, readFileSync } from "node:fs";
import { join, resolve } from "node:path";
import { describe, expect, it } from "vitest";
import { bytesPerPage, colourLayerBytes, pageLayers } from "../../web/src/stream/budget";
import { colourMips } from "../../web/src/stream/colour_mips";
import { refineColour, refinementChildren } from "../../web/src/stream/imagery";
import { buildColourTable, buildNodeTable, COLOUR_NODE_FIELDS, gpuPage, NODE_FIELDS, type DrawnPage } from "../../web/src/stream/node_table";
import { children, nodeKey, parseKey, pyramidFromTileJson, roots } from "../../web/src/stream/quadtree";
import { streamCamera } from "../../web/src/stream/view";
import { prng } from "./prng";

const REPO = resolve(__dirname, "../..");
const PYTHON = join(REPO, ".venv", "bin", "python");
const TJ = { bounds: [-122.3, 37.0, -122.1, 37.15], minzoom: 12, maxzoom: 14, tileSize: 16, color_tiles: ["c/{z}/{x}/{y}.png"], color_maxzoom: 16 };
const P = pyramidFromTileJson(TJ);

function python(code: string, input: unknown): any {
  const r = spawnSync(PYTHON, ["-c", code], { cwd: REPO, input: JSON.stringify(input), encoding: "utf8", maxBuffer: 1 << 28 });
  if (r.status !== 0) throw new Error(`python: ${r.stderr}`);
  return JSON.parse(r.stdout);
}

describe("colour mips", () => {
  it("needs the venv's Python", () => expect(existsSync(PYTHON), `${PYTHON} (make setup)`).toBe(true));

  it("round the 2 x 2 mean ((a + b + c + d + 2) >> 2, alpha too) exactly as stream_render.colour_mips", () => {
    const T = 32;
    const rnd = prng(15);
    const rgba = Uint8Array.from({ length: T * T * 4 }, () => Math.floor(rnd() * 256));
    const ts = colourMips(rgba, T);
    expect(ts.map((l) => l.length)).toEqual([16, 8, 4, 2, 1].map((s) => s * s * 4));
    // one texel by hand: level 1 (0, 0) from level 0's (0,0), (1,0), (0,1), (1,1)
    const at = (j: number, q: number, c: number) => rgba[(q * T + j) * 4 + c];
    for (let c = 0; c < 4; c++) expect(ts[0][c]).toBe((at(0, 0, c) + at(1, 0, c) + at(0, 1, c) + at(1, 1, c) + 2) >> 2);
    const py = python(
      `import json, sys
import numpy as np
from server.headless.stream_render import colour_mips
a = json.load(sys.stdin)
T = a["T"]
lv = colour_mips(np.array(a["rgba"], np.uint8).reshape(T, T, 4))
print(json.dumps([l.ravel().tolist() for l in lv]))`,
      { T, rgba: [...rgba] },
    ) as number[][];
    expect(py.length).toBe(ts.length + 1); // Python's level 0 is the input
    expect(py[0]).toEqual([...rgba]);
    ts.forEach((l, k) => expect([...l], `level ${k + 1}`).toEqual(py[k + 1]));
    expect(() => colourMips(rgba, 24)).toThrow(/power of two, got 24/);
    expect(() => colourMips(rgba.subarray(4), T)).toThrow(/4092 bytes, not 4096/);
  });
});

describe("budget with the colour mips and refinement layers", () => {
  it("costs 699,048 B a 256 page and 349,524 B a refinement layer, and splits L and E as budget.py layers_for", () => {
    expect(bytesPerPage(256)).toBe(699048);
    expect(bytesPerPage(256, { colour: false })).toBe(349524);
    expect(colourLayerBytes(256)).toBe(349524);
    const cases: [number, number, boolean, number][] = [[192, 256, false, Infinity], [192, 256, true, Infinity], [192, 256, true, 256], [300, 256, false, 256], [7.5, 64, true, 2048], [1, 16, true, 9]];
    const ts = cases.map(([mb, t, fine, max]) => {
      const l = pageLayers(mb, t, fine, max);
      return [l.pages, l.extra];
    });
    const py = python(
      `import json, sys, math
from server.headless.stream.budget import layers_for
print(json.dumps([list(layers_for(mb, t, True, fine, math.inf if mx is None else mx)) for mb, t, fine, mx in json.load(sys.stdin)]))`,
      cases.map(([mb, t, fine, max]) => [mb, t, fine, Number.isFinite(max) ? max : null]),
    );
    expect(ts).toEqual(py);
    expect(ts[1]).toEqual([192, 192]); // 192 MiB at T = 256: L = E = 192
    expect(pageLayers(192, 256, true, 256).cappedBy).toMatch(/MAX_ARRAY_TEXTURE_LAYERS 256/);
  });
});

/** The mixed cut of node_table.test.ts: the first root refined twice, the rest whole (layer = index). */
function mixedCut(): DrawnPage[] {
  const out: [number, number, number][] = [];
  roots(P).forEach(([z, x, y], i) => {
    if (i > 0) return void out.push([z, x, y]);
    children(P, z, x, y).forEach(([cz, cx, cy], k) => {
      if (k > 0) out.push([cz, cx, cy]);
      else out.push(...children(P, cz, cx, cy));
    });
  });
  return out.map(([z, x, y], layer) => ({ z, x, y, layer }));
}

/** Refinement tiles over the Zh nodes of `drawn`: some with all four children, some with two, and grandchildren under some. */
function refinements(drawn: DrawnPage[]): [number, number, number][] {
  const out: [number, number, number][] = [];
  drawn.filter((d) => d.z === P.maxzoom).forEach((d, i) => {
    const kids = refinementChildren(P, d.z, d.x, d.y);
    const take = i % 3 === 0 ? kids : i % 3 === 1 ? kids.slice(0, 2) : [];
    out.push(...take);
    if (i % 2 === 0 && take.length > 0) out.push(...refinementChildren(P, ...take[0]));
  });
  return out;
}

describe("colour node table: the viewer packs it exactly as stream_render.build_colour_table", () => {
  it("has the same nodes, layers, children and neighbours, and the height table's field 7 is the colour node", () => {
    const drawn = mixedCut();
    const refine = refinements(drawn);
    expect(new Set(refine.map((k) => k[0]))).toEqual(new Set([15, 16]));
    // refinement layers as a residency would give them: not in table order
    const layers = new Map(refine.map((k, i) => [nodeKey(...k), drawn.length + ((i * 7) % refine.length)] as [string, number]));
    const ts = buildColourTable(P, drawn, layers);
    const py = python(
      `import json, sys
from server.headless.stream_render import build_colour_table, pyramid_from_tilejson
a = json.load(sys.stdin)
p = pyramid_from_tilejson(a["tilejson"])
ref = [tuple(k) for k in a["refine"]]
t = build_colour_table(p, [tuple(d) for d in a["drawn"]], ref, layers={k: l for k, l in zip(ref, a["layers"])})
print(json.dumps({"nodes": ["/".join(map(str, n)) for n in t.nodes], "table": t.table.ravel().tolist()}))`,
      { tilejson: TJ, drawn: drawn.map((d) => [d.z, d.x, d.y]), refine, layers: refine.map((k) => layers.get(nodeKey(...k))) },
    ) as { nodes: string[]; table: number[] };
    expect(ts.nodes).toEqual(py.nodes);
    expect(ts.data.length).toBe(ts.nodes.length * COLOUR_NODE_FIELDS * 4);
    const f32 = Float32Array.from(py.table);
    const bad = [...ts.data.keys()].filter((i) => ts.data[i] !== f32[i]);
    expect(bad.slice(0, 5).map((i) => [i, ts.data[i], f32[i]])).toEqual([]);
    // some slots are absent (two-child refinements), some neighbours are found
    expect(ts.layers.filter((l) => l < 0).length).toBeGreaterThan(0);
    expect([...ts.data].filter((_, i) => i % 16 >= 8 && ts.data[i] >= drawn.length).length).toBeGreaterThan(0);

    // field 7 of the height table: drawn node i's colour node (i), −1 elsewhere and without colour
    const T = P.tileSize;
    const page = (k: string) => {
      const [z, x, y] = parseKey(k);
      return gpuPage(Float32Array.from({ length: T * T }, (_, i) => ((i * 7 + z + x + y) % 50) - 3), T, 1);
    };
    const index = new Map(drawn.map((d, i) => [nodeKey(d.z, d.x, d.y), i]));
    const h = buildNodeTable(P, drawn, page, "bilinear", undefined, 1, false, (k) => index.get(k));
    const f7 = (t: Float32Array, i: number) => t[i * NODE_FIELDS * 4 + 28];
    h.nodes.forEach((k, i) => expect(f7(h.data, i), k).toBe(index.get(k) ?? -1));
    const plain = buildNodeTable(P, drawn, page, "bilinear");
    plain.nodes.forEach((_, i) => expect(f7(plain.data, i)).toBe(-1));
  });
});

interface SelectionCase {
  name: string;
  tilejson: Record<string, unknown> & { bounds: number[]; minzoom: number; maxzoom: number };
  color_maxzoom: number;
  sse: number;
  capacity: number;
  camera: { eye: [number, number, number]; view_proj: number[]; projection: "perspective" | "orthographic"; pixel_scale: number; width: number; height: number };
  drawn: { key: string; z_range: [number, number] }[];
  expected: string[];
}

describe("refinement selection: refineColour as imagery.py refine_colour (tests/web/fixtures/imagery_selection.json)", () => {
  const fixture = JSON.parse(readFileSync(join(__dirname, "fixtures", "imagery_selection.json"), "utf-8")) as { cases: SelectionCase[] };
  it("has cases that refine to several zooms, stop at the capacity, and refine nothing", () => {
    const sizes = fixture.cases.map((c) => c.expected.length);
    expect(Math.max(...sizes)).toBeGreaterThan(40);
    expect(sizes).toContain(0);
    expect(fixture.cases.some((c) => new Set(c.expected.map((k) => k.split("/")[0])).size >= 2)).toBe(true);
  });
  for (const c of fixture.cases) {
    it(`chooses the same tiles in the same order: ${c.name} (${c.expected.length} tiles)`, () => {
      const p = pyramidFromTileJson(c.tilejson as never);
      expect(p.colourMaxzoom).toBe(c.color_maxzoom);
      const cam = { eye: c.camera.eye, viewProj: c.camera.view_proj, projection: c.camera.projection, pixelScale: c.camera.pixel_scale, width: c.camera.width, height: c.camera.height };
      const drawn = c.drawn.map((d) => {
        const [z, x, y] = parseKey(d.key);
        return { z, x, y, zRange: d.z_range };
      });
      const got = refineColour(p, drawn, cam, c.sse, c.capacity).map((k) => nodeKey(...k));
      expect(got).toEqual(c.expected);
      expect(got.length).toBeLessThanOrEqual(c.capacity);
    });
  }
  it("refuses a bad sse or capacity in one line naming it", () => {
    const c = fixture.cases[0];
    const p = pyramidFromTileJson(c.tilejson as never);
    const cam = streamCamera({ target: [0, 0, 0], distance: 10, azimuth: 0, elevation: 30, fovy: 45, projection: "perspective" }, 64, 48, { width: p.win.width, height: p.win.height, zmin: 0, zmax: 1 });
    expect(() => refineColour(p, [], cam, 0, 4)).toThrow(/sse must be a positive number of pixels, got 0/);
    expect(() => refineColour(p, [], cam, 1, 2.5)).toThrow(/capacity must be an integer >= 0, got 2.5/);
    expect(() => pyramidFromTileJson({ ...c.tilejson, color_maxzoom: c.tilejson.maxzoom + 7 } as never)).toThrow(/color_maxzoom must be an integer 14..20 .*got 21/);
  });
});
