/**
 * Tile geometry (pure): which zoom to load, which XYZ tiles cover a dataset, and where each tile's
 * pixels land in the one height/colour texture.
 *
 * Frames: lon/lat in WGS84 degrees; Web Mercator in metres (EPSG:3857); "global pixels" at zoom z
 * count from the north-west corner of the world (x east, y south), `tileSize` per tile; texel space
 * is the heightfield's: x = column (east), y = row counted from the SOUTH (texture row 0 = southern
 * row), so a north-up tile is flipped when placed.
 */

export const EARTH_RADIUS = 6378137;
export const ORIGIN_SHIFT = Math.PI * EARTH_RADIUS;

/** The rectangle of global pixels at `zoom` that one texture holds. */
export interface TexelWindow {
  zoom: number;
  tileSize: number;
  /** Global pixel column of the texture's column 0 (west edge). */
  px0: number;
  /** Global pixel row of the texture's northern edge. */
  py0: number;
  /** Texture width and height in texels. */
  width: number;
  height: number;
}

/** One tile's contribution: source rectangle in the tile (rows from its top), destination column and row-from-north. */
export interface TilePlacement {
  x: number;
  y: number;
  z: number;
  srcX: number;
  srcY: number;
  dstX: number;
  /** Destination row counted from the texture's NORTHERN edge (flipped when written). */
  dstRowFromNorth: number;
  w: number;
  h: number;
}

/** Web Mercator metres per global pixel at `zoom` (at the equator). */
export function resolution(zoom: number, tileSize = 256): number {
  return (2 * ORIGIN_SHIFT) / (tileSize * 2 ** zoom);
}

export function lonLatToMercator(lon: number, lat: number): [number, number] {
  const x = (lon * ORIGIN_SHIFT) / 180;
  const y = EARTH_RADIUS * Math.log(Math.tan(Math.PI / 4 + (lat * Math.PI) / 360));
  return [x, y];
}

export function mercatorToLonLat(x: number, y: number): [number, number] {
  const lon = (x / ORIGIN_SHIFT) * 180;
  const lat = (2 * Math.atan(Math.exp(y / EARTH_RADIUS)) - Math.PI / 2) * (180 / Math.PI);
  return [lon, lat];
}

/**
 * The texel window covering lon/lat `bounds` [west, south, east, north] at `zoom`. Edges within
 * 1e-6 tile of a pixel boundary snap to it (the tiler's own tolerance for its tile range), so
 * float noise in the bounds adds neither a void column nor a tile that does not exist.
 */
export function windowForBounds(bounds: readonly number[], zoom: number, tileSize = 256): TexelWindow {
  const [w, s, e, n] = bounds;
  const res = resolution(zoom, tileSize);
  const [xw, yn] = lonLatToMercator(w, n);
  const [xe, ys] = lonLatToMercator(e, s);
  const eps = 1e-6 * tileSize;
  const px0 = Math.floor((xw + ORIGIN_SHIFT) / res + eps);
  const px1 = Math.ceil((xe + ORIGIN_SHIFT) / res - eps);
  const py0 = Math.floor((ORIGIN_SHIFT - yn) / res + eps);
  const py1 = Math.ceil((ORIGIN_SHIFT - ys) / res - eps);
  return { zoom, tileSize, px0, py0, width: Math.max(1, px1 - px0), height: Math.max(1, py1 - py0) };
}

/**
 * The finest zoom in [minzoom, maxzoom] whose window fits `maxTexels` on both sides (minzoom when
 * none does).
 */
export function chooseZoom(bounds: readonly number[], minzoom: number, maxzoom: number, maxTexels: number, tileSize = 256): number {
  for (let z = maxzoom; z > minzoom; z--) {
    const win = windowForBounds(bounds, z, tileSize);
    if (win.width <= maxTexels && win.height <= maxTexels) return z;
  }
  return minzoom;
}

/** A quick first zoom: the finest at or below `fine` whose window is at most `texels` a side. */
export function overviewZoom(bounds: readonly number[], minzoom: number, fine: number, texels = 512, tileSize = 256): number {
  return chooseZoom(bounds, minzoom, fine, texels, tileSize);
}

/** Every tile overlapping the window, with where its pixels go. */
export function placements(win: TexelWindow): TilePlacement[] {
  const t = win.tileSize;
  const px1 = win.px0 + win.width;
  const py1 = win.py0 + win.height;
  const out: TilePlacement[] = [];
  for (let ty = Math.floor(win.py0 / t); ty <= Math.floor((py1 - 1) / t); ty++) {
    for (let tx = Math.floor(win.px0 / t); tx <= Math.floor((px1 - 1) / t); tx++) {
      const gx0 = Math.max(win.px0, tx * t);
      const gx1 = Math.min(px1, tx * t + t);
      const gy0 = Math.max(win.py0, ty * t);
      const gy1 = Math.min(py1, ty * t + t);
      out.push({
        x: tx,
        y: ty,
        z: win.zoom,
        srcX: gx0 - tx * t,
        srcY: gy0 - ty * t,
        dstX: gx0 - win.px0,
        dstRowFromNorth: gy0 - win.py0,
        w: gx1 - gx0,
        h: gy1 - gy0,
      });
    }
  }
  return out;
}

/**
 * Copy one decoded tile into a texture-sized array (row 0 = south), flipping rows.
 * @param dst texture array, `channels` values per texel, `win.width × win.height` texels.
 * @param src tile array, `channels` values per pixel, `tileWidth` pixels a row, row 0 = north.
 */
export function placeTile<T extends Float32Array | Uint8Array>(
  dst: T,
  win: TexelWindow,
  src: T,
  tileWidth: number,
  p: TilePlacement,
  channels: number,
): void {
  for (let r = 0; r < p.h; r++) {
    const srcOff = ((p.srcY + r) * tileWidth + p.srcX) * channels;
    const texRow = win.height - 1 - (p.dstRowFromNorth + r);
    const dstOff = (texRow * win.width + p.dstX) * channels;
    dst.set(src.subarray(srcOff, srcOff + p.w * channels), dstOff);
  }
}

/** Texel space (x east in columns, y north in rows from the south edge; continuous) → lon/lat degrees. */
export function texelToLonLat(win: TexelWindow, x: number, y: number): [number, number] {
  const res = resolution(win.zoom, win.tileSize);
  const gx = win.px0 + x;
  const gy = win.py0 + (win.height - y);
  return mercatorToLonLat(gx * res - ORIGIN_SHIFT, ORIGIN_SHIFT - gy * res);
}

/** lon/lat degrees → texel space (inverse of texelToLonLat). */
export function lonLatToTexel(win: TexelWindow, lon: number, lat: number): [number, number] {
  const res = resolution(win.zoom, win.tileSize);
  const [mx, my] = lonLatToMercator(lon, lat);
  const gx = (mx + ORIGIN_SHIFT) / res;
  const gy = (ORIGIN_SHIFT - my) / res;
  return [gx - win.px0, win.height - (gy - win.py0)];
}

/** Ground metres per texel at the window's central latitude (Mercator's scale factor removed). */
export function groundMetresPerTexel(win: TexelWindow): number {
  const [, lat] = texelToLonLat(win, win.width / 2, win.height / 2);
  return resolution(win.zoom, win.tileSize) * Math.cos((lat * Math.PI) / 180);
}

/** Fill a tile URL template ("…/{z}/{x}/{y}.png"). */
export function tileUrl(template: string, z: number, x: number, y: number): string {
  return template.replace("{z}", String(z)).replace("{x}", String(x)).replace("{y}", String(y));
}
