import { readFileSync } from "node:fs";
import { describe, expect, it } from "vitest";
import { decodePng } from "../../web/src/png";
import { decodeTerrarium, terrariumHeight } from "../../web/src/terrarium";

const fixture = (name: string) => new Uint8Array(readFileSync(new URL(`./fixtures/${name}`, import.meta.url)));

describe("Terrarium decoding", () => {
  it("follows the Terrarium formula at its landmarks", () => {
    expect(terrariumHeight(128, 0, 0)).toBe(0);
    expect(terrariumHeight(0, 0, 0)).toBe(-32768);
    expect(terrariumHeight(255, 255, 255)).toBe(32767 + 255 / 256);
    expect(terrariumHeight(128, 1, 128)).toBe(1.5);
    expect(terrariumHeight(127, 255, 0)).toBe(-1);
  });

  it("gives back exactly the heights the tiler encoded (through the PNG decoder), NaN for voids", async () => {
    const img = await decodePng(fixture("terrarium.png"));
    const got = decodeTerrarium(img.rgba);
    const f32 = fixture("terrarium.f32");
    const want = new Float32Array(f32.buffer, f32.byteOffset, f32.byteLength / 4);
    expect(got.length).toBe(want.length);
    let voids = 0;
    let mismatches = 0;
    for (let i = 0; i < want.length; i++) {
      if (Number.isNaN(want[i])) {
        voids++;
        if (!Number.isNaN(got[i])) mismatches++;
      } else if (got[i] !== want[i]) mismatches++;
    }
    expect(voids).toBe(40);
    expect(mismatches).toBe(0);
    expect(got[5 * 64 + 7]).toBe(-32768);
    expect(got[6 * 64 + 7]).toBe(32767.99609375);
  });

  it("writes into a given array", () => {
    const out = new Float32Array(2);
    decodeTerrarium(new Uint8Array([128, 0, 0, 255, 1, 2, 3, 0]), out);
    expect(out[0]).toBe(0);
    expect(out[1]).toBeNaN();
  });
});
