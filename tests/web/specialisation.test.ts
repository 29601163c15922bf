import { readFileSync } from "node:fs";
import { resolve } from "node:path";
import { describe, expect, it } from "vitest";
import { specialisation } from "../../web/src/gl/renderer";
import { defaultSettings } from "../../web/src/settings";

const SOURCE = readFileSync(resolve(__dirname, "../../web/shaders/stream.fragment.glsl"), "utf-8");

/** NAME -> uniform for every `#ifndef NAME` / `#define NAME uUniform` pair in the shader. */
function specialisable(): Map<string, string> {
  const out = new Map<string, string>();
  for (const m of SOURCE.matchAll(/^#ifndef (\w+)\n(?:.*\n)*?#define \1 (u\w+)\n#endif$/gm)) out.set(m[1], m[2]);
  return out;
}

describe("specialisation", () => {
  it("defines exactly the names the stream shader lets the host fix", () => {
    const names = specialisable();
    expect([...names.keys()].sort()).toEqual(["DEBUG_VIEW", "MODE", "SHADOWS", "SURFACE", "WATER", "WRAP"]);
    expect(Object.keys(specialisation(defaultSettings(), false)).sort()).toEqual([...names.keys()].sort());
  });

  it("gives each setting the code its uniform would carry", () => {
    const s = { ...defaultSettings(), mode: "dda", surface: "voxel", shadows: "penumbra", water: true, debug: "normals" } as const;
    expect(specialisation(s, true)).toEqual({
      MODE: "1",
      SURFACE: "0",
      WRAP: "true",
      SHADOWS: "3",
      WATER: "true",
      DEBUG_VIEW: "3",
    });
    const d = specialisation({ ...defaultSettings(), mode: "maxmip", surface: "bilinear", shadows: "off", water: false, debug: "none" }, false);
    expect(d).toEqual({ MODE: "2", SURFACE: "1", WRAP: "false", SHADOWS: "0", WATER: "false", DEBUG_VIEW: "0" });
  });
});
