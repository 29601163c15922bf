/**
 * The colour array's mip levels, built on the CPU (docs/imagery.md "GPU data"; the TypeScript twin
 * of server/headless/stream_render.py `colour_mips`): level k + 1 texel (j, q) =
 * (a + b + c + d + 2) >> 2 per channel (alpha too) of level k's texels (2j, 2q), (2j + 1, 2q),
 * (2j, 2q + 1), (2j + 1, 2q + 1). Rows in the GPU layout (row 0 = south; the rule is symmetric, so
 * the layout does not matter). Pure.
 */

/**
 * Levels 1..log2(T) of a T × T RGBA8 page (level k: (T >> k)² texels, 4 bytes each, row-major),
 * each the rounded 2 × 2 mean of the one above. Throws for a T that is not a power of two or a
 * page of the wrong length.
 */
export function colourMips(rgba: Uint8Array, T: number): Uint8Array[] {
  if (!Number.isInteger(T) || T < 1 || (T & (T - 1)) !== 0) throw new Error(`colour page side must be a power of two, got ${T}`);
  if (rgba.length !== T * T * 4) throw new Error(`colour page has ${rgba.length} bytes, not ${T * T * 4} (${T} x ${T} RGBA)`);
  const out: Uint8Array[] = [];
  let a = rgba;
  for (let s = T; s > 1; s >>= 1) {
    const r = s >> 1;
    const b = new Uint8Array(r * r * 4);
    for (let q = 0; q < r; q++)
      for (let j = 0; j < r; j++) {
        const i0 = (2 * q * s + 2 * j) * 4;
        const i1 = i0 + s * 4;
        const o = (q * r + j) * 4;
        for (let c = 0; c < 4; c++) b[o + c] = (a[i0 + c] + a[i0 + 4 + c] + a[i1 + c] + a[i1 + 4 + c] + 2) >> 2;
      }
    out.push(b);
    a = b;
  }
  return out;
}
