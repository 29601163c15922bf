/**
 * The viewer's two frames and the pure maps between them.
 *
 * - Heightfield space (texels): x = column (east), y = row from the south (north), z up, heights
 *   multiplied by the height scale. What the renderer, the camera and the CPU ray cast work in;
 *   it depends on the zoom loaded, the vertical exaggeration and the surface model.
 * - The ground (geo): lon/lat in degrees (WGS84 on Web Mercator tiles), heights and distances in
 *   metres. What the URL hash and the readouts use: it does not change with the zoom.
 *
 * Bilinear samples stand at grid points, voxel samples fill their texel: a sample's footprint
 * centre is `sampleOffset` texels from its grid point.
 */
import type { SceneBox, ViewAngles, ViewState } from "./camera";
import type { Surface } from "./settings";
import { lonLatToTexel, texelToLonLat, type TexelWindow } from "./tiles";

/** A point on the ground: degrees east and north, metres up (the dataset's heights). */
export interface GeoPoint {
  lon: number;
  lat: number;
  height: number;
}

/** A view in the ground frame (what the URL hash stores): its target on the ground, distance in metres. */
export interface GeoView extends ViewAngles {
  target: GeoPoint;
  /** Eye-to-target distance, metres. */
  distance: number;
}

/** What ties heightfield space to the ground: the loaded level and the settings that move texels. */
export interface TexelFrame {
  /** The level's texel window on the Web Mercator grid of its zoom. */
  win: TexelWindow;
  /** Ground metres per texel at the map's central latitude. */
  metresPerTexel: number;
  /** Vertical exaggeration, a factor on heights. */
  exaggeration: number;
  surface: Surface;
  /**
   * Samples stand at their texel's centre for every surface (the streaming frame: x, y are pixel
   * edges of the max-zoom window), so no sample offset; else a bilinear sample sits on its grid
   * point (the retired single texture's frame).
   */
  centred?: boolean;
}

/** Texels of z per metre of height: the exaggeration over the ground metres per texel. */
export function heightScale(f: Pick<TexelFrame, "exaggeration" | "metresPerTexel">): number {
  return f.exaggeration / f.metresPerTexel;
}

/** The texel offset of a sample's footprint centre from its grid point: 0.5 for bilinear, 0 for voxel. */
export function sampleOffset(surface: Surface): number {
  return surface === "bilinear" ? 0.5 : 0;
}

/** A heightfield-space point (texels) on the ground. */
export function texelToGeo(p: ArrayLike<number>, f: TexelFrame): GeoPoint {
  const o = f.centred ? 0 : sampleOffset(f.surface);
  const [lon, lat] = texelToLonLat(f.win, p[0] + o, p[1] + o);
  return { lon, lat, height: p[2] / heightScale(f) };
}

/** A ground point in heightfield space (texels). */
export function geoToTexel(g: GeoPoint, f: TexelFrame): [number, number, number] {
  const o = f.centred ? 0 : sampleOffset(f.surface);
  const [x, y] = lonLatToTexel(f.win, g.lon, g.lat);
  return [x - o, y - o, g.height * heightScale(f)];
}

/** A heightfield-space view on the ground (angles are the same in both frames). */
export function viewToGeo(v: ViewState, f: TexelFrame): GeoView {
  return { ...v, target: texelToGeo(v.target, f), distance: v.distance * f.metresPerTexel };
}

/** A ground view in heightfield space. */
export function viewFromGeo(g: GeoView, f: TexelFrame): ViewState {
  return { ...g, target: geoToTexel(g.target, f), distance: g.distance / f.metresPerTexel };
}

/** The heightfield box of a level whose heights span [min, max] metres (texels). */
export function sceneBox(f: TexelFrame, min: number, max: number): SceneBox {
  const s = heightScale(f);
  return { width: f.win.width, height: f.win.height, zmin: min * s, zmax: max * s };
}

/** A heightfield-space vector (texels) in metres: x, y by the ground scale, z by the height scale. */
export function texelVectorMetres(d: ArrayLike<number>, f: Pick<TexelFrame, "exaggeration" | "metresPerTexel">): [number, number, number] {
  return [d[0] * f.metresPerTexel, d[1] * f.metresPerTexel, d[2] / heightScale(f)];
}
