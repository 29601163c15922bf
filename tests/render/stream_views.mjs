// The viewer's default (fitted) view of a tile set as the URL hash's v= value, computed by the
// viewer's own TypeScript (camera.ts defaultView + fitView, frames.ts viewToGeo, hash.ts
// formatHash) through Vite's module runner, so the benchmarks and the big-set test use the view a
// shared link of the viewer's default view would carry (10 significant digits, as hash.ts writes).
//
// stdin: { tilejson, min, max (metres: the set's metadata), sizes: [[width, height], ...] }
// stdout: { views: [{ width, height, v, frame: ViewState (streaming frame, max-zoom texels) }] }
import { readFileSync } from "node:fs";
import { fileURLToPath } from "node:url";
import { runnerImport } from "vite";

const root = fileURLToPath(new URL("../../", import.meta.url));
const load = async (p) => (await runnerImport(root + p)).module;
const [camera, frames, hash, quadtree, settings] = await Promise.all(
  ["web/src/camera.ts", "web/src/frames.ts", "web/src/hash.ts", "web/src/stream/quadtree.ts", "web/src/settings.ts"].map(load),
);

const input = JSON.parse(readFileSync(0, "utf8"));
const P = quadtree.pyramidFromTileJson(input.tilejson);
const frame = { win: P.win, metresPerTexel: P.metresPerTexel, exaggeration: 1, surface: "voxel" };
const box = frames.sceneBox(frame, input.min, input.max);
const views = input.sizes.map(([width, height]) => {
  const v = camera.defaultView(box, { aspect: width / height, visible: { x0: -1, x1: 1, y0: -1, y1: 1 } });
  const h = hash.formatHash({ dataset: null, view: frames.viewToGeo(v, frame), settings: settings.defaultSettings() });
  const m = /v=([^&]*)/.exec(h);
  return { width, height, v: m[1], frame: v };
});
process.stdout.write(JSON.stringify({ views }));
