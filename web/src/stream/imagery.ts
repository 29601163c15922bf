/**
 * Which refinement colour tiles a view needs (docs/imagery.md "Refinement selection"; pure: no GL,
 * no fetch). The TypeScript twin of server/headless/stream/imagery.py `refine_colour` (the same
 * order, held equal by tests/web/imagery.test.ts).
 *
 * Frame: the streaming frame at the set's **height** max zoom Zh (x east, y north, z up, in Zh
 * texels = frame units; quadtree.ts). A colour tile (z, x, y) beyond Zh has texels of
 * 2^(Zh − z) < 1 frame units (`texelSize`) and its rectangle is the XYZ tile clipped to the window
 * (`nodeRect`), as a height node's.
 *
 * The rule: start from every drawn height node at Zh (only when Zc > Zh and the capacity E > 0). A
 * tile P (zoom z < Zc) is refined into its children that meet the window and the view frustum
 * (`refinementVisible`: the residency's clip test of the child's rectangle × P's z-range) when its
 * texel projects to more than `sse` pixels: projectedTexelPx(cam, texel(z), closestDistance(eye, box of P)), the
 * box being P's rectangle × the z-range of the drawn height node it lies in (frame units). Tiles
 * are refined in decreasing projected size (ties: z, y, x ascending); a refinement adds all its
 * children at once (QUADRANTS order SW, SE, NW, NE) and the selection stops at the first
 * refinement whose children no longer fit in E.
 */
import { QUADRANTS } from "./node_table";
import { MAX_COLOUR_ZOOMS, nodeRect, texelSize, type Pyramid } from "./quadtree";
import { clipCorners, clipVisible, closestDistance, projectedTexelPx, type StreamCamera } from "./view";

/** A drawn height node and the z-range (frame units) it was culled with (residency NodeInfo). */
export interface DrawnRange {
  z: number;
  x: number;
  y: number;
  zRange: readonly [number, number];
}

/** The children of colour tile (z, x, y) whose rectangles meet the window, in QUADRANTS order. */
export function refinementChildren(p: Pyramid, z: number, x: number, y: number): [number, number, number][] {
  const out: [number, number, number][] = [];
  for (const [dx, dy] of QUADRANTS) {
    const c: [number, number, number] = [z + 1, 2 * x + dx, 2 * y + dy];
    const r = nodeRect(p, c[0], c[1], c[2]);
    if (r.x1 > r.x0 && r.y1 > r.y0) out.push(c);
  }
  return out;
}

/** Whether colour tile (z, x, y)'s rectangle × zRange may be on screen: the residency's conservative clip test. */
export function refinementVisible(p: Pyramid, cam: StreamCamera, z: number, x: number, y: number, zRange: readonly [number, number]): boolean {
  const r = nodeRect(p, z, x, y);
  return clipVisible(clipCorners(cam.viewProj, { ...r, z0: zRange[0], z1: zRange[1] }));
}

/** Pixels a texel of colour tile (z, x, y) spans at most: its texel at the eye's closest distance to its rectangle × zRange. */
export function refinementTexelPx(p: Pyramid, cam: StreamCamera, z: number, x: number, y: number, zRange: readonly [number, number]): number {
  const r = nodeRect(p, z, x, y);
  return projectedTexelPx(cam, texelSize(p, z), closestDistance(cam.eye, { ...r, z0: zRange[0], z1: zRange[1] }));
}

interface Entry {
  px: number;
  z: number;
  x: number;
  y: number;
  zRange: readonly [number, number];
}

/** Heap order: larger px first, then z, y, x ascending (imagery.py's (−px, z, y, x) tuples). */
function before(a: Entry, b: Entry): boolean {
  if (a.px !== b.px) return a.px > b.px;
  if (a.z !== b.z) return a.z < b.z;
  if (a.y !== b.y) return a.y < b.y;
  return a.x < b.x;
}

class Heap {
  private readonly a: Entry[] = [];
  get size(): number {
    return this.a.length;
  }
  push(e: Entry): void {
    const a = this.a;
    a.push(e);
    for (let i = a.length - 1; i > 0; ) {
      const p = (i - 1) >> 1;
      if (!before(a[i], a[p])) break;
      [a[i], a[p]] = [a[p], a[i]];
      i = p;
    }
  }
  pop(): Entry {
    const a = this.a;
    const top = a[0];
    const last = a.pop()!;
    if (a.length > 0) {
      a[0] = last;
      for (let i = 0; ; ) {
        const l = 2 * i + 1;
        const r = l + 1;
        let m = i;
        if (l < a.length && before(a[l], a[m])) m = l;
        if (r < a.length && before(a[r], a[m])) m = r;
        if (m === i) break;
        [a[i], a[m]] = [a[m], a[i]];
        i = m;
      }
    }
    return top;
  }
}

/**
 * The refinement colour tiles of a view, [z, x, y] of zooms Zh + 1..Zc, in the order they were
 * chosen (each refinement's children in QUADRANTS order). p: the height pyramid (Zh = maxzoom,
 * Zc = p.colourMaxzoom); drawn: the drawn height cut with its z-ranges (only its Zh nodes start
 * refinements); cam: the residency camera; sse: pixels a texel may span; capacity: E, the
 * refinement layers. Throws an Error naming a bad sse or capacity.
 */
export function refineColour(p: Pyramid, drawn: readonly DrawnRange[], cam: StreamCamera, sse: number, capacity: number): [number, number, number][] {
  const zh = p.maxzoom;
  const zc = p.colourMaxzoom;
  if (!(Number.isInteger(zc) && zc >= zh && zc <= zh + MAX_COLOUR_ZOOMS)) throw new Error(`color_maxzoom must be an integer ${zh}..${zh + MAX_COLOUR_ZOOMS}, got ${zc}`);
  if (!(Number.isFinite(sse) && sse > 0)) throw new Error(`sse must be a positive number of pixels, got ${sse}`);
  if (!(Number.isInteger(capacity) && capacity >= 0)) throw new Error(`refinement capacity must be an integer >= 0, got ${capacity}`);
  const out: [number, number, number][] = [];
  if (zc === zh || capacity === 0) return out;
  const heap = new Heap();
  for (const d of drawn) {
    if (d.z !== zh) continue;
    heap.push({ px: refinementTexelPx(p, cam, d.z, d.x, d.y, d.zRange), z: d.z, x: d.x, y: d.y, zRange: d.zRange });
  }
  while (heap.size > 0) {
    const e = heap.pop();
    if (!(e.px > sse)) break; // every tile left is as small or smaller
    if (e.z >= zc) continue;
    // children off screen are left out (absent slots: their parent's colour shows there)
    const kids = refinementChildren(p, e.z, e.x, e.y).filter(([z, x, y]) => refinementVisible(p, cam, z, x, y, e.zRange));
    if (out.length + kids.length > capacity) break;
    out.push(...kids);
    for (const [z, x, y] of kids) heap.push({ px: refinementTexelPx(p, cam, z, x, y, e.zRange), z, x, y, zRange: e.zRange });
  }
  return out;
}
