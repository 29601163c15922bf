/** Which settings the stream program draws and which still take the single-texture fallback. */
import { describe, expect, it } from "vitest";
import { DEBUG_VIEWS, defaultSettings, LIGHTS, MODES, SHADOWS, SURFACES } from "../../web/src/settings";
import { streamLacks } from "../../web/src/stream/features";

describe("streamLacks", () => {
  it("every mode, surface, shadow kind, light, water and debug view streams", () => {
    const d = defaultSettings();
    expect(streamLacks(d, false)).toBeNull();
    for (const mode of MODES)
      for (const surface of SURFACES)
        for (const shadows of SHADOWS)
          for (const light of LIGHTS)
            for (const debug of DEBUG_VIEWS)
              for (const water of [false, true]) expect(streamLacks({ ...d, mode, surface, shadows, light, debug, water }, false)).toBeNull();
  });
  it("a tileable (wrapping) set streams too, in every setting", () => {
    const d = defaultSettings();
    for (const mode of MODES)
      for (const surface of SURFACES)
        for (const shadows of SHADOWS)
          for (const water of [false, true]) expect(streamLacks({ ...d, mode, surface, shadows, water }, true)).toBeNull();
  });
});
