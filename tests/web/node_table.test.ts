/**
 * The viewer's node table and page max chains (web/src/stream/node_table.ts) against the headless
 * host's packing (server/headless/stream_render.py build_cut, leaf_max, max_chain) on the same
 * cuts: the venv's Python builds its table from the same integer page formula and prints it, and
 * every float of the table and of each page's chain must be equal.
 */
import { spawnSync } from "node:child_process";
import { existsSync } from "node:fs";
import { join, resolve } from "node:path";
import { describe, expect, it } from "vitest";
import {
  buildNodeTable,
  gpuPage,
  leafMax,
  maxChain,
  neighbourKey,
  NODE_FIELDS,
  seamSamples,
  VOID,
  type DrawnPage,
} from "../../web/src/stream/node_table";
import { children, nodeKey, parseKey, pyramidFromTileJson, roots } from "../../web/src/stream/quadtree";
import type { Surface } from "../../web/src/settings";

const REPO = resolve(__dirname, "../..");
const PYTHON = join(REPO, ".venv", "bin", "python");
const TJ = { bounds: [-122.3, 37.0, -122.1, 37.15], minzoom: 12, maxzoom: 14, tileSize: 16 };
const P = pyramidFromTileJson(TJ);
const T = P.tileSize;
const SCALE = 0.37;

/** A page in metres (row 0 north, NaN void): an exact pattern of the sample, a per-page offset (so a
 * neighbour's edge may top a page's own maximum), some voids. */
function metres(key: string): Float32Array {
  const [z, x, y] = parseKey(key);
  const h = new Float32Array(T * T);
  for (let r = 0; r < T; r++)
    for (let j = 0; j < T; j++) {
      const v = (j * 7 + r * 13 + z * 31 + x * 3 + y * 5) % 97;
      h[r * T + j] = (j * r + x + y) % 41 === 3 ? NaN : v * 0.5 - 10 + ((x * 17 + y * 29 + z * 11) % 23) * 3;
    }
  return h;
}

const PY = `
import json, sys
import numpy as np
from server.headless.stream_render import build_cut, leaf_max, max_chain, pyramid_from_tilejson
a = json.load(sys.stdin)
p = pyramid_from_tilejson(a["tilejson"])
T = p.tile_size
def page(z, x, y):
    r, j = np.mgrid[0:T, 0:T]
    v = ((j * 7 + r * 13 + z * 31 + x * 3 + y * 5) % 97).astype(np.float64) * 0.5 - 10 + ((x * 17 + y * 29 + z * 11) % 23) * 3
    v[(j * r + x + y) % 41 == 3] = np.nan
    return v.astype(np.float32)
drawn = [tuple(d) for d in a["drawn"]]
cut = build_cut(p, drawn, page, a["surface"], scale=a["scale"], wrap=a["wrap"])
chains = [[lv.ravel().tolist() for lv in [leaf_max(cut, i)] + max_chain(leaf_max(cut, i))] for i in range(len(drawn))]
print(json.dumps({"nodes": ["/".join(map(str, n)) for n in cut.nodes], "table": cut.table.ravel().tolist(),
                  "chains": chains, "z_top": cut.z_top}))
`;

function python(drawn: DrawnPage[], surface: Surface, wrap = false) {
  const input = JSON.stringify({ tilejson: TJ, drawn: drawn.map((d) => [d.z, d.x, d.y]), surface, scale: SCALE, wrap });
  const r = spawnSync(PYTHON, ["-c", PY], { cwd: REPO, input, encoding: "utf8", maxBuffer: 1 << 28 });
  if (r.status !== 0) throw new Error(`python: ${r.stderr}`);
  return JSON.parse(r.stdout) as { nodes: string[]; table: number[]; chains: number[][][]; z_top: number };
}

/** A three-level cut: the first root refined, its first child refined again, every other node whole. */
function mixedCut(): DrawnPage[] {
  const out: [number, number, number][] = [];
  const rs = roots(P);
  rs.forEach(([z, x, y], i) => {
    if (i > 0) return void out.push([z, x, y]);
    children(P, z, x, y).forEach(([cz, cx, cy], k) => {
      if (k > 0) out.push([cz, cx, cy]);
      else out.push(...children(P, cz, cx, cy));
    });
  });
  return out.map(([z, x, y], layer) => ({ z, x, y, layer }));
}

/** Every tile of the max zoom (a one-level cut: same-zoom pages meet across the window's seams). */
function oneLevel(): DrawnPage[] {
  const r = P.ranges[P.maxzoom - P.minzoom];
  const out: DrawnPage[] = [];
  for (let y = r.y0; y <= r.y1; y++) for (let x = r.x0; x <= r.x1; x++) out.push({ z: P.maxzoom, x, y, layer: out.length });
  return out;
}

describe("node table: the viewer packs a cut exactly as the headless host does", () => {
  it("needs the venv's Python", () => expect(existsSync(PYTHON), `${PYTHON} (make setup)`).toBe(true));

  const cases = [
    ["voxel", false, "a three-level cut"],
    ["bilinear", false, "a three-level cut"],
    ["voxel", true, "a three-level cut"],
    ["bilinear", true, "a three-level cut"],
    ["bilinear", true, "one level (the seams' samples from the opposite edges)"],
  ] as const;
  for (const [surface, wrap, what] of cases) {
    it(`packs the same table and max chains on ${what} (${surface}${wrap ? ", wrap" : ""})`, () => {
      const one = what.startsWith("one");
      const drawn = one ? oneLevel() : mixedCut();
      if (!one) expect(new Set(drawn.map((d) => d.z)).size).toBeGreaterThanOrEqual(2);
      const gpu = new Map(drawn.map((d) => [nodeKey(d.z, d.x, d.y), gpuPage(metres(nodeKey(d.z, d.x, d.y)), T, SCALE)]));
      const ts = buildNodeTable(P, drawn, (k) => gpu.get(k)!, surface, new Map(), 1, wrap);
      const py = python(drawn, surface, wrap);
      if (one) {
        // the seam's samples come from the opposite edge: some bounds differ from the plain table's
        const plain = buildNodeTable(P, drawn, (k) => gpu.get(k)!, surface);
        expect(plain.data).not.toEqual(ts.data);
      }
      expect(ts.nodes).toEqual(py.nodes);
      expect(ts.data.length).toBe(py.table.length);
      expect(ts.nodes.length * NODE_FIELDS * 4).toBe(ts.data.length);
      const f32 = Float32Array.from(py.table);
      const bad = [...ts.data.keys()].filter((i) => ts.data[i] !== f32[i]);
      expect(bad.slice(0, 5).map((i) => [i, ts.data[i], f32[i]])).toEqual([]);
      expect(ts.top).toBe(f32[4]);
      // each drawn page's leaf values and chain, with the drawn neighbours as the table has them
      drawn.forEach((d, i) => {
        const at = (dx: number, dq: number) => gpu.get(neighbourKey(P, d.z, d.x, d.y, dx, dq, wrap)) ?? null;
        const seam = seamSamples(P, d.z, d.x, d.y, (k) => gpu.get(k), surface, wrap);
        const leaf = leafMax(gpu.get(nodeKey(d.z, d.x, d.y))!, T, surface, at(1, 0), at(0, 1), at(1, 1), seam);
        const levels = [leaf, ...maxChain(leaf, T)];
        expect(levels.length).toBe(py.chains[i].length);
        levels.forEach((lv, k) => {
          const want = Float32Array.from(py.chains[i][k].map((v) => (Number.isNaN(v) ? VOID : v)));
          expect(lv, `page ${i} level ${k}`).toEqual(want);
        });
      });
    }, 60_000); // a Python process and a one-level table: seconds on the shared box
  }

  it("pages kept in metres with the scale given give the same table as pages scaled first", () => {
    const drawn = mixedCut();
    const scaled = new Map(drawn.map((d) => [nodeKey(d.z, d.x, d.y), gpuPage(metres(nodeKey(d.z, d.x, d.y)), T, SCALE)]));
    const raw = new Map(drawn.map((d) => [nodeKey(d.z, d.x, d.y), gpuPage(metres(nodeKey(d.z, d.x, d.y)), T, 1)]));
    for (const surface of ["voxel", "bilinear"] as const) {
      const a = buildNodeTable(P, drawn, (k) => scaled.get(k)!, surface);
      const b = buildNodeTable(P, drawn, (k) => raw.get(k)!, surface, undefined, SCALE);
      expect(b.data).toEqual(a.data);
    }
  });

  it("a cache of page block maxima gives the same table on a rebuild", () => {
    const drawn = mixedCut();
    const gpu = new Map(drawn.map((d) => [nodeKey(d.z, d.x, d.y), gpuPage(metres(nodeKey(d.z, d.x, d.y)), T, SCALE)]));
    const cache = new Map<string, number>();
    const a = buildNodeTable(P, drawn, (k) => gpu.get(k)!, "bilinear", cache);
    const b = buildNodeTable(P, drawn, (k) => gpu.get(k)!, "bilinear", cache);
    expect(cache.size).toBe(drawn.length);
    expect(b.data).toEqual(a.data);
  });

  it("refuses a node drawn with one of its ancestors, naming it", () => {
    const [z, x, y] = roots(P)[0];
    const [c] = children(P, z, x, y);
    const pg = new Float32Array(T * T);
    expect(() => buildNodeTable(P, [{ z, x, y, layer: 0 }, { z: c[0], x: c[1], y: c[2], layer: 1 }], () => pg, "voxel")).toThrow(
      new RegExp(`drawn node ${z}/${x}/${y} is an ancestor`),
    );
  });
});
