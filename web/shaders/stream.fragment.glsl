#version 300 es
#include "_prelude.glsl"
precision highp sampler2DArray;
// stream.fragment.glsl: one ray cast over a DRAWN CUT of the tile pyramid (issue 13 step 3;
// docs/streaming.md "One traversal over the drawn cut"). Frame: the set at its max zoom, x east,
// y north from the window's south edge, z up, all in max-zoom texels ("frame units").
//
// Data: uPages, an R32F array of pages (tile_size^2 samples a layer, row 0 = SOUTH, frame units,
// VOID_HEIGHT holes; levels 1.. the per-page max chain), uPageColour the RGBA8 colour with the same
// layers, and uNodes the node table (RGBA32F, NODE_FIELDS texels per node, NODE_ROW texels a row;
// layout in server/headless/stream_render.py): per node its rectangle, its bound (max surface
// height below it), its page layer or -1, its first child and child count, its page origin and
// texel size, its cells and the layers of its 8 same-zoom drawn neighbours.
//
// The descent: from node 0 (the root) an explicit stack; each node's box is rect x [uZFloor,
// bound] (slab test); an inner node tests its four child slots from its own fields (quadrants of
// its tile clipped to its rectangle, field 6 their bounds) and pushes the children the ray meets,
// the nearest on top (front to back: children's rectangles are disjoint, so box entry order is
// column order); a drawn node is walked cell by cell (Amanatides-Woo over its level 0 within the
// node's rectangle; maxmip: down its page's max chain)
// with the exact voxel or bilinear test. The first hit in that order is the first hit. Walls at
// node borders come for free: a ray entering a node below its surface hits at the entry
// (voxel: z <= h at the cell's entry; bilinear: f(0) <= 0), so no ray passes between levels.
// Bilinear samples stand at texel centres; a border cell's corner beyond the page is the drawn
// same-zoom neighbour's sample, else the page's nearest own sample (clamped): cast.ts's rule.

uniform highp sampler2DArray uPages;        // unit 0
uniform highp sampler2D uNodes;             // unit 1
uniform lowp sampler2DArray uPageColour;    // unit 2
uniform bool uHasColour;
uniform int uTileSize;                      // samples a page side
uniform float uZFloor;                      // frame height at or below every sample (box floor)
uniform float uZTop;                        // the largest sample (for the elevation ramp)
uniform int uMaxSteps;                      // iterations of one descent (nodes + cells)
uniform int uLevels;                        // log2(uTileSize): the top level of a page's max chain

uniform mat4 uInvViewProj;
uniform mat4 uViewProj;
uniform vec2 uViewport;
uniform vec3 uCameraTexel;                  // eye (frame units)
uniform bool uOrtho;
uniform vec3 uViewDir;
uniform vec3 uSun;                          // unit direction towards the sun
uniform float uAmbient;

#ifndef SURFACE
uniform int uSurface;                       // 0 voxel, 1 bilinear
#define SURFACE uSurface
#endif
#ifndef MODE
uniform int uMode;                          // 1 dda (every cell), 2 maxmip (the page's max chain)
#define MODE uMode
#endif
#ifndef SHADOWS
uniform int uShadowMode;                    // 0 none, 1 hard (a shadow ray through the same descent)
#define SHADOWS uShadowMode
#endif

layout(location = 0) out vec4 oColour;      // RGBA8 image
layout(location = 1) out vec4 oOriginT;     // origin xyz, t of the hit (-1: miss)
layout(location = 2) out vec4 oDirNode;     // unit direction xyz, node table index of the hit (-1: miss)
layout(location = 3) out vec4 oPosFlags;    // hit position xyz, flags = hit | exhausted << 1 | shadowed << 2
                                            // | fetches << 3 (node-table and page texel fetches, all rays)

const int NODE_FIELDS = 8;
const int NODE_ROW = 1024;
const int STACK = 64;
const float SLAB_EPS = 1.0e-6;
const float SHADOW_OFFSET = 1.0e-3;

struct Ray { vec3 o; vec3 d; };
struct CutHit { bool hit; float t; int node; ivec2 cell; };

bool gExhausted;
int gFetches;

vec4 field(int n, int k) {
    gFetches += 1;
    int i = n * NODE_FIELDS + k;
    return texelFetch(uNodes, ivec2(i % NODE_ROW, i / NODE_ROW), 0);
}

float page(int layer, int j, int q) {
    gFetches += 1;
    float h = texelFetch(uPages, ivec3(j, q, layer), 0).r;
    return isVoid(h) ? VOID_HEIGHT : h;
}

// Slab test of the ray against [lo, hi] (cast.ts slab): (t0, t1) clipped to t >= 0; x > y: none.
vec2 slab(Ray r, vec3 lo, vec3 hi) {
    float t0 = 0.0, t1 = BIG;
    for (int k = 0; k < 3; ++k) {
        if (r.d[k] == 0.0) {
            if (r.o[k] < lo[k] || r.o[k] > hi[k]) return vec2(1.0, 0.0);
            continue;
        }
        float a = (lo[k] - r.o[k]) / r.d[k], b = (hi[k] - r.o[k]) / r.d[k];
        t0 = max(t0, min(a, b));
        t1 = min(t1, max(a, b));
        if (t0 > t1) return vec2(1.0, 0.0);
    }
    return vec2(t0, t1);
}

vec2 nodeSlab(Ray r, int n) {
    vec4 rect = field(n, 0);
    float bound = field(n, 1).x;
    if (isVoid(bound)) return vec2(1.0, 0.0);
    return slab(r, vec3(rect.xy, uZFloor - SLAB_EPS), vec3(rect.zw, bound + SLAB_EPS));
}

// Sample (j, q) of a drawn node's grid (q rows from the south): its own, the drawn neighbour's
// beyond the page, or the nearest own one (cast.ts sample).
// The layer of the drawn same-zoom neighbour (dx, dq) (dq: north), or -1.
float neighbourLayer(vec4 nbA, vec4 nbB, int dx, int dq) {
    if (dq == 0) return dx < 0 ? nbA.x : nbA.y;
    if (dx == 0) return dq < 0 ? nbA.z : nbA.w;
    if (dq < 0) return dx < 0 ? nbB.x : nbB.y;
    return dx < 0 ? nbB.z : nbB.w;
}

float sampleAt(int layer, vec4 nbA, vec4 nbB, int j, int q) {
    int T = uTileSize;
    if (j >= 0 && j < T && q >= 0 && q < T) return page(layer, j, q);
    int dx = j < 0 ? -1 : (j >= T ? 1 : 0);
    int dq = q < 0 ? -1 : (q >= T ? 1 : 0);
    float nb = neighbourLayer(nbA, nbB, dx, dq);
    if (nb >= 0.0) return page(int(nb), j - dx * T, q - dq * T);
    return page(layer, clamp(j, 0, T - 1), clamp(q, 0, T - 1));
}

// Smallest s in [0, smax] with a s^2 + b s + c <= 0, given c > 0; -1 when none (cast.ts firstNonPositive).
float firstNonPositive(float a, float b, float c, float smax) {
    float best = -1.0;
    if (abs(a) < 1.0e-12 * (abs(b) + abs(c) + 1.0)) {
        if (b != 0.0) { float r0 = -c / b; if (r0 >= 0.0 && r0 <= smax) best = r0; }
    } else {
        float disc = b * b - 4.0 * a * c;
        if (disc < 0.0) return -1.0;
        float q = -0.5 * (b + (b >= 0.0 ? 1.0 : -1.0) * sqrt(disc));
        float r1 = q / a;
        if (r1 >= 0.0 && r1 <= smax) best = r1;
        if (q != 0.0) {
            float r2 = c / q;
            if (r2 >= 0.0 && r2 <= smax && (best < 0.0 || r2 < best)) best = r2;
        }
    }
    if (best >= 0.0) return best;
    return a * smax * smax + b * smax + c <= 0.0 ? smax : -1.0;
}

// The exact bilinear test of cell (j, q) over [t0, t1] (cast.ts walk): the hit's t, or -1.
float patchHit(Ray r, int layer, vec4 nbA, vec4 nbB, vec2 org, float ts, int j, int q, float t0, float t1) {
    float h00 = sampleAt(layer, nbA, nbB, j, q), h10 = sampleAt(layer, nbA, nbB, j + 1, q);
    float h01 = sampleAt(layer, nbA, nbB, j, q + 1), h11 = sampleAt(layer, nbA, nbB, j + 1, q + 1);
    if (isVoid(h00) || isVoid(h10) || isVoid(h01) || isVoid(h11)) return -1.0;
    float z0 = r.o.z + r.d.z * t0;
    float u0 = (r.o.x + r.d.x * t0 - org.x) / ts - float(j);
    float v0 = (r.o.y + r.d.y * t0 - org.y) / ts - float(q);
    float du = r.d.x / ts, dv = r.d.y / ts;
    float A = h10 - h00, B = h01 - h00, K = h00 - h10 - h01 + h11;
    float a = -K * du * dv;
    float b = r.d.z - (A * du + B * dv + K * (u0 * dv + v0 * du));
    float cc = z0 - (h00 + A * u0 + B * v0 + K * u0 * v0);
    float ds = cc <= 0.0 ? 0.0 : firstNonPositive(a, b, cc, t1 - t0);
    return ds >= 0.0 ? t0 + ds : -1.0;
}

// The walk over a drawn node's cells from tEnter to tExit (cast.ts walk). steps: the budget left.
CutHit walk(Ray r, int n, float tEnter, float tExit, inout int steps) {
    CutHit none = CutHit(false, -1.0, -1, ivec2(0));
    int layer = int(field(n, 1).y);
    vec4 g = field(n, 2);
    ivec4 c = ivec4(field(n, 3));
    vec4 nbA = field(n, 4), nbB = field(n, 5);
    float ts = g.z;
    vec2 org = g.xy + (SURFACE == 1 ? vec2(0.5 * ts) : vec2(0.0));
    vec3 pe = r.o + r.d * tEnter;
    int j = clamp(int(floor((pe.x - org.x) / ts)), c.x, c.y);
    int q = clamp(int(floor((pe.y - org.y) / ts)), c.z, c.w);
    int stepX = r.d.x > 0.0 ? 1 : -1, stepY = r.d.y > 0.0 ? 1 : -1;
    float t0 = tEnter;
    while (steps > 0) {
        steps -= 1;
        // cell exits from the integer cell (no accumulated error)
        float tMaxX = r.d.x != 0.0 ? (org.x + float(j + (r.d.x > 0.0 ? 1 : 0)) * ts - r.o.x) / r.d.x : BIG;
        float tMaxY = r.d.y != 0.0 ? (org.y + float(q + (r.d.y > 0.0 ? 1 : 0)) * ts - r.o.y) / r.d.y : BIG;
        float t1 = min(min(tMaxX, tMaxY), tExit);
        if (t1 >= t0) {
            float z0 = r.o.z + r.d.z * t0;
            if (SURFACE == 0) {
                float h = page(layer, j, q);
                if (!isVoid(h)) {
                    if (z0 <= h) return CutHit(true, t0, n, ivec2(j, q));                 // a wall
                    if (r.o.z + r.d.z * t1 <= h) return CutHit(true, (h - r.o.z) / r.d.z, n, ivec2(j, q));  // the top
                }
            } else {
                float th = patchHit(r, layer, nbA, nbB, org, ts, j, q, t0, t1);
                if (th >= 0.0) return CutHit(true, th, n, ivec2(j, q));
            }
        }
        if (t1 >= tExit) return none;
        if (tMaxX < tMaxY) { j += stepX; t0 = tMaxX; } else { q += stepY; t0 = tMaxY; }
        if (j < c.x || j > c.y || q < c.z || q > c.w) return none;
    }
    gExhausted = true;
    return none;
}

// findMSB(x ^ y) + 1 of the cells' coordinates: the lowest chain level where they share a node
// (raycast.fragment.glsl's commonLevel; cells of different sign, -1 and 0 for bilinear: 32,
// which the callers clamp to the top level).
int commonLevel(ivec2 a, ivec2 b) {
    ivec2 d = a ^ b;
    int x = d.x | d.y;
    return x < 0 ? 32 : (x == 0 ? 0 : (floatBitsToInt(float(x)) >> 23) - 126);
}

// Bilinear: the bound of the cells of level-k node nd, k >= 1. A bilinear page's chain reduces
// the max of each cell 0..T-1's four samples (stream_render.leaf_max: the drawn east / north /
// north-east neighbour's samples beyond the page, else clamped), so a node with nd >= 0 is one
// fetch. Index -1 (per axis) is the half-texel band of cells -1 on the west / south side: those
// cells join the page's first samples (the own node 0's cells use them) to the neighbour's last
// ones (its last node's cells use them), or to the clamped own ones where no neighbour is drawn.
float chainNode(int layer, vec4 nbA, vec4 nbB, int mx, int my, int k) {
    int nk = uTileSize >> k;
    int dx = mx < 0 ? -1 : 0, dq = my < 0 ? -1 : 0;
    int l = layer;
    if (dx != 0 || dq != 0) {
        float nb = neighbourLayer(nbA, nbB, dx, dq);
        if (nb >= 0.0) { l = int(nb); mx -= dx * nk; my -= dq * nk; }
        else { mx = max(mx, 0); my = max(my, 0); }
    }
    gFetches += 1;
    return texelFetch(uPages, ivec3(mx, my, l), k).r;
}
float cellNodeMax(int layer, vec4 nbA, vec4 nbB, ivec2 nd, int k) {
    float m = chainNode(layer, nbA, nbB, nd.x, nd.y, k);
    if (nd.x < 0) m = max(m, chainNode(layer, nbA, nbB, 0, nd.y, k));
    if (nd.y < 0) m = max(m, chainNode(layer, nbA, nbB, nd.x, 0, k));
    if (nd.x < 0 && nd.y < 0) m = max(m, chainNode(layer, nbA, nbB, 0, 0, k));
    return m;
}

// The walk over a drawn node's cells with the page's max chain (Tevs et al. 2008 with ascend):
// the same cells in the same order as walk() where the ray may meet the surface; a node whose
// max lies below the ray over the node is stepped over whole. Level k of a layer is the max of
// 2^k x 2^k leaf cells (the chain may include cells outside the node's rectangle: a larger bound,
// never a smaller one); voxel cells are samples, bilinear cells take cellNodeMax. c is always
// the level-0 cell holding the ray at t.
CutHit walkMaxMip(Ray r, int n, float tEnter, float tExit, inout int steps) {
    CutHit none = CutHit(false, -1.0, -1, ivec2(0));
    int layer = int(field(n, 1).y);
    vec4 g = field(n, 2);
    ivec4 cr = ivec4(field(n, 3));
    vec4 nbA = field(n, 4), nbB = field(n, 5);
    float ts = g.z;
    vec2 org = g.xy + (SURFACE == 1 ? vec2(0.5 * ts) : vec2(0.0));
    ivec2 lo0 = cr.xz, hi0 = cr.yw;
    ivec2 stp = ivec2(r.d.x > 0.0 ? 1 : -1, r.d.y > 0.0 ? 1 : -1);
    ivec2 fwd = max(stp, ivec2(0));
    vec3 pe = r.o + r.d * tEnter, px = r.o + r.d * tExit;
    ivec2 c = clamp(ivec2(floor((pe.xy - org) / ts)), lo0, hi0);
    ivec2 cEnd = clamp(ivec2(floor((px.xy - org) / ts)), lo0, hi0);
    int k = min(uLevels, commonLevel(c, cEnd));
    float t = tEnter;
    while (steps > 0) {
        steps -= 1;
        ivec2 nd = c >> k;
        float span = ts * float(1 << k);
        float tmx = r.d.x != 0.0 ? (org.x + float(nd.x + fwd.x) * span - r.o.x) / r.d.x : BIG;
        float tmy = r.d.y != 0.0 ? (org.y + float(nd.y + fwd.y) * span - r.o.y) / r.d.y : BIG;
        float te = max(min(min(tmx, tmy), tExit), t);
        float za = r.o.z + r.d.z * t, zb = r.o.z + r.d.z * te;
        if (SURFACE == 1 && k == 0) {
            // a bilinear leaf: the exact patch test (its four samples are its bound)
            float th = patchHit(r, layer, nbA, nbB, org, ts, c.x, c.y, t, te);
            if (th >= 0.0) return CutHit(true, th, n, c);
        } else {
            float m;
            if (SURFACE == 0) { gFetches += 1; m = texelFetch(uPages, ivec3(nd, layer), k).r; }
            else m = cellNodeMax(layer, nbA, nbB, nd, k);
            if (!isVoid(m) && min(za, zb) <= m) {
                if (k > 0) { k -= 1; continue; }                       // descend (c stays)
                // a voxel leaf the ray meets at or below its top: the wall at t or the top face
                return CutHit(true, za <= m ? t : (m - r.o.z) / r.d.z, n, c);
            }
        }
        // step over the node, to the next cell, and ascend to the level below their shared node
        if (te >= tExit) return none;
        ivec2 lo = nd << k, hi = lo + ((1 << k) - 1);
        ivec2 cOld = c;
        vec2 pt = (r.o.xy + r.d.xy * te - org) / ts;
        // the other axis from the exit point, inside the node and the walk's cells
        if (tmx < tmy) {
            c.x = stp.x > 0 ? hi.x + 1 : lo.x - 1;
            c.y = clamp(int(floor(pt.y)), max(lo.y, lo0.y), min(hi.y, hi0.y));
        } else {
            c.y = stp.y > 0 ? hi.y + 1 : lo.y - 1;
            c.x = clamp(int(floor(pt.x)), max(lo.x, lo0.x), min(hi.x, hi0.x));
        }
        t = te;
        if (any(lessThan(c, lo0)) || any(greaterThan(c, hi0))) return none;
        k = min(uLevels, max(k, commonLevel(cOld, c) - 1));
    }
    gExhausted = true;
    return none;
}

// The first hit of a ray with the cut (cast.ts cast / visit), front to back through the node tree.
CutHit castCut(Ray r) {
    CutHit none = CutHit(false, -1.0, -1, ivec2(0));
    int sNode[STACK];
    vec2 sT[STACK];
    int sp = 0;
    vec2 rs = nodeSlab(r, 0);
    if (rs.x <= rs.y) { sNode[0] = 0; sT[0] = rs; sp = 1; }
    int steps = uMaxSteps;
    while (sp > 0) {
        if (steps <= 0) { gExhausted = true; return none; }
        steps -= 1;
        sp -= 1;
        int n = sNode[sp];
        vec2 tt = sT[sp];
        vec4 f1 = field(n, 1);
        if (f1.y >= 0.0) {
            CutHit h = MODE == 2 ? walkMaxMip(r, n, tt.x, tt.y, steps) : walk(r, n, tt.x, tt.y, steps);
            if (h.hit) return h;
            continue;
        }
        // the four child slots (SW, SE, NW, NE): boxes from the parent's rectangle, tile origin and
        // field 6's bounds; those the ray meets sorted by entry, pushed farthest first
        int first = int(f1.z);
        vec4 rect = field(n, 0);
        vec4 g = field(n, 2);
        vec4 kb = field(n, 6);
        float hs = 0.5 * g.z * float(uTileSize);   // half the tile's side
        int kn[4];
        vec2 kt[4];
        int m = 0;
        for (int i = 0; i < 4; ++i) {
            float bound = kb[i];
            if (isVoid(bound)) continue;
            vec2 lo = max(g.xy + vec2(float(i & 1), float(i >> 1)) * hs, rect.xy);
            vec2 hi = min(g.xy + vec2(float((i & 1) + 1), float((i >> 1) + 1)) * hs, rect.zw);
            vec2 s = slab(r, vec3(lo, uZFloor - SLAB_EPS), vec3(hi, bound + SLAB_EPS));
            if (s.x > s.y) continue;
            int k = m;
            while (k > 0 && kt[k - 1].x < s.x) { kn[k] = kn[k - 1]; kt[k] = kt[k - 1]; k -= 1; }   // descending entry
            kn[k] = first + i;
            kt[k] = s;
            m += 1;
        }
        for (int i = 0; i < 4; ++i) {
            if (i >= m) break;
            if (sp >= STACK) { gExhausted = true; return none; }
            sNode[sp] = kn[i];
            sT[sp] = kt[i];
            sp += 1;
        }
    }
    return none;
}

Ray primaryRay() {
    vec2 ndc = gl_FragCoord.xy / uViewport * 2.0 - 1.0;
    vec4 a = uInvViewProj * vec4(ndc, -1.0, 1.0);
    vec4 b = uInvViewProj * vec4(ndc, 1.0, 1.0);
    vec3 pn = a.xyz / a.w, pf = b.xyz / b.w;
    if (uOrtho) return Ray(pn - uViewDir * dot(pn - uCameraTexel, uViewDir), uViewDir);
    return Ray(uCameraTexel, normalize(pf - uCameraTexel));
}

// Shading normal at a hit: voxel, the face nearest the point; bilinear, the patch's gradient.
vec3 normalAt(vec3 p, CutHit h) {
    int layer = int(field(h.node, 1).y);
    vec4 g = field(h.node, 2);
    float ts = g.z;
    if (SURFACE == 0) {
        vec2 f = (p.xy - g.xy) / ts - vec2(h.cell);
        float top = abs(p.z - page(layer, h.cell.x, h.cell.y)) / ts;
        float best = top;
        vec3 n = vec3(0.0, 0.0, 1.0);
        if (f.x < best) { best = f.x; n = vec3(-1.0, 0.0, 0.0); }
        if (1.0 - f.x < best) { best = 1.0 - f.x; n = vec3(1.0, 0.0, 0.0); }
        if (f.y < best) { best = f.y; n = vec3(0.0, -1.0, 0.0); }
        if (1.0 - f.y < best) { n = vec3(0.0, 1.0, 0.0); }
        return n;
    }
    vec4 nbA = field(h.node, 4), nbB = field(h.node, 5);
    vec2 f = clamp((p.xy - g.xy - vec2(0.5 * ts)) / ts - vec2(h.cell), 0.0, 1.0);
    float h00 = sampleAt(layer, nbA, nbB, h.cell.x, h.cell.y), h10 = sampleAt(layer, nbA, nbB, h.cell.x + 1, h.cell.y);
    float h01 = sampleAt(layer, nbA, nbB, h.cell.x, h.cell.y + 1), h11 = sampleAt(layer, nbA, nbB, h.cell.x + 1, h.cell.y + 1);
    float e = h00 - h10 - h01 + h11;
    float dx = ((h10 - h00) + e * f.y) / ts, dy = ((h01 - h00) + e * f.x) / ts;
    return normalize(vec3(-dx, -dy, 1.0));
}

vec3 sky(vec3 d) { return mix(vec3(0.75, 0.82, 0.90), vec3(0.30, 0.48, 0.78), clamp(d.z, 0.0, 1.0)); }

void main() {
    gExhausted = false;
    gFetches = 0;
    Ray r = primaryRay();
    CutHit h = castCut(r);
    vec3 colour = sky(r.d);
    bool shadowed = false;
    vec3 p = r.o + r.d * h.t;
    if (h.hit) {
        vec3 n = normalAt(p, h);
        vec3 albedo;
        if (uHasColour) {
            int layer = int(field(h.node, 1).y);
            ivec2 tx = clamp(ivec2(floor((p.xy - field(h.node, 2).xy) / field(h.node, 2).z)), ivec2(0), ivec2(uTileSize - 1));
            albedo = texelFetch(uPageColour, ivec3(tx, layer), 0).rgb;
        } else {
            albedo = mix(vec3(0.30, 0.45, 0.25), vec3(0.92, 0.90, 0.86), clamp((p.z - uZFloor) / max(uZTop - uZFloor, 1e-6), 0.0, 1.0));
        }
        float lambert = max(dot(n, uSun), 0.0);
        if (SHADOWS == 1) {
            CutHit s = castCut(Ray(p + n * SHADOW_OFFSET, uSun));
            shadowed = s.hit;
        }
        colour = albedo * (uAmbient + (1.0 - uAmbient) * (shadowed ? 0.0 : lambert));
    }
    float flags = (h.hit ? 1.0 : 0.0) + (gExhausted ? 2.0 : 0.0) + (shadowed ? 4.0 : 0.0) + 8.0 * float(min(gFetches, 1 << 20));
    oColour = vec4(colour, 1.0);
    oOriginT = vec4(r.o, h.hit ? h.t : -1.0);
    oDirNode = vec4(r.d, h.hit ? float(h.node) : -1.0);
    oPosFlags = vec4(h.hit ? p : vec3(0.0), flags);
}
