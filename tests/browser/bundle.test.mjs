// The production bundle: the test hook (web/src/test_hook.ts, `window.__heightcast`) is a chunk
// of its own that the page's main script only imports when the query says ?testhook=1. Built
// here by the real Vite build into a temporary folder; no browser needed.
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { mkdtempSync, readdirSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { test } from "node:test";
import { REPO } from "./harness.mjs";

/** Strings only the hook's code holds (its global, its read-backs). */
const HOOK_MARKERS = ["__heightcast", "renderStream", "chainTop", "screenshotSize"];

test("the production main chunk holds none of the test hook's code; the hook is a chunk loaded on ?testhook=1", () => {
  const out = mkdtempSync(join(tmpdir(), "heightcast-bundle-"));
  try {
    const r = spawnSync(process.execPath, [join(REPO, "node_modules", "vite", "bin", "vite.js"), "build", "--logLevel", "error", "--outDir", out, "--emptyOutDir"], {
      cwd: REPO,
      encoding: "utf8",
    });
    assert.equal(r.status, 0, `vite build: ${r.stderr || r.stdout}`);
    const html = readFileSync(join(out, "index.html"), "utf8");
    const scripts = [...html.matchAll(/<script\b[^>]*\bsrc="\/([^"]+)"/g)].map((m) => m[1]);
    assert.equal(scripts.length, 1, `one module script in index.html: ${scripts}`);
    assert.doesNotMatch(html, /test_hook/, "index.html neither loads nor preloads the hook");
    const main = readFileSync(join(out, scripts[0]), "utf8");
    for (const s of HOOK_MARKERS) assert.ok(!main.includes(s), `the main chunk ${scripts[0]} contains ${s}`);
    // the hook is there, in its own chunk, and the main chunk imports it by name only behind the flag
    const assets = readdirSync(join(out, "assets"));
    const hooks = assets.filter((f) => /^test_hook-.*\.js$/.test(f));
    assert.equal(hooks.length, 1, `one test_hook chunk among ${assets}`);
    const hook = readFileSync(join(out, "assets", hooks[0]), "utf8");
    for (const s of HOOK_MARKERS) assert.ok(hook.includes(s), `the hook chunk contains ${s}`);
    assert.ok(main.includes(hooks[0]), "the main chunk can import the hook chunk");
    assert.ok(main.includes("testhook"), "behind the ?testhook query flag");
  } finally {
    rmSync(out, { recursive: true, force: true });
  }
});
