// _stream_cast.glsl: included by stream.fragment.glsl (after its uniforms, constants and structs);
// the descent over the drawn cut: node fields, page samples, the walks (classic, dda, maxmip) and castCut().

CutHit noHit() { return CutHit(false, -1.0, -1, ivec2(0), 0, 1.0, false, vec2(0.0)); }

// The period copy being cast (WRAP: the copy's offset from the window, frame units; 0 otherwise):
// castCut sets it, occluder() records it with the first hit.
vec2 gShift = vec2(0.0);

// A bilinear hit at the entry of its cell with the ray more than this below the patch there (frame
// units): the ray came in under the surface, through a node's border (a coarser or finer neighbour lower than this node) or up out of a hole: a wall hit.
const float WALL_EPS = 1.0e-3;

// Fetch counting (gFetches: the heat view and the dump): every texel fetch of the height pages and
// the node table counts, of kind 1 a node-table field, 2 a page sample (level 0), 3 a max-chain
// node (levels 1..); the colour's are kind 4 (_stream_surface.glsl colourCounted). For measurements (bench_render's breakdown) two #defines narrow it:
// FETCH_KIND k counts only kind k (0: all), FETCH_CAST_ONLY true only the fetches inside castCut
// (the traversal of every ray; not the hit's normal, the water bed or the box tests in main).
#ifndef FETCH_KIND
#define FETCH_KIND 0
#endif
#ifndef FETCH_CAST_ONLY
#define FETCH_CAST_ONLY false
#endif
bool gInCast = false;
void countedN(int kind, int n) {
    if ((FETCH_KIND == 0 || FETCH_KIND == kind) && (!FETCH_CAST_ONLY || gInCast)) gFetches += n;
}
void counted(int kind) { countedN(kind, 1); }

vec4 field(int n, int k) {
    counted(1);
    int i = n * NODE_FIELDS + k;
    return texelFetch(uNodes, ivec2(i % NODE_ROW, i / NODE_ROW), 0);
}

float page(int layer, int j, int q) {
    counted(2);
    float h = texelFetch(uPages, ivec3(j, q, layer), 0).r;
    return isVoid(h) ? VOID_HEIGHT : h;
}

// An occluding cell at ray parameter th: the first one is the hit. True when the cast may stop.
// wall: a bilinear hit on the side of its cell (see WALL_EPS).
bool occluder(inout CutHit h, float th, int n, ivec2 cell, int want, bool wall) {
    if (h.occluders == 0) { h.hit = true; h.t = th; h.node = n; h.cell = cell; h.wall = wall; h.shift = gShift; }
    h.occluders += 1;
    return h.occluders >= want;
}

// A cell the ray crossed above the surface, ending at tb, with least clearance clr (penumbra).
void soften(inout CutHit h, float clr, float tb) {
    if (tb > uPenumbraMinT && clr < BIG) h.penumbra = min(h.penumbra, uPenumbraK * max(clr, 0.0) / tb);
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

// ---- the box the rays are clipped to, and the normals of hits on its faces and on walls ---------

// The ray box: the root's rectangle (WRAP: uWrapMin..uWrapMax, the window and wrapPeriods
// periods beyond every side) x [uZFloor, the root's bound] (each side SLAB_EPS out).
void rayBox(out vec3 lo, out vec3 hi) {
    vec4 rect = WRAP ? vec4(uWrapMin, uWrapMax) : field(0, 0);
    lo = vec3(rect.xy, uZFloor - SLAB_EPS);
    hi = vec3(rect.zw, field(0, 1).x + SLAB_EPS);
}

// (t0, t1) of the ray in the ray box raised to the water plane (main's water test).
vec2 waterSlab(Ray r) {
    vec3 lo, hi;
    rayBox(lo, hi);
    hi.z = max(hi.z, uWaterLevel + SLAB_EPS);
    return slab(r, lo, hi);
}


// (t0, t1) of the ray in the ray box, clipped to t >= 0 (x > y: none).
vec2 rayBoxSlab(Ray r) {
    vec3 lo, hi;
    rayBox(lo, hi);
    return slab(r, lo, hi);
}

// Outward normal of the ray box's face the ray enters through (the axis of the latest entry).
vec3 entryFaceNormal(Ray r) {
    vec3 lo, hi;
    rayBox(lo, hi);
    vec3 e = vec3(-BIG);
    for (int k = 0; k < 3; ++k)
        if (r.d[k] != 0.0) e[k] = min((lo[k] - r.o[k]) / r.d[k], (hi[k] - r.o[k]) / r.d[k]);
    if (e.z >= e.x && e.z >= e.y) return vec3(0.0, 0.0, r.d.z > 0.0 ? -1.0 : 1.0);
    if (e.x >= e.y) return vec3(r.d.x > 0.0 ? -1.0 : 1.0, 0.0, 0.0);
    return vec3(0.0, r.d.y > 0.0 ? -1.0 : 1.0, 0.0);
}

// Outward normal of the side of a bilinear hit's cell, clipped to its node's rectangle, that the
// ray entered through (the axis it crossed last): at a
// node border that is the border, after a hole the cell's side.
vec3 wallNormal(Ray r, CutHit h) {
    vec4 rect = field(h.node, 0);
    vec4 g = field(h.node, 2);
    float ts = g.z;
    vec2 org = g.xy + vec2(0.5 * ts);
    vec2 lo = max(org + vec2(h.cell) * ts, rect.xy), hi = min(org + vec2(h.cell + 1) * ts, rect.zw);
    vec2 side = vec2(r.d.x > 0.0 ? lo.x : hi.x, r.d.y > 0.0 ? lo.y : hi.y);
    vec2 o = r.o.xy - h.shift;
    float tx = r.d.x != 0.0 ? (side.x - o.x) / r.d.x : -BIG;
    float ty = r.d.y != 0.0 ? (side.y - o.y) / r.d.y : -BIG;
    return tx >= ty ? vec3(r.d.x > 0.0 ? -1.0 : 1.0, 0.0, 0.0) : vec3(0.0, r.d.y > 0.0 ? -1.0 : 1.0, 0.0);
}

// WRAP: frame point xy in the window (its period copy's point); else xy.
vec2 wrapPoint(vec2 xy) {
    if (!WRAP) return xy;
    xy -= floor(xy / uPeriod) * uPeriod;
    return mix(xy, vec2(0.0), greaterThanEqual(xy, uPeriod));   // xy just below a period's multiple
}

// The drawn node holding frame point xy (_stream_surface.glsl).
int drawnAt(vec2 xy);

// Sample (j, q) of a drawn node's grid (q rows from the south): its own, the drawn neighbour's
// beyond the page, or the nearest own one (cast.ts sample).
// The layer of the drawn same-zoom neighbour (dx, dq) (dq: north), or -1.
float neighbourLayer(vec4 nbA, vec4 nbB, int dx, int dq) {
    if (dq == 0) return dx < 0 ? nbA.x : nbA.y;
    if (dx == 0) return dq < 0 ? nbA.z : nbA.w;
    if (dq < 0) return dx < 0 ? nbB.x : nbB.y;
    return dx < 0 ? nbB.z : nbB.w;
}

// The texel (j', q', layer) that sample (j, q) of a drawn node's grid reads (q rows from the
// south): its own, the drawn same-zoom neighbour's beyond the page, or the nearest own one
// (cast.ts sample). WRAP (docs/streaming.md "Wrap"): a sample whose point (org + (j, q) ts, the
// texel's centre) lies outside the window is the drawn same-zoom node's sample at its period copy
// in the window (drawnAt there), where the window's side is a multiple of the texel along each
// axis it is outside on (so the grid continues across the seam; always at max zoom); else the rule
// above (the neighbour or clamped: the half-texel band at the seam then ends in a wall).
// stream_render.cut_sample's rule. Only the address: the callers fetch (one texelFetch a sample,
// so that a SIMD host that runs every branch, llvmpipe, pays one fetch and not three).
ivec3 sampleTexel(int layer, vec4 nbA, vec4 nbB, vec2 org, float ts, int j, int q) {
    int T = uTileSize;
    if (WRAP) {
        vec2 sp = org + vec2(float(j), float(q)) * ts;
        bvec2 outside = bvec2(sp.x < 0.0 || sp.x >= uPeriod.x, sp.y < 0.0 || sp.y >= uPeriod.y);
        bvec2 grid = equal(mod(uPeriod, ts), vec2(0.0));
        if (any(outside) && (!outside.x || grid.x) && (!outside.y || grid.y)) {
            vec2 w = wrapPoint(sp);
            int m = drawnAt(w);
            if (m >= 0) {
                vec4 gm = field(m, 2);
                if (gm.z == ts) return ivec3(ivec2(floor((w - gm.xy) / ts)), int(field(m, 1).y));
            }
        }
    }
    if (j >= 0 && j < T && q >= 0 && q < T) return ivec3(j, q, layer);
    int dx = j < 0 ? -1 : (j >= T ? 1 : 0);
    int dq = q < 0 ? -1 : (q >= T ? 1 : 0);
    float nb = neighbourLayer(nbA, nbB, dx, dq);
    if (nb >= 0.0) return ivec3(j - dx * T, q - dq * T, int(nb));
    return ivec3(clamp(j, 0, T - 1), clamp(q, 0, T - 1), layer);
}

// Sample (j, q) of a drawn node's grid (sampleTexel's texel; VOID_HEIGHT for a hole).
float sampleAt(int layer, vec4 nbA, vec4 nbB, vec2 org, float ts, int j, int q) {
    ivec3 a = sampleTexel(layer, nbA, nbB, org, ts, j, q);
    return page(a.z, a.x, a.y);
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

// The exact bilinear test of cell (j, q) over [t0, t1] (cast.ts walk): the hit's t, or -1; clr
// receives the least height of the ray above the patch over [t0, t1] where there is no hit (BIG
// over a hole), for the penumbra; wall: a hit at t0 more than
// WALL_EPS below the patch (the ray entered the cell under its surface).
// h00, h10, h01, h11: the cell's samples (j, q), (j + 1, q), (j, q + 1), (j + 1, q + 1).
float patchHitAt(Ray r, float h00, float h10, float h01, float h11, vec2 org, float ts, int j, int q, float t0,
                 float t1, out float clr, out bool wall) {
    clr = BIG;
    wall = false;
    if (isVoid(h00) || isVoid(h10) || isVoid(h01) || isVoid(h11)) return -1.0;
    float z0 = r.o.z + r.d.z * t0;
    float u0 = (r.o.x + r.d.x * t0 - org.x) / ts - float(j);
    float v0 = (r.o.y + r.d.y * t0 - org.y) / ts - float(q);
    float du = r.d.x / ts, dv = r.d.y / ts;
    float A = h10 - h00, B = h01 - h00, K = h00 - h10 - h01 + h11;
    float a = -K * du * dv;
    float b = r.d.z - (A * du + B * dv + K * (u0 * dv + v0 * du));
    float cc = z0 - (h00 + A * u0 + B * v0 + K * u0 * v0);
    float L = t1 - t0;
    wall = cc < -WALL_EPS;
    float ds = cc <= 0.0 ? 0.0 : firstNonPositive(a, b, cc, L);
    if (ds >= 0.0) return t0 + ds;
    // no crossing: the least of f over [0, L] (its ends, or the vertex of an upward parabola)
    clr = min(cc, (a * L + b) * L + cc);
    float sv = a > 0.0 ? -b / (2.0 * a) : -1.0;
    if (sv > 0.0 && sv < L) clr = min(clr, (a * sv + b) * sv + cc);
    return -1.0;
}
float patchHit(Ray r, int layer, vec4 nbA, vec4 nbB, vec2 org, float ts, int j, int q, float t0, float t1,
               out float clr, out bool wall) {
    float h00 = sampleAt(layer, nbA, nbB, org, ts, j, q), h10 = sampleAt(layer, nbA, nbB, org, ts, j + 1, q);
    float h01 = sampleAt(layer, nbA, nbB, org, ts, j, q + 1), h11 = sampleAt(layer, nbA, nbB, org, ts, j + 1, q + 1);
    return patchHitAt(r, h00, h10, h01, h11, org, ts, j, q, t0, t1, clr, wall);
}

// The walk over a drawn node's cells from tEnter to tExit (cast.ts walk). steps: the budget left.
// Every cell the ray crosses, in order: an occluding one counts (occluder), a clear one softens
// the penumbra (pen). True when the cast may stop (enough occluders, a black penumbra, the budget).
bool walk(Ray r, int n, vec4 f1, vec4 g, vec4 f3, vec4 nbA, vec4 nbB, float tEnter, float tExit, int want, bool pen, inout int steps, inout CutHit h) {
    int layer = int(f1.y);
    ivec4 c = ivec4(f3);
    float ts = g.z;
    vec2 org = g.xy + (SURFACE == 1 ? vec2(0.5 * ts) : vec2(0.0));
    vec3 pe = r.o + r.d * tEnter;
    int j = clamp(int(floor((pe.x - org.x) / ts)), c.x, c.y);
    int q = clamp(int(floor((pe.y - org.y) / ts)), c.z, c.w);
    int stepX = r.d.x > 0.0 ? 1 : -1, stepY = r.d.y > 0.0 ? 1 : -1;
    float t0 = tEnter;
    // bilinear: the cell's samples s00, s10, s01, s11 ((j, q), (j + 1, q), (j, q + 1), (j + 1, q + 1))
    // carry from cell to cell: a step fetches the two on the cell's far side (2 fetches a cell, not
    // 4). Before the first cell, (j, q) and (j + 1, q) stand as the top of the cell south of it
    // (as if the walk had stepped north into it); fetched only where a step is left, so a walk cut
    // short by the budget fetches no more than its prefix of the full walk.
    float s00 = 0.0, s10 = 0.0, s01 = 0.0, s11 = 0.0;
    bool alongX = false;            // the last step's axis (x, else y: north before the first cell)
    bool ahead = true;              // the last step's direction (east / north)
    if (SURFACE == 1 && steps > 0) {
        s01 = sampleAt(layer, nbA, nbB, org, ts, j, q);
        s11 = sampleAt(layer, nbA, nbB, org, ts, j + 1, q);
    }
    while (steps > 0) {
        steps -= 1;
        if (SURFACE == 1) {
            // the near side from the last cell's far side; the far side's two samples fetched
            if (alongX) { if (ahead) { s00 = s10; s01 = s11; } else { s10 = s00; s11 = s01; } }
            else { if (ahead) { s00 = s01; s10 = s11; } else { s01 = s00; s11 = s10; } }
            ivec2 pa = alongX ? ivec2(j + (ahead ? 1 : 0), q) : ivec2(j, q + (ahead ? 1 : 0));
            ivec2 pb = pa + (alongX ? ivec2(0, 1) : ivec2(1, 0));
            float va = sampleAt(layer, nbA, nbB, org, ts, pa.x, pa.y), vb = sampleAt(layer, nbA, nbB, org, ts, pb.x, pb.y);
            if (alongX) { if (ahead) { s10 = va; s11 = vb; } else { s00 = va; s01 = vb; } }
            else { if (ahead) { s01 = va; s11 = vb; } else { s00 = va; s10 = vb; } }
        }
        // cell exits from the integer cell (no accumulated error)
        float tMaxX = r.d.x != 0.0 ? (org.x + float(j + (r.d.x > 0.0 ? 1 : 0)) * ts - r.o.x) / r.d.x : BIG;
        float tMaxY = r.d.y != 0.0 ? (org.y + float(q + (r.d.y > 0.0 ? 1 : 0)) * ts - r.o.y) / r.d.y : BIG;
        float t1 = min(min(tMaxX, tMaxY), tExit);
        if (t1 >= t0) {
            float z0 = r.o.z + r.d.z * t0;
            if (SURFACE == 0) {
                float hv = page(layer, j, q);
                if (!isVoid(hv)) {
                    float z1 = r.o.z + r.d.z * t1;
                    if (z0 <= hv) { if (occluder(h, t0, n, ivec2(j, q), want, false)) return true; }    // a wall
                    else if (z1 <= hv) { if (occluder(h, (hv - r.o.z) / r.d.z, n, ivec2(j, q), want, false)) return true; }  // the top
                    else if (pen) soften(h, min(z0, z1) - hv, t1);
                }
            } else {
                float clr;
                bool wall;
                float th = patchHitAt(r, s00, s10, s01, s11, org, ts, j, q, t0, t1, clr, wall);
                if (th >= 0.0) { if (occluder(h, th, n, ivec2(j, q), want, wall)) return true; }
                else if (pen) soften(h, clr, t1);
            }
            if (pen && h.penumbra <= 0.0) return true;
        }
        if (t1 >= tExit) return false;
        alongX = tMaxX < tMaxY;
        ahead = alongX ? stepX > 0 : stepY > 0;
        if (alongX) { j += stepX; t0 = tMaxX; } else { q += stepY; t0 = tMaxY; }
        if (j < c.x || j > c.y || q < c.z || q > c.w) return false;
    }
    gExhausted = true;
    return true;
}

// classic (MODE 0) inside a drawn node: samples at the ray parameters
// t0 + i dt with dt = the node's texel / the direction's largest component (one texel of this
// level per step) and t0 the ray's entry into the root, so a one-level cut marches exactly as the
// single texture does; each sample point below the node's surface (voxel: its cell; bilinear: the
// interpolated four samples) occludes. samples: the budget of the march (uClassicSteps).
bool walkClassic(Ray r, int n, vec4 f1, vec4 g, vec4 f3, vec4 nbA, vec4 nbB, float tEnter, float tExit, float tRoot, int want, inout int samples,
                 inout CutHit h) {
    int layer = int(f1.y);
    ivec4 c = ivec4(f3);
    float ts = g.z;
    vec2 org = g.xy + (SURFACE == 1 ? vec2(0.5 * ts) : vec2(0.0));
    float dt = ts / max(max(abs(r.d.x), abs(r.d.y)), abs(r.d.z));
    float i = max(ceil((tEnter - tRoot) / dt), 0.0);
    while (true) {
        float t = tRoot + i * dt;
        i += 1.0;
        if (t > tExit) return false;
        if (samples <= 0) { gExhausted = true; return true; }
        samples -= 1;
        vec3 p = r.o + r.d * t;
        vec2 u = (p.xy - org) / ts;
        int j = clamp(int(floor(u.x)), c.x, c.y), q = clamp(int(floor(u.y)), c.z, c.w);
        float s;
        if (SURFACE == 0) {
            s = page(layer, j, q);
        } else {
            vec2 f = u - vec2(float(j), float(q));
            float a = sampleAt(layer, nbA, nbB, org, ts, j, q), b = sampleAt(layer, nbA, nbB, org, ts, j + 1, q);
            float d = sampleAt(layer, nbA, nbB, org, ts, j, q + 1), e = sampleAt(layer, nbA, nbB, org, ts, j + 1, q + 1);
            s = (isVoid(a) || isVoid(b) || isVoid(d) || isVoid(e)) ? VOID_HEIGHT
                : mix(mix(a, b, f.x), mix(d, e, f.x), f.y);
        }
        if (!isVoid(s) && p.z < s && occluder(h, t, n, ivec2(j, q), want, false)) return true;
    }
    return false;
}

// findMSB(x ^ y) + 1 of the cells' coordinates: the lowest chain level where they share a node
// (cells of different sign, -1 and 0 for bilinear: 32,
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
// The texel (x, y, layer) of chain node (mx, my) at level k that chainNode reads; layer -1: BIG
// (WRAP, a band whose samples may come from across the seam).
ivec3 chainTexel(int layer, vec4 nbA, vec4 nbB, int mx, int my, int k) {
    int nk = uTileSize >> k;
    int dx = mx < 0 ? -1 : 0, dq = my < 0 ? -1 : 0;
    int l = layer;
    if (dx != 0 || dq != 0) {
        float nb = neighbourLayer(nbA, nbB, dx, dq);
        if (nb >= 0.0) { l = int(nb); mx -= dx * nk; my -= dq * nk; }
        else if (WRAP) return ivec3(0, 0, -1);         // its samples may come from across the seam: test it exactly
        else { mx = max(mx, 0); my = max(my, 0); }
    }
    return ivec3(mx, my, l);
}
// cellNodeMax's texels (a: the node's own, b, c, d: the band's other nodes, a where none): the
// node nd, and for index -1 on an axis also the page's node 0 on that axis (and on both: (0, 0));
// count: how many of them differ from a's slot (the fetches the rule needs).
void cellNodeTexels(int layer, vec4 nbA, vec4 nbB, ivec2 nd, int k, out ivec3 a, out ivec3 b, out ivec3 c,
                    out ivec3 d, out int count) {
    a = chainTexel(layer, nbA, nbB, nd.x, nd.y, k);
    b = nd.x < 0 ? chainTexel(layer, nbA, nbB, 0, nd.y, k) : a;
    c = nd.y < 0 ? chainTexel(layer, nbA, nbB, nd.x, 0, k) : a;
    d = nd.x < 0 && nd.y < 0 ? chainTexel(layer, nbA, nbB, 0, 0, k) : a;
    count = (a.z >= 0 ? 1 : 0) + (nd.x < 0 && b.z >= 0 ? 1 : 0) + (nd.y < 0 && c.z >= 0 ? 1 : 0)
          + (nd.x < 0 && nd.y < 0 && d.z >= 0 ? 1 : 0);
}
// Level k texel a of the pages (a.z < 0: BIG).
float chainValue(ivec3 a, int k) { return a.z < 0 ? BIG : texelFetch(uPages, ivec3(a.xy, max(a.z, 0)), k).r; }
float cellNodeMax(int layer, vec4 nbA, vec4 nbB, ivec2 nd, int k) {
    ivec3 a, b, c, d;
    int count;
    cellNodeTexels(layer, nbA, nbB, nd, k, a, b, c, d, count);
    countedN(3, count);
    return max(max(chainValue(a, k), chainValue(b, k)), max(chainValue(c, k), chainValue(d, k)));
}

// Step a maxmip walk over chain node nd (level k, exits tmx / tmy, te = the ray's exit from it)
// to the next cell, and ascend to the level below their shared node. True when the walk leaves the
// drawn node.
bool stepOver(Ray r, ivec2 nd, float tmx, float tmy, float te, float tExit, vec2 org, float ts, ivec2 lo0,
              ivec2 hi0, ivec2 stp, inout ivec2 c, inout float t, inout int k) {
    if (te >= tExit) return true;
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
    if (any(lessThan(c, lo0)) || any(greaterThan(c, hi0))) return true;
    k = min(uLevels, max(k, commonLevel(cOld, c) - 1));
    return false;
}

// The walk over a drawn node's cells with the page's max chain (Tevs et al. 2008 with ascend):
// the same cells in the same order as walk() where the ray may meet the surface; a node whose
// max lies below the ray over the node is stepped over whole. Level k of a layer is the max of
// 2^k x 2^k leaf cells (the chain may include cells outside the node's rectangle: a larger bound,
// never a smaller one); voxel cells are samples, bilinear cells take cellNodeMax. c is always
// the level-0 cell holding the ray at t. Penumbra rays (pen) also descend into a node the ray
// passes above where k * (its clearance over the node) / (the node's exit t) could lower the
// penumbra (exact: every cell inside has at least that clearance
// and ends by then), so the penumbra equals walk()'s. One step of the budget a node visited.
// While-while (as the retired single-texture program's): the inner loop takes the one-fetch steps
// (every voxel step; bilinear chain nodes inside the page), the outer one the four-fetch step
// after it (a bilinear leaf's patch test, or a chain node of the -1 band: cellNodeMax), so the
// patch test's code is not run, masked, at every chain step on a SIMD host.
bool walkMaxMip(Ray r, int n, vec4 f1, vec4 g, vec4 f3, vec4 nbA, vec4 nbB, float tEnter, float tExit, int want,
                bool pen, inout int steps, inout CutHit h) {
    int layer = int(f1.y);
    ivec4 cr = ivec4(f3);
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
    while (true) {
        ivec2 nd;
        while (true) {
            if (steps <= 0) { gExhausted = true; return true; }
            nd = c >> k;
            if (SURFACE == 1 && (k == 0 || nd.x < 0 || nd.y < 0)) break;      // the four-fetch step below
            steps -= 1;
            float span = ts * float(1 << k);
            float tmx = r.d.x != 0.0 ? (org.x + float(nd.x + fwd.x) * span - r.o.x) / r.d.x : BIG;
            float tmy = r.d.y != 0.0 ? (org.y + float(nd.y + fwd.y) * span - r.o.y) / r.d.y : BIG;
            float te = max(min(min(tmx, tmy), tExit), t);
            float za = r.o.z + r.d.z * t, zb = r.o.z + r.d.z * te;
            counted(k == 0 ? 2 : 3);
            float m = texelFetch(uPages, ivec3(nd, layer), k).r;     // bilinear: cellNodeMax of a node inside the page
            float zmin = min(za, zb);
            bool meet = !isVoid(m) && zmin <= m;
            bool refine = meet || (pen && !isVoid(m) && te > uPenumbraMinT && uPenumbraK * (zmin - m) < h.penumbra * te);
            if (refine && k > 0) { k -= 1; continue; }                 // descend (c stays)
            if (SURFACE == 0) {         // (bilinear: k >= 1 here, so refine descended)
                // a voxel leaf the ray meets at or below its top: the wall at t or the top face
                if (meet) { if (occluder(h, za <= m ? t : (m - r.o.z) / r.d.z, n, c, want, false)) return true; }
                else if (refine) soften(h, zmin - m, te);
                if (pen && h.penumbra <= 0.0) return true;
            }
            if (stepOver(r, nd, tmx, tmy, te, tExit, org, ts, lo0, hi0, stp, c, t, k)) return false;
        }
        if (SURFACE == 1) {
            // a bilinear leaf (k = 0) or a chain node of the -1 band: its four texels (a leaf's
            // samples, cellNodeMax's nodes), fetched in one place
            steps -= 1;
            bool leaf = k == 0;
            float span = ts * float(1 << k);
            float tmx = r.d.x != 0.0 ? (org.x + float(nd.x + fwd.x) * span - r.o.x) / r.d.x : BIG;
            float tmy = r.d.y != 0.0 ? (org.y + float(nd.y + fwd.y) * span - r.o.y) / r.d.y : BIG;
            float te = max(min(min(tmx, tmy), tExit), t);
            float za = r.o.z + r.d.z * t, zb = r.o.z + r.d.z * te;
            ivec3 a, b, e, d;
            int count = 4;
            if (leaf) {
                a = sampleTexel(layer, nbA, nbB, org, ts, c.x, c.y);
                b = sampleTexel(layer, nbA, nbB, org, ts, c.x + 1, c.y);
                e = sampleTexel(layer, nbA, nbB, org, ts, c.x, c.y + 1);
                d = sampleTexel(layer, nbA, nbB, org, ts, c.x + 1, c.y + 1);
            } else {
                cellNodeTexels(layer, nbA, nbB, nd, k, a, b, e, d, count);
            }
            countedN(leaf ? 2 : 3, count);
            float va = chainValue(a, k), vb = chainValue(b, k), ve = chainValue(e, k), vd = chainValue(d, k);
            if (leaf) {
                // the exact patch test (its four samples are its bound)
                float clr;
                bool wall;
                float th = patchHitAt(r, va, vb, ve, vd, org, ts, c.x, c.y, t, te, clr, wall);
                if (th >= 0.0) { if (occluder(h, th, n, c, want, wall)) return true; }
                else if (pen) soften(h, clr, te);
            } else {
                float m = max(max(va, vb), max(ve, vd));
                float zmin = min(za, zb);
                bool refine = (!isVoid(m) && zmin <= m)
                    || (pen && !isVoid(m) && te > uPenumbraMinT && uPenumbraK * (zmin - m) < h.penumbra * te);
                if (refine) { k -= 1; continue; }                     // descend (c stays; k >= 1 here)
            }
            if (pen && h.penumbra <= 0.0) return true;
            if (stepOver(r, nd, tmx, tmy, te, tExit, org, ts, lo0, hi0, stp, c, t, k)) return false;
        }
    }
    return true;
}

// The span (t0, t1) of the ray in child slot i's box of an inner node (g its field 2, rect its
// rectangle, hs half its tile's side, bound the child's), clipped to [tLo, tHi]; t0 > t1: the ray
// misses it, or it is void, or (pen) it cannot lower the penumbra (castSpan).
vec2 childSpan(Ray r, vec4 g, vec4 rect, float hs, float bound, int i, float top, float tLo, float tHi, bool pen,
               CutHit h) {
    if (isVoid(bound)) return vec2(1.0, 0.0);
    vec2 lo = max(g.xy + vec2(float(i & 1), float(i >> 1)) * hs, rect.xy);
    vec2 hi = min(g.xy + vec2(float((i & 1) + 1), float((i >> 1) + 1)) * hs, rect.zw);
    vec2 s = slab(r, vec3(lo, uZFloor - SLAB_EPS), vec3(hi, (pen ? top : bound) + SLAB_EPS));
    s.x = max(s.x, tLo);
    s.y = min(s.y, tHi);
    if (s.x > s.y) return vec2(1.0, 0.0);
    if (pen) {
        float zmin = min(r.o.z + r.d.z * s.x, r.o.z + r.d.z * s.y);
        if (zmin > bound && (s.y <= uPenumbraMinT || uPenumbraK * (zmin - bound) >= h.penumbra * s.y)) return vec2(1.0, 0.0);
    }
    return s;
}

// Compare-exchange of the push order: a (key: entry, slot) goes before b when its entry is larger,
// or equal with a smaller slot (the order the insertion sort gave).
void orderPair(inout vec3 a, inout vec2 sa, inout vec3 b, inout vec2 sb) {
    if (b.x > a.x || (b.x == a.x && b.y < a.y)) {
        vec3 c = a; a = b; b = c;
        vec2 s = sa; sa = sb; sb = s;
    }
}

// The cast of a ray over [tLo, tHi] through the cut (cast.ts cast / visit), front to back through
// the node tree: want occluding cells (1: the first hit; translucent shadows more), pen: a
// penumbra ray. A node is skipped where the ray misses its box rect x [uZFloor, bound]; penumbra
// rays test every box up to the root's bound instead (clearance above a node's surface still
// softens) and skip a node the ray passes above only where k * clearance / exit t cannot lower
// the penumbra. classic (MODE 0) marches inside each drawn node (walkClassic) from tRoot (< 0:
// the ray's entry into the root's box). steps, samples: the budgets left. True when the cast may
// stop (enough occluders, a black penumbra, a budget spent).
bool castSpan(Ray r, float tLo, float tHi, float tRoot, vec4 root0, vec4 root1, int want, bool pen, inout int steps,
              inout int samples, inout CutHit h) {
    int sNode[STACK];
    vec2 sT[STACK];
    int sp = 0;
    float top = root1.x;                  // the root's bound: above every drawn sample
    vec2 rs = slab(r, vec3(root0.xy, uZFloor - SLAB_EPS), vec3(root0.zw, top + SLAB_EPS));
    rs.x = max(rs.x, tLo);
    rs.y = min(rs.y, tHi);
    if (tRoot < 0.0) tRoot = rs.x;
    if (rs.x <= rs.y) { sNode[0] = 0; sT[0] = rs; sp = 1; }
    // While-while: the inner loop pops nodes and opens the inner ones until it pops a drawn node,
    // which the outer one walks, so that a SIMD host (which runs a loop body masked for the lanes
    // not in it) does not run the walk's code at every inner node
    while (true) {
        int n = 0;
        vec2 tt = vec2(0.0);
        vec4 f1 = vec4(0.0);
        while (true) {
            if (sp <= 0) return false;
            if (steps <= 0) { gExhausted = true; return true; }
            steps -= 1;
            sp -= 1;
            n = sNode[sp];
            tt = sT[sp];
            f1 = n == 0 ? root1 : field(n, 1);
            if (f1.y >= 0.0) break;                 // a drawn node: walk it
            // the four child slots (SW, SE, NW, NE): boxes from the parent's rectangle, tile origin
            // and field 6's bounds; those the ray meets sorted by entry, pushed farthest first
            int first = int(f1.z);
            vec4 rect = n == 0 ? root0 : field(n, 0);
            vec4 g = field(n, 2);
            vec4 kb = field(n, 6);
            float hs = 0.5 * g.z * float(uTileSize);   // half the tile's side
            // the children by descending entry (the nearest pushed last, on top), ties by ascending
            // slot: a sorting network over registers (an insertion sort into indexed arrays made
            // every lane scatter on a SIMD host); a child the ray does not meet sorts last, entry -1
            vec2 s0 = childSpan(r, g, rect, hs, kb.x, 0, top, tLo, tHi, pen, h);
            vec2 s1 = childSpan(r, g, rect, hs, kb.y, 1, top, tLo, tHi, pen, h);
            vec2 s2 = childSpan(r, g, rect, hs, kb.z, 2, top, tLo, tHi, pen, h);
            vec2 s3 = childSpan(r, g, rect, hs, kb.w, 3, top, tLo, tHi, pen, h);
            int m = (s0.x <= s0.y ? 1 : 0) + (s1.x <= s1.y ? 1 : 0) + (s2.x <= s2.y ? 1 : 0) + (s3.x <= s3.y ? 1 : 0);
            vec3 c0 = vec3(s0.x <= s0.y ? s0.x : -1.0, 0.0, 0.0), c1 = vec3(s1.x <= s1.y ? s1.x : -1.0, 1.0, 0.0);
            vec3 c2 = vec3(s2.x <= s2.y ? s2.x : -1.0, 2.0, 0.0), c3 = vec3(s3.x <= s3.y ? s3.x : -1.0, 3.0, 0.0);
            vec2 e0 = s0, e1 = s1, e2 = s2, e3 = s3;
            orderPair(c0, e0, c1, e1);
            orderPair(c2, e2, c3, e3);
            orderPair(c0, e0, c2, e2);
            orderPair(c1, e1, c3, e3);
            orderPair(c1, e1, c2, e2);
            if (sp + m > STACK) { gExhausted = true; return true; }
            if (m > 0) { sNode[sp] = first + int(c0.y); sT[sp] = e0; sp += 1; }
            if (m > 1) { sNode[sp] = first + int(c1.y); sT[sp] = e1; sp += 1; }
            if (m > 2) { sNode[sp] = first + int(c2.y); sT[sp] = e2; sp += 1; }
            if (m > 3) { sNode[sp] = first + int(c3.y); sT[sp] = e3; sp += 1; }
        }
        // the drawn node's fields (its field 1 from the pop): 2 (page corner, texel), 3 (its
        // cells) and, bilinear, 4 and 5 (the neighbours' layers)
        vec4 g = field(n, 2);
        vec4 f3 = field(n, 3);
        vec4 nbA = vec4(-1.0), nbB = vec4(-1.0);
        if (SURFACE == 1) { nbA = field(n, 4); nbB = field(n, 5); }
        bool stop;
        if (MODE == 0) stop = walkClassic(r, n, f1, g, f3, nbA, nbB, tt.x, tt.y, tRoot, want, samples, h);
        else if (MODE == 2) stop = walkMaxMip(r, n, f1, g, f3, nbA, nbB, tt.x, tt.y, want, pen, steps, h);
        else stop = walk(r, n, f1, g, f3, nbA, nbB, tt.x, tt.y, want, pen, steps, h);
        if (stop) return true;
    }
    return false;
}

// The cast of a ray over (0, tMax] through the cut (castSpan). WRAP (docs/streaming.md "Wrap"):
// the window repeats with period uPeriod over the ray box (wrapPeriods periods beyond every side);
// an outer 2-D DDA walks the period copies the ray crosses in the box, nearest first, and casts
// each copy's stretch [t, te] with the ray shifted by the copy's offset (gShift, recorded with the
// hit), so walls at copy borders come as at node borders and the budgets run across the copies;
// classic marches from the box's entry in every copy (the single texture's march).
// The root's fields 0 and 1 are read once a cast.
CutHit castCutSpans(Ray r, float tMax, int want, bool pen) {
    CutHit h = noHit();
    int steps = uMaxSteps;
    int samples = uClassicSteps;
    gShift = vec2(0.0);
    vec4 root1 = field(0, 1);
    if (isVoid(root1.x)) return h;
    vec4 root0 = field(0, 0);
    if (!WRAP) {
        castSpan(r, 0.0, tMax, -1.0, root0, root1, want, pen, steps, samples, h);
        return h;
    }
    // the ray box (rayBox): uWrapMin..uWrapMax x [uZFloor, the root's bound]
    vec2 tb = slab(r, vec3(uWrapMin, uZFloor - SLAB_EPS), vec3(uWrapMax, root1.x + SLAB_EPS));
    tb.y = min(tb.y, tMax);
    if (tb.x > tb.y) return h;
    ivec2 cmin = ivec2(floor(uWrapMin / uPeriod)), cmax = ivec2(ceil(uWrapMax / uPeriod)) - 1;
    ivec2 c = clamp(ivec2(floor((r.o.xy + r.d.xy * tb.x) / uPeriod)), cmin, cmax);
    ivec2 stp = ivec2(r.d.x > 0.0 ? 1 : -1, r.d.y > 0.0 ? 1 : -1);
    float t = tb.x;
    for (int i = 0; i < 4096; ++i) {
        float tx = r.d.x != 0.0 ? (float(c.x + max(stp.x, 0)) * uPeriod.x - r.o.x) / r.d.x : BIG;
        float ty = r.d.y != 0.0 ? (float(c.y + max(stp.y, 0)) * uPeriod.y - r.o.y) / r.d.y : BIG;
        float te = min(min(tx, ty), tb.y);
        gShift = vec2(c) * uPeriod;
        if (te >= t && castSpan(Ray(r.o - vec3(gShift, 0.0), r.d), t, te, tb.x, root0, root1, want, pen, steps, samples, h))
            return h;
        if (te >= tb.y) return h;
        if (tx < ty) c.x += stp.x; else c.y += stp.y;
        t = max(t, te);
        if (any(lessThan(c, cmin)) || any(greaterThan(c, cmax))) return h;
    }
    gExhausted = true;
    return h;
}

// castCutSpans, its fetches marked as the traversal's (FETCH_CAST_ONLY).
CutHit castCut(Ray r, float tMax, int want, bool pen) {
    gInCast = true;
    CutHit h = castCutSpans(r, tMax, want, pen);
    gInCast = false;
    return h;
}
