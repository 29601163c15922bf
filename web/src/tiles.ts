/**
 * Tile geometry (pure): Web Mercator resolution, the texel window of a dataset's bounds at a zoom
 * (stream/quadtree.ts lays the streaming frame out at the max zoom's), texel <-> lon/lat, and tile
 * URL templates.
 *
 * Frames: lon/lat in WGS84 degrees; Web Mercator in metres (EPSG:3857); "global pixels" at zoom z
 * count from the north-west corner of the world (x east, y south), `tileSize` per tile; texel space
 * is the heightfield's: x = column (east), y = row counted from the SOUTH (row 0 = southern row).
 */

export const EARTH_RADIUS = 6378137;
export const ORIGIN_SHIFT = Math.PI * EARTH_RADIUS;

/** A rectangle of global pixels at `zoom` (a dataset's bounds at that zoom). */
export interface TexelWindow {
  zoom: number;
  tileSize: number;
  /** Global pixel column of the window's column 0 (west edge). */
  px0: number;
  /** Global pixel row of the window's northern edge. */
  py0: number;
  /** Width and height in texels. */
  width: number;
  height: number;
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
