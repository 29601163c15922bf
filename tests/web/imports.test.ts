import { readdirSync, readFileSync, statSync } from "node:fs";
import { dirname, join, relative, resolve } from "node:path";
import { describe, expect, it } from "vitest";

// The viewer's module graph, read from the sources: static value imports (`import type` is erased
// by the compiler and left out) and dynamic import()s, between files of web/src.
const SRC = resolve(__dirname, "../../web/src");

function files(dir: string): string[] {
  return readdirSync(dir).flatMap((f) => {
    const p = join(dir, f);
    return statSync(p).isDirectory() ? files(p) : /\.ts$/.test(f) && !f.endsWith(".d.ts") ? [p] : [];
  });
}

function resolveImport(from: string, spec: string): string | null {
  if (!spec.startsWith(".")) return null; // a package
  const base = resolve(dirname(from), spec.replace(/\?.*$/, ""));
  for (const p of [base, `${base}.ts`, join(base, "index.ts")]) {
    try {
      if (statSync(p).isFile() && p.endsWith(".ts")) return p;
    } catch {
      /* not this one */
    }
  }
  return null; // a stylesheet, a shader, a worker URL
}

const graph = new Map<string, { statics: string[]; dynamics: string[] }>();
for (const f of files(SRC)) {
  const text = readFileSync(f, "utf8");
  const statics: string[] = [];
  const dynamics: string[] = [];
  for (const m of text.matchAll(/^(?:import|export)\s+(type\s+)?(?:[^'";]*?\sfrom\s+)?["']([^"']+)["']/gm)) {
    const to = m[1] ? null : resolveImport(f, m[2]);
    if (to) statics.push(to);
  }
  for (const m of text.matchAll(/\bimport\(\s*["']([^"']+)["']\s*\)/g)) {
    const to = resolveImport(f, m[1]);
    if (to) dynamics.push(to);
  }
  graph.set(f, { statics, dynamics });
}
const name = (p: string) => relative(SRC, p);

describe("web/src's module graph", () => {
  it("reads the sources' imports", () => {
    expect(graph.size).toBeGreaterThan(20);
    expect(graph.get(join(SRC, "app.ts"))!.statics.map(name)).toContain("frames.ts");
  });

  it("has no import circles", () => {
    const cycles: string[] = [];
    const state = new Map<string, "open" | "done">();
    const stack: string[] = [];
    const visit = (f: string) => {
      state.set(f, "open");
      stack.push(f);
      for (const to of graph.get(f)?.statics ?? []) {
        if (state.get(to) === "open") cycles.push([...stack.slice(stack.indexOf(to)), to].map(name).join(" -> "));
        else if (!state.has(to)) visit(to);
      }
      stack.pop();
      state.set(f, "done");
    };
    for (const f of graph.keys()) if (!state.has(f)) visit(f);
    expect(cycles).toEqual([]);
  });

  it("reaches the test hook only through main.ts's dynamic import", () => {
    const hook = join(SRC, "test_hook.ts");
    const importers = [...graph].filter(([, g]) => g.statics.includes(hook)).map(([f]) => name(f));
    expect(importers).toEqual([]);
    const dynamic = [...graph].filter(([, g]) => g.dynamics.includes(hook)).map(([f]) => name(f));
    expect(dynamic).toEqual(["main.ts"]);
  });

  it("keeps the pure modules free of the page: frames, readout, hash import no DOM module", () => {
    const page = new Set(["dom.ts", "messages.ts", "app.ts", "main.ts"].map((f) => join(SRC, f)));
    for (const f of ["frames.ts", "readout.ts", "hash.ts", "camera.ts"]) {
      expect(graph.get(join(SRC, f))!.statics.filter((t) => page.has(t)).map(name)).toEqual([]);
    }
  });
});
