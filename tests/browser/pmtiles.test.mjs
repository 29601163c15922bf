// Issue 14 item 5 in Chromium: a page on another origin reads a dataset's PMTiles archives straight
// from a `heightcast serve --tile-format pmtiles` server with the real `pmtiles` npm package (its
// FetchSource: HTTP Range requests, CORS), and gets, for every tile the set has, the bytes the
// server's XYZ tile routes serve; and a MapLibre GL map on that page, its raster-dem source a
// `pmtiles://` URL of the server's archive (the pmtiles Protocol), shows terrain whose elevation at
// the set's highest sample matches the height the server's own Terrarium tile gives there.
import assert from "node:assert/strict";
import { existsSync, readFileSync } from "node:fs";
import { createServer } from "node:http";
import { join } from "node:path";
import { after, before, test } from "node:test";
import { launchBrowser, partsPresent, REPO, require, startServer, TEST_DATA, TOKEN, watchConsole } from "./harness.mjs";

const PMTILES_JS = join(REPO, "node_modules", "pmtiles", "dist", "pmtiles.js");
const MAPLIBRE_DIST = join(REPO, "node_modules", "maplibre-gl", "dist");
const DEM = join(TEST_DATA, "San_Fran_North.dem");

let server = null; // { url, stop }
let page = null; // { url, close }: the other origin
let browser = null;
let dataset = null;

function listen(handler) {
  return new Promise((ok) => {
    const s = createServer(handler);
    s.listen(0, "127.0.0.1", () => ok(s));
  });
}

/** `heightcast serve --tile-format pmtiles` without samples, ready once its catalogue answers. */
function startArchiveServer() {
  return startServer({
    samples: [],
    timeoutMs: 60000,
    extraArgs: ["--no-samples", "--tile-format", "pmtiles", "--log-level", "warning"],
  });
}

const parts = partsPresent();
const present = parts.chromium && parts.heightcast && existsSync(PMTILES_JS) && existsSync(DEM);

before(async () => {
  if (!present) return;
  server = await startArchiveServer();
  const up = await fetch(`${server.url}/api/datasets?filename=San_Fran_North.dem`, {
    method: "POST", body: readFileSync(DEM), headers: { Authorization: `Bearer ${TOKEN}`, "Content-Type": "application/octet-stream" },
  });
  const body = await up.text();
  assert.equal(up.status, 202, body);
  const { job_id, url } = JSON.parse(body);
  const deadline = Date.now() + 120000;
  for (;;) {
    const job = await (await fetch(`${server.url}/api/jobs/${job_id}`, { headers: { Authorization: `Bearer ${TOKEN}` } })).json();
    if (job.state === "done") break;
    assert.notEqual(job.state, "failed", JSON.stringify(job));
    assert.ok(Date.now() < deadline, "the ingest did not finish");
    await new Promise((r) => setTimeout(r, 200));
  }
  dataset = await (await fetch(`${server.url}${url}`)).json();
  const js = readFileSync(PMTILES_JS);
  const other = await listen((req, res) => {
    const lib = /^\/maplibre\/(maplibre-gl[a-z-]*\.(mjs|css))$/.exec(req.url.split("?")[0]); // the worker is asked with ?v=
    if (req.url === "/pmtiles.js") {
      res.writeHead(200, { "Content-Type": "text/javascript" });
      res.end(js);
    } else if (lib && existsSync(join(MAPLIBRE_DIST, lib[1]))) {
      res.writeHead(200, { "Content-Type": lib[2] === "css" ? "text/css" : "text/javascript" });
      res.end(readFileSync(join(MAPLIBRE_DIST, lib[1])));
    } else {
      res.writeHead(200, { "Content-Type": "text/html" });
      res.end("<!doctype html><title>another origin</title><script src=/pmtiles.js></script>");
    }
  });
  page = { url: `http://localhost:${other.address().port}`, close: () => new Promise((r) => other.close(r)) };
  browser = await launchBrowser();
});

after(async () => {
  await browser?.close();
  await page?.close();
  await server?.stop();
});

test("the pmtiles npm package in Chromium reads the served archives from another origin", async (t) => {
  if (!require(t, present, `needs chromium, the venv's heightcast, ${PMTILES_JS} and ${DEM}`)) return;
  assert.equal(dataset.tile_format, "pmtiles");
  const ranges = await (await fetch(`${server.url}${dataset.url}/ranges.json`)).json();
  const tiles = Object.keys(ranges.ranges).map((k) => k.split("/").map(Number));
  assert.ok(tiles.length > 10, `${tiles.length} tiles`);
  const tj = await (await fetch(`${server.url}${dataset.url}/tilejson.json`)).json();

  const p = await browser.context.newPage();
  const watch = watchConsole(p);
  const ranged = [];
  p.on("request", (r) => {
    if (r.url().endsWith(".pmtiles")) ranged.push(r.headers().range ?? "none");
  });
  await p.goto(page.url);
  assert.notEqual(new URL(page.url).origin, new URL(server.url).origin);
  const out = await p.evaluate(async ({ base, tiles }) => {
    const result = { layers: {} };
    for (const [layer, name] of [["height", "tiles.pmtiles"], ["color", "tiles.color.pmtiles"]]) {
      const archive = new pmtiles.PMTiles(`${base}/${name}`);
      const header = await archive.getHeader();
      const metadata = await archive.getMetadata();
      let same = 0;
      const differ = [];
      for (const [z, x, y] of tiles) {
        const got = await archive.getZxy(z, x, y);
        const want = new Uint8Array(await (await fetch(`${base}/${layer}/${z}/${x}/${y}.png`)).arrayBuffer());
        const bytes = got ? new Uint8Array(got.data) : null;
        if (bytes && bytes.length === want.length && bytes.every((v, i) => v === want[i])) same += 1;
        else differ.push(`${z}/${x}/${y}`);
      }
      result.layers[layer] = { minZoom: header.minZoom, maxZoom: header.maxZoom, tileType: header.tileType,
                               layer: metadata.heightcast?.layer, encoding: metadata.encoding ?? null, same, differ };
    }
    return result;
  }, { base: `${server.url}${dataset.url}`, tiles });
  for (const layer of ["height", "color"]) {
    const l = out.layers[layer];
    assert.deepEqual(l.differ, [], `${layer}: tiles that differ`);
    assert.equal(l.same, tiles.length);
    assert.equal(l.layer, layer);
    assert.equal(l.minZoom, tj.minzoom);
    assert.equal(l.maxZoom, tj.maxzoom);
    assert.equal(l.tileType, 2, "png"); // TileType.Png
  }
  assert.equal(out.layers.height.encoding, "terrarium");
  assert.ok(ranged.length > 2 && ranged.every((r) => /^bytes=\d+-\d+$/.test(r)), `every archive read is one range: ${ranged}`);
  assert.deepEqual(watch.errors, [], "no console errors (a CORS refusal would be one)");
  await p.close();
});

test("a MapLibre raster-dem source over pmtiles:// shows the archive's terrain", async (t) => {
  if (!require(t, present && existsSync(join(MAPLIBRE_DIST, "maplibre-gl.mjs")), "needs maplibre-gl in node_modules")) return;
  const tj = await (await fetch(`${server.url}${dataset.url}/tilejson.json`)).json();
  const p = await browser.context.newPage();
  const watch = watchConsole(p);
  const archiveReads = [];
  p.on("request", (r) => {
    if (r.url().endsWith("/tiles.pmtiles")) archiveReads.push(r.headers().range ?? "none");
  });
  await p.goto(page.url);
  const out = await p.evaluate(async ({ base, tj }) => {
    const { Map, addProtocol } = await import("/maplibre/maplibre-gl.mjs");
    const z = tj.maxzoom;
    // the reference: the server's own height tile at the set's centre, decoded here (Terrarium)
    const n = 2 ** z;
    const [lon0, lat0] = tj.center;
    const tx = Math.floor(((lon0 + 180) / 360) * n);
    const ty = Math.floor(((1 - Math.asinh(Math.tan((lat0 * Math.PI) / 180)) / Math.PI) / 2) * n);
    const png = await (await fetch(`${base}/height/${z}/${tx}/${ty}.png`)).blob();
    const bmp = await createImageBitmap(png, { colorSpaceConversion: "none", premultiplyAlpha: "none" });
    const c = new OffscreenCanvas(256, 256).getContext("2d");
    c.drawImage(bmp, 0, 0);
    const px = c.getImageData(0, 0, 256, 256).data;
    let best = -Infinity, bi = 0;
    for (let i = 0; i < 256 * 256; i++) {
      const h = px[4 * i] * 256 + px[4 * i + 1] + px[4 * i + 2] / 256 - 32768;
      if (h > best) [best, bi] = [h, i];
    }
    const fx = (tx + ((bi % 256) + 0.5) / 256) / n;
    const fy = (ty + (Math.floor(bi / 256) + 0.5) / 256) / n;
    const at = [fx * 360 - 180, (Math.atan(Math.sinh(Math.PI * (1 - 2 * fy))) * 180) / Math.PI];

    const protocol = new pmtiles.Protocol();
    addProtocol("pmtiles", protocol.tile);
    const div = document.createElement("div");
    div.style.cssText = "width:400px;height:300px";
    document.body.appendChild(div);
    const errors = [];
    const map = new Map({
      container: div, center: at, zoom: z, attributionControl: false,
      style: { version: 8, sources: { dem: { type: "raster-dem", url: `pmtiles://${base}/tiles.pmtiles`, encoding: "terrarium" } },
               layers: [{ id: "shade", type: "hillshade", source: "dem" }], terrain: { source: "dem", exaggeration: 1 } },
    });
    map.on("error", (e) => errors.push(String(e.error?.message ?? e)));
    await new Promise((ok, fail) => {
      const timer = setTimeout(() => fail(new Error(`no idle map within 60 s: ${errors}`)), 60000);
      map.once("idle", () => { clearTimeout(timer); ok(); });
    });
    const src = map.getSource("dem");
    return { reference: best, elevation: map.queryTerrainElevation(at), loaded: map.isSourceLoaded("dem"),
             srcMaxzoom: src.maxzoom, srcMinzoom: src.minzoom, errors };
  }, { base: `${server.url}${dataset.url}`, tj });
  t.diagnostic(`terrain ${out.elevation} m, tile ${out.reference} m, ${archiveReads.length} range reads`);
  assert.deepEqual(out.errors, [], "map errors");
  assert.ok(out.loaded, "the raster-dem source loaded");
  assert.equal(out.srcMaxzoom, tj.maxzoom, "the source's zooms come from the archive's header");
  assert.equal(out.srcMinzoom, tj.minzoom);
  assert.ok(out.reference > 50, `the highest sample of the centre tile is a hill: ${out.reference} m`);
  assert.ok(Math.abs(out.elevation - out.reference) < 0.1 * out.reference + 5,
    `terrain elevation ${out.elevation} m vs the tile's ${out.reference} m`);
  assert.ok(archiveReads.length > 2 && archiveReads.every((r) => /^bytes=\d+-\d+$/.test(r)), `${archiveReads}`);
  assert.deepEqual(watch.errors, [], "no console errors");
  await p.close();
});
