/** Which settings the stream program draws and which still take the single-texture fallback. */
import { describe, expect, it } from "vitest";
import { defaultSettings } from "../../web/src/settings";
import { streamLacks } from "../../web/src/stream/features";

describe("streamLacks", () => {
  it("the default settings and every dda/maxmip, voxel/bilinear, off/hard combination stream", () => {
    expect(streamLacks(defaultSettings(), false)).toBeNull();
    for (const mode of ["dda", "maxmip"] as const)
      for (const surface of ["voxel", "bilinear"] as const)
        for (const shadows of ["off", "hard"] as const)
          for (const ramp of ["dataset", "terrain", "grey", "viridis"] as const)
            expect(streamLacks({ ...defaultSettings(), mode, surface, shadows, ramp }, false)).toBeNull();
  });
  it("names what the stream program lacks", () => {
    const d = defaultSettings();
    expect(streamLacks({ ...d, mode: "classic" }, false)).toBe("classic traversal");
    expect(streamLacks({ ...d, shadows: "penumbra" }, false)).toBe("penumbra shadows");
    expect(streamLacks({ ...d, shadows: "translucent" }, false)).toBe("translucent shadows");
    expect(streamLacks({ ...d, light: "point" }, false)).toBe("the point light");
    expect(streamLacks({ ...d, water: true }, false)).toBe("water");
    expect(streamLacks({ ...d, debug: "fetches" }, false)).toBe("the fetches debug view");
    expect(streamLacks(d, true)).toBe("a tileable (wrapping) set");
  });
});
