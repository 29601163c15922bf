import { mkdirSync, mkdtempSync, readdirSync, readFileSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, resolve } from "node:path";
import { describe, expect, it } from "vitest";
import { expandSource, ShaderSourceError } from "../../web/src/gl/shader_source";

const SHADERS = resolve(__dirname, "../../web/shaders");
const fromDisk = (name: string) => readFileSync(join(SHADERS, name), "utf-8");
const fromMap = (files: Record<string, string>) => (name: string) => {
  if (!(name in files)) throw new Error(`missing ${name}`);
  return files[name];
};

describe("expandSource", () => {
  it("replaces an include line by the file, once per expansion", () => {
    const read = fromMap({ "a.glsl": '#version 300 es\n#include "p.glsl"\n#include "p.glsl"\nmain\n', "p.glsl": "P\r\n\n\n" });
    expect(expandSource("a.glsl", read)).toBe("#version 300 es\nP\nmain\n");
  });

  it("includes nested files and only whole-line directives", () => {
    const read = fromMap({ "a.glsl": 'x\n  #include "b.glsl"  \n// #include "c.glsl"\n', "b.glsl": '#include "c.glsl"\nB', "c.glsl": "C" });
    expect(expandSource("a.glsl", read)).toBe('x\nC\nB\n// #include "c.glsl"\n');
  });

  it("rejects include cycles naming the file and line", () => {
    const read = fromMap({ "a.glsl": '#include "b.glsl"\n', "b.glsl": 'x\n#include "a.glsl"\n' });
    expect(() => expandSource("a.glsl", read)).toThrow(ShaderSourceError);
    expect(() => expandSource("a.glsl", read)).toThrow(/b\.glsl:2/);
  });

  it("puts defines right after #version", () => {
    const read = fromMap({ "a.glsl": "#version 300 es\nbody\n" });
    expect(expandSource("a.glsl", read, { DUMP: "1" })).toBe("#version 300 es\n#define DUMP 1\nbody\n");
  });

  it("expands every program in web/shaders with #version first and no include left", () => {
    const stages = readdirSync(SHADERS).filter((f) => f.endsWith(".glsl") && !f.startsWith("_"));
    expect(stages.length).toBeGreaterThanOrEqual(4);
    for (const f of stages) {
      const text = expandSource(f, fromDisk);
      expect(text.startsWith("#version 300 es\n")).toBe(true);
      expect(text).not.toMatch(/^\s*#include/m);
      expect(text).toContain("const float VOID_HEIGHT");
    }
  });

  // The parity test (tests/render/test_shader_source_parity.py) sets HEIGHTCAST_SHADER_DUMP to a
  // folder and compares what this writes with the Python expansion of the same files; without it
  // the expansions go to a temporary folder (the test still runs, never skips).
  it("writes the expansions for the Python parity test", () => {
    const out = process.env.HEIGHTCAST_SHADER_DUMP ?? mkdtempSync(join(tmpdir(), "heightcast-shaders-"));
    mkdirSync(out, { recursive: true });
    const files = readdirSync(SHADERS).filter((f) => f.endsWith(".glsl"));
    for (const f of files) {
      writeFileSync(join(out, f), expandSource(f, fromDisk));
      if (!f.startsWith("_")) writeFileSync(join(out, f + ".defines"), expandSource(f, fromDisk, { HEIGHTCAST_A: "1", B: "x y" }));
    }
    expect(readdirSync(out).filter((f) => f.endsWith(".glsl")).sort()).toEqual(files.sort());
  });
});
