/**
 * Terrarium height encoding: height in metres = R·256 + G + B/256 − 32768; alpha 0 marks a void.
 *
 * Every step is exact in float64 (and would be in float32: the value has 16 integer and 8 fraction
 * bits), so decoding gives back exactly the float the tiler quantised to 1/256 m.
 */

/** Height in metres of one Terrarium pixel. */
export function terrariumHeight(r: number, g: number, b: number): number {
  return r * 256 + g + b / 256 - 32768;
}

/**
 * Decode RGBA Terrarium bytes to metres, NaN where alpha is 0.
 * @param rgba 4 bytes per pixel.
 * @param out optional destination (length ≥ pixel count); allocated when omitted.
 */
export function decodeTerrarium(rgba: Uint8Array, out?: Float32Array): Float32Array {
  const n = rgba.length >> 2;
  const dst = out ?? new Float32Array(n);
  for (let i = 0; i < n; i++) {
    const k = i * 4;
    dst[i] = rgba[k + 3] === 0 ? NaN : rgba[k] * 256 + rgba[k + 1] + rgba[k + 2] / 256 - 32768;
  }
  return dst;
}
