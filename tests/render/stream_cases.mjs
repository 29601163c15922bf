// The TypeScript side of tests/render/test_stream_residency.py: runs web/src/stream's Residency and
// hash.ts's v= reader on the cases given as JSON on stdin and prints what they give as JSON on
// stdout. Loaded through Vite's module runner (runnerImport), so the TypeScript sources run as the
// viewer's build would run them; nothing here re-implements their rules.
//
// stdin: { tilejson, min, max, ranges?: {"z/x/y": [lo, hi] metres}, hashes: [string],
//          cases: [{ budgetMB, sse, exaggeration, maxRequests?, strict?, rangesUpFront?, width, height,
//                    steps: [{ v?: string, ortho?: bool, frame?: ViewState, updates?: number }] }] }
// stdout: { hashes: [GeoView | null], frames: [ViewState | null], cases: [{ steps: [...] }] }
import { readFileSync } from "node:fs";
import { fileURLToPath } from "node:url";
import { runnerImport } from "vite";

const root = fileURLToPath(new URL("../../", import.meta.url));
const load = async (p) => (await runnerImport(root + p)).module;
const [hash, frames, quadtree, residency, view] = await Promise.all(
  ["web/src/hash.ts", "web/src/frames.ts", "web/src/stream/quadtree.ts", "web/src/stream/residency.ts", "web/src/stream/view.ts"].map(load),
);

const input = JSON.parse(readFileSync(0, "utf8"));
const P = quadtree.pyramidFromTileJson(input.tilejson);

function frameOf(exaggeration) {
  return { win: P.win, metresPerTexel: P.metresPerTexel, exaggeration, surface: "voxel" };
}

function geoView(v, ortho) {
  return hash.parseHash(`#v=${v}${ortho ? "&p=o" : ""}`).view;
}

const out = { pyramid: { win: P.win, metresPerTexel: P.metresPerTexel, ranges: P.ranges }, hashes: [], frames: [], cases: [] };
for (const h of input.hashes) {
  const g = geoView(h.v, h.ortho);
  out.hashes.push(g);
  out.frames.push(g ? frames.viewFromGeo(g, frameOf(1)) : null);
}

const keys = (ns) => ns.map((n) => n.key);
for (const c of input.cases) {
  const scale = c.exaggeration / P.metresPerTexel;
  const HR = [input.min * scale, input.max * scale];
  const box = { width: P.win.width, height: P.win.height, zmin: HR[0], zmax: HR[1] };
  const r = new residency.Residency(P, { heightRange: HR, budgetMB: c.budgetMB, sse: c.sse, maxRequests: c.maxRequests ?? Infinity });
  const rangeOf = (key) => {
    const m = input.ranges?.[key];
    return m ? [m[0] * scale, m[1] * scale] : undefined;
  };
  // rangesUpFront: every range set before the first update (the headless select()); else each on landed
  if (c.rangesUpFront) for (const key of Object.keys(input.ranges ?? {})) r.setSubtreeRange(key, rangeOf(key));
  const landedRange = (key) => (c.rangesUpFront ? undefined : rangeOf(key));
  const steps = [];
  for (const s of c.steps) {
    const v = s.frame ?? frames.viewFromGeo(geoView(s.v, s.ortho), frameOf(c.exaggeration));
    const cam = view.streamCamera(v, c.width, c.height, box, [0, 0], c.strict ?? false);
    const trace = [];
    let u = r.update(cam);
    let peak = u.residentBytes + u.pendingBytes;
    for (let i = 1; i < (s.updates ?? 10000) && u.queue.length > 0; i++) {
      trace.push({ queue: keys(u.queue), evict: u.evict });
      for (const n of u.queue) r.landed(n.key, landedRange(n.key));
      u = r.update(cam);
      peak = Math.max(peak, u.residentBytes + u.pendingBytes);
    }
    trace.push({ queue: keys(u.queue), evict: u.evict });
    steps.push({
      trace,
      wanted: keys(u.wanted),
      drawn: keys(u.drawn),
      needed: u.needed,
      resident: r.residentKeys().sort(),
      pending: r.pendingKeys().sort(),
      residentBytes: u.residentBytes,
      pendingBytes: u.pendingBytes,
      peakBytes: peak,
      complete: u.complete,
      holes: u.holes,
      texelPx: u.drawn.map((n) => (Number.isFinite(n.texelPx) ? n.texelPx : String(n.texelPx))), // JSON has no Infinity
      eye: cam.eye,
      viewProj: Array.from(cam.viewProj),
      pixelScale: cam.pixelScale,
    });
  }
  out.cases.push({ steps });
}
process.stdout.write(JSON.stringify(out));
