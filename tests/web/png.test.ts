import { readFileSync } from "node:fs";
import { describe, expect, it } from "vitest";
import { decodePng, PngError } from "../../web/src/png";

const fixture = (name: string) => new Uint8Array(readFileSync(new URL(`./fixtures/${name}`, import.meta.url)));

describe("decodePng", () => {
  for (const name of ["rgba", "rgb", "grey", "greyalpha", "palette"]) {
    it(`decodes Pillow's ${name} PNG byte-for-byte as Pillow reads it`, async () => {
      const img = await decodePng(fixture(`${name}.png`));
      expect([img.width, img.height]).toEqual([48, 40]);
      const ref = fixture(`${name}.rgba`);
      expect(img.rgba.length).toBe(ref.length);
      let diff = 0;
      for (let i = 0; i < ref.length; i++) if (img.rgba[i] !== ref[i]) diff++;
      expect(diff).toBe(0);
    });
  }

  it("refuses a file that is not a PNG, naming the byte", async () => {
    await expect(decodePng(new TextEncoder().encode("GIF89a......"))).rejects.toThrow(/byte 0 is 71/);
  });

  it("refuses a truncated PNG with a message, not garbage", async () => {
    const png = fixture("rgba.png");
    await expect(decodePng(png.subarray(0, 200))).rejects.toThrow();
    await expect(decodePng(png.subarray(0, 200))).rejects.not.toBeInstanceOf(TypeError);
  });

  it("is a PngError for an unsupported bit depth", async () => {
    const png = fixture("rgb.png").slice();
    png[8 + 8 + 8] = 16; // IHDR bit depth
    await expect(decodePng(png)).rejects.toBeInstanceOf(PngError);
  });
});
