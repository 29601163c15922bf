/**
 * A small exact PNG decoder (8-bit greyscale, grey+alpha, RGB, RGBA, palette; non-interlaced).
 *
 * Why our own: height tiles are Terrarium-encoded, so every byte is a digit of a height. Browser
 * image paths may premultiply alpha or convert colour spaces; this one cannot alter a byte. It runs
 * in a worker (png.worker.ts) and in vitest; inflating uses the platform's DecompressionStream.
 */

export interface DecodedImage {
  /** Width in pixels. */
  width: number;
  /** Height in pixels. */
  height: number;
  /** RGBA bytes, row 0 = the image's first (top, north) row, 4 bytes per pixel. */
  rgba: Uint8Array;
}

/** A PNG that this decoder refuses; the message names the offending value and its byte offset. */
export class PngError extends Error {
  constructor(message: string) {
    super(message);
    this.name = "PngError";
  }
}

const SIGNATURE = [137, 80, 78, 71, 13, 10, 26, 10];
const CHANNELS: Record<number, number> = { 0: 1, 2: 3, 3: 1, 4: 2, 6: 4 };

/** Inflate a zlib stream (RFC 1950) with the platform's DecompressionStream. */
export async function inflateZlib(data: Uint8Array): Promise<Uint8Array> {
  const stream = new Blob([data as BlobPart]).stream().pipeThrough(new DecompressionStream("deflate"));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}

function paeth(a: number, b: number, c: number): number {
  const p = a + b - c;
  const pa = Math.abs(p - a);
  const pb = Math.abs(p - b);
  const pc = Math.abs(p - c);
  if (pa <= pb && pa <= pc) return a;
  return pb <= pc ? b : c;
}

/**
 * Undo the PNG row filters in place-free fashion: `raw` holds `height` rows of 1 filter byte +
 * `stride` bytes; returns the unfiltered rows packed (`height * stride` bytes).
 */
export function unfilter(raw: Uint8Array, height: number, stride: number, bpp: number): Uint8Array {
  const need = height * (stride + 1);
  if (raw.length < need) {
    throw new PngError(`PNG image data is ${raw.length} bytes after inflating, expected ${need}`);
  }
  const out = new Uint8Array(height * stride);
  for (let y = 0; y < height; y++) {
    const filter = raw[y * (stride + 1)];
    const src = y * (stride + 1) + 1;
    const dst = y * stride;
    const up = dst - stride;
    switch (filter) {
      case 0:
        out.set(raw.subarray(src, src + stride), dst);
        break;
      case 1:
        for (let i = 0; i < stride; i++) {
          out[dst + i] = (raw[src + i] + (i >= bpp ? out[dst + i - bpp] : 0)) & 255;
        }
        break;
      case 2:
        for (let i = 0; i < stride; i++) out[dst + i] = (raw[src + i] + (y > 0 ? out[up + i] : 0)) & 255;
        break;
      case 3:
        for (let i = 0; i < stride; i++) {
          const a = i >= bpp ? out[dst + i - bpp] : 0;
          const b = y > 0 ? out[up + i] : 0;
          out[dst + i] = (raw[src + i] + ((a + b) >> 1)) & 255;
        }
        break;
      case 4:
        for (let i = 0; i < stride; i++) {
          const a = i >= bpp ? out[dst + i - bpp] : 0;
          const b = y > 0 ? out[up + i] : 0;
          const c = i >= bpp && y > 0 ? out[up + i - bpp] : 0;
          out[dst + i] = (raw[src + i] + paeth(a, b, c)) & 255;
        }
        break;
      default:
        throw new PngError(`PNG row ${y} has filter type ${filter} at offset ${src - 1} of the image data (expected 0..4)`);
    }
  }
  return out;
}

/** Decode a whole PNG file to RGBA bytes exactly as stored (no gamma, no colour management). */
export async function decodePng(file: Uint8Array): Promise<DecodedImage> {
  for (let i = 0; i < 8; i++) {
    if (file[i] !== SIGNATURE[i]) {
      throw new PngError(`not a PNG: byte ${i} is ${file[i]}, expected ${SIGNATURE[i]}`);
    }
  }
  const view = new DataView(file.buffer, file.byteOffset, file.byteLength);
  let pos = 8;
  let width = 0;
  let height = 0;
  let colourType = -1;
  let palette: Uint8Array | null = null;
  let transparency: Uint8Array | null = null;
  const idat: Uint8Array[] = [];
  while (pos + 8 <= file.length) {
    const length = view.getUint32(pos);
    const type = String.fromCharCode(file[pos + 4], file[pos + 5], file[pos + 6], file[pos + 7]);
    const body = pos + 8;
    if (body + length + 4 > file.length) {
      throw new PngError(`PNG chunk ${type} at offset ${pos} declares ${length} bytes, past the end (${file.length})`);
    }
    const data = file.subarray(body, body + length);
    if (type === "IHDR") {
      width = view.getUint32(body);
      height = view.getUint32(body + 4);
      const depth = file[body + 8];
      colourType = file[body + 9];
      const interlace = file[body + 12];
      if (depth !== 8) throw new PngError(`PNG bit depth ${depth} at offset ${body + 8} is not supported (expected 8)`);
      if (!(colourType in CHANNELS)) throw new PngError(`PNG colour type ${colourType} at offset ${body + 9} is invalid`);
      if (interlace !== 0) throw new PngError(`PNG interlace method ${interlace} at offset ${body + 12} is not supported`);
      if (width === 0 || height === 0 || width * height > 1 << 26) {
        throw new PngError(`PNG size ${width}x${height} at offset ${body} is out of range`);
      }
    } else if (type === "PLTE") {
      palette = data;
    } else if (type === "tRNS") {
      transparency = data;
    } else if (type === "IDAT") {
      idat.push(data);
    } else if (type === "IEND") {
      break;
    }
    pos = body + length + 4; // skip the CRC: the zlib stream has its own Adler-32 check
  }
  if (colourType < 0) throw new PngError("PNG has no IHDR chunk");
  if (idat.length === 0) throw new PngError("PNG has no IDAT chunk");
  const total = idat.reduce((n, c) => n + c.length, 0);
  const joined = new Uint8Array(total);
  let o = 0;
  for (const c of idat) {
    joined.set(c, o);
    o += c.length;
  }
  const channels = CHANNELS[colourType];
  const stride = width * channels;
  const rows = unfilter(await inflateZlib(joined), height, stride, channels);
  return { width, height, rgba: expandToRgba(rows, width * height, colourType, palette, transparency) };
}

function expandToRgba(
  px: Uint8Array,
  n: number,
  colourType: number,
  palette: Uint8Array | null,
  trns: Uint8Array | null,
): Uint8Array {
  if (colourType === 6) return px;
  const out = new Uint8Array(n * 4);
  for (let i = 0; i < n; i++) {
    let r: number, g: number, b: number, a = 255;
    if (colourType === 2) {
      r = px[i * 3];
      g = px[i * 3 + 1];
      b = px[i * 3 + 2];
      if (trns && trns.length >= 6 && r === trns[1] && g === trns[3] && b === trns[5]) a = 0;
    } else if (colourType === 0) {
      r = g = b = px[i];
      if (trns && trns.length >= 2 && r === trns[1]) a = 0;
    } else if (colourType === 4) {
      r = g = b = px[i * 2];
      a = px[i * 2 + 1];
    } else {
      const k = px[i];
      if (!palette || k * 3 + 2 >= palette.length) {
        throw new PngError(`PNG palette index ${k} at pixel ${i} is outside the palette (${palette ? palette.length / 3 : 0} entries)`);
      }
      r = palette[k * 3];
      g = palette[k * 3 + 1];
      b = palette[k * 3 + 2];
      if (trns && k < trns.length) a = trns[k];
    }
    out[i * 4] = r;
    out[i * 4 + 1] = g;
    out[i * 4 + 2] = b;
    out[i * 4 + 3] = a;
  }
  return out;
}
