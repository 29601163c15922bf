#version 300 es
#include "_prelude.glsl"
// raycast.fragment.glsl: the heightfield ray caster. Everything is in heightfield space (texels:
// x = column, y = row with row 0 the SOUTHERN row, z up). One traverse() serves the view ray,
// the shadow ray and the reflected ray; classic / dda / maxmip are its three bodies. The fetch
// counter and the budget-exhausted flag live beside it (gFetches, gExhausted) and feed the debug
// views and the dump outputs alike. Uniform names and units: see README.md.

// ---- data -------------------------------------------------------------------------------
uniform sampler2D uHeights;      // unit 0: R32F, level 0 the samples (W x H of uChainSize, VOID_HEIGHT
                                 // for holes), levels 1..uLevels their max mips (maxmip_reduce)
uniform lowp sampler2D uColour;  // unit 2: RGBA8 W x H, read at the hit only
uniform bool uHasColour;         // false: an elevation ramp instead of uColour
uniform ivec2 uSize;             // samples (W, H)
uniform ivec2 uCells;            // leaf cells (voxel: W, H; bilinear: W-1, H-1, or W, H with wrap)
uniform ivec2 uChainSize;        // level 0 size of uHeights (powers of two >= uSize)
uniform int uLevels;             // index of the top (1 x 1) level of uHeights
uniform float uHeightScale;      // texels of height per texture unit (exaggeration / ground m per texel)
uniform vec3 uBoxMin;            // the box the rays are clipped to (texels)
uniform vec3 uBoxMax;
uniform int uMaxSteps;           // iteration budget of one exact traverse() call
uniform int uClassicSteps;       // the classic mode's fixed iteration count

// ---- camera -----------------------------------------------------------------------------
uniform mat4 uViewProj;          // heightfield space -> clip space (also for gl_FragDepth)
uniform mat4 uInvViewProj;       // clip space -> heightfield space
uniform vec2 uViewport;          // pixels (width, height)
uniform vec3 uCameraTexel;       // eye (texels)
uniform bool uOrtho;             // orthographic projection
uniform vec3 uViewDir;           // orthographic view direction (unit)

// ---- shading ----------------------------------------------------------------------------
uniform int uLightKind;          // 0 sun (directional), 1 point light
uniform vec3 uLightTexel;        // sun: unit direction TOWARDS the sun; point: position (texels)
uniform float uAmbient;          // 0..1
uniform float uTranslucency;     // light removed per occluding cell (translucent shadows)
uniform float uPenumbraK;        // Quilez's k (larger = harder)
uniform float uPenumbraMinT;     // leaves ending before this ray parameter do not soften
uniform float uWaterLevel;       // texels
uniform vec3 uWaterColour;       // linear RGB of deep water
uniform float uWaterTint;        // extinction per texel of path below the surface (0 = clear)
uniform float uHeatMax;          // fetch count shown as full heat

// ---- specialisation -----------------------------------------------------------------------
// The host fixes these at compile time with #define (server/headless/render.py and
// web/src/gl/renderer.ts compile one program per combination in use); each one left undefined
// is read from its uniform instead, so the file also compiles as one program for everything.
// Why: llvmpipe and SwiftShader run both sides of every branch under a lane mask, uniform
// condition or not, so a program holding all three traversals, both surfaces and every effect
// pays for all of them at every pixel (maxmip on the San Francisco view: 0.28 s -> 0.07 s per
// 1280 x 720 frame on llvmpipe); on a GPU it saves registers.
#ifndef MODE
uniform int uMode;               // 0 classic, 1 dda, 2 maxmip
#define MODE uMode
#endif
#ifndef SURFACE
uniform int uSurface;            // 0 voxel, 1 bilinear
#define SURFACE uSurface
#endif
#ifndef WRAP
uniform bool uWrap;              // tileable map: texel coordinates wrap (GL_REPEAT behaviour)
#define WRAP uWrap
#endif
#ifndef SHADOWS
uniform int uShadowMode;         // 0 none, 1 hard, 2 translucent, 3 penumbra
#define SHADOWS uShadowMode
#endif
#ifndef WATER
uniform bool uWater;             // the water plane at uWaterLevel
#define WATER uWater
#endif
#ifndef DEBUG_VIEW
uniform int uDebug;              // 0 shaded, 1 fetch heat map, 2 budget exhausted, 3 normals
#define DEBUG_VIEW uDebug
#endif

// ---- outputs (MRT) ----------------------------------------------------------------------
layout(location = 0) out vec4 oColour;      // RGBA8: the image
layout(location = 1) out vec4 oOriginT;     // RGBA32F: ray origin xyz, t of the hit (-1: miss)
layout(location = 2) out vec4 oDirFetches;  // RGBA32F: unit direction xyz, fetches
layout(location = 3) out vec4 oPosFlags;    // RGBA32F: hit position xyz, flags (README)

const float SHADOW_OFFSET = 1.0e-3;  // texels along the normal before a shadow/reflected ray

struct Ray { vec3 o; vec3 d; };
struct Hit {
    bool hit;        // the first occluder was found
    float t;         // its ray parameter
    ivec2 cell;      // its leaf cell (unwrapped)
    int occluders;   // occluding leaves met (up to the wanted count)
    float penumbra;  // min of k * clearance / t over the leaves (penumbra mode)
    bool wall;       // bilinear: the ray entered the hit cell under its patch (see hitNormal)
};

int gFetches;        // texel fetches made by traverse() for this pixel
bool gExhausted;     // some traverse() ran out of its budget

// ---- fetches ----------------------------------------------------------------------------
float rawHeight(ivec2 ij) {
    ij = WRAP ? imod(ij, uSize) : clamp(ij, ivec2(0), uSize - 1);
    float h = texelFetch(uHeights, ij, 0).r;
    return isVoid(h) ? VOID_HEIGHT : h * uHeightScale;
}
float sampleHeight(ivec2 ij) { gFetches += 1; return rawHeight(ij); }
float nodeMax(ivec2 n, int level) {
    gFetches += 1;
    if (WRAP) n = imod(n, max(uChainSize >> level, ivec2(1)));
    float m = texelFetch(uHeights, n, level).r;
    return isVoid(m) ? VOID_HEIGHT : m * uHeightScale;
}

// ---- box --------------------------------------------------------------------------------
float safeInv(float d) { return abs(d) < 1.0e-30 ? (d < 0.0 ? -BIG : BIG) : 1.0 / d; }

// Ray parameter interval inside the box, clipped to t >= 0 (empty when x > y).
vec2 boxInterval(Ray r) {
    vec3 inv = vec3(safeInv(r.d.x), safeInv(r.d.y), safeInv(r.d.z));
    vec3 ta = (uBoxMin - r.o) * inv, tb = (uBoxMax - r.o) * inv;
    vec3 lo = min(ta, tb), hi = max(ta, tb);
    return vec2(max(max(max(lo.x, lo.y), lo.z), 0.0), min(min(hi.x, hi.y), hi.z));
}

const float WALL_EPS = 1.0e-3;   // texels below its patch at entry that make a bilinear hit a wall hit

// ---- the exact test in one leaf cell over [ta, tb] ----------------------------------------
// Returns true and th on a hit; otherwise clearance receives the least height of the ray above
// the surface over [ta, tb] (BIG over a hole), for the penumbra. wall: a bilinear hit at ta with
// the ray more than WALL_EPS below the patch there (it came in under the surface).
bool leafTest(Ray r, ivec2 cell, float ta, float tb, out float th, out float clearance, out bool wall) {
    th = ta;
    clearance = BIG;
    wall = false;
    if (SURFACE == 0) {
        // voxel: the column [j, j+1] x [i, i+1] x (-inf, h]
        float h = sampleHeight(cell);
        if (isVoid(h)) return false;
        float za = r.o.z + r.d.z * ta;
        if (za <= h) return true;                         // entered through a wall
        float zb = r.o.z + r.d.z * tb;
        if (zb <= h) { th = clamp((h - r.o.z) / r.d.z, ta, tb); return true; }  // top face
        clearance = min(za, zb) - h;
        return false;
    }
    // bilinear: the patch of the four corner samples, z(t) = h(u(t), v(t)) is a quadratic
    float h00 = sampleHeight(cell), h10 = sampleHeight(cell + ivec2(1, 0));
    float h01 = sampleHeight(cell + ivec2(0, 1)), h11 = sampleHeight(cell + ivec2(1, 1));
    if (isVoid(h00) || isVoid(h10) || isVoid(h01) || isVoid(h11)) return false;
    vec3 pa = r.o + r.d * ta;
    float u0 = pa.x - float(cell.x), v0 = pa.y - float(cell.y);
    float b = h10 - h00, c = h01 - h00, e = h00 - h10 - h01 + h11;
    float du = r.d.x, dv = r.d.y;
    // f(s) = z - h along the ray, s = t - ta: f = A s^2 + B s + C
    float A = -e * du * dv;
    float B = r.d.z - (b * du + c * dv + e * (u0 * dv + v0 * du));
    float C = pa.z - (h00 + b * u0 + c * v0 + e * u0 * v0);
    float L = tb - ta;
    if (C <= 0.0) { wall = C < -WALL_EPS; return true; }   // already below the surface
    float s = -1.0;
    if (A == 0.0) {
        if (B < 0.0) s = -C / B;
    } else {
        float D = B * B - 4.0 * A * C;
        if (D >= 0.0) {
            float q = -0.5 * (B + (B >= 0.0 ? sqrt(D) : -sqrt(D)));   // stable roots
            float r1 = q / A, r2 = q != 0.0 ? C / q : -1.0;
            float lo = min(r1, r2), hi = max(r1, r2);
            s = lo > 0.0 ? lo : hi;
        }
    }
    if (s > 0.0 && s <= L) { th = ta + s; return true; }
    // no crossing: the least of f over [0, L] (its ends, or the vertex of an upward parabola)
    clearance = min(C, (A * L + B) * L + C);
    float sv = A > 0.0 ? -B / (2.0 * A) : -1.0;
    if (sv > 0.0 && sv < L) clearance = min(clearance, (A * sv + B) * sv + C);
    return false;
}

// Leaf bookkeeping shared by dda and maxmip. Returns true when traversal should stop.
bool visitLeaf(Ray r, ivec2 cell, float ta, float tb, int want, bool pen, inout Hit h) {
    float th, clr;
    bool wall;
    if (leafTest(r, cell, ta, tb, th, clr, wall)) {
        if (h.occluders == 0) { h.hit = true; h.t = th; h.cell = cell; h.wall = wall; }
        h.occluders += 1;
        return h.occluders >= want;
    }
    // penumbra (Quilez): k * clearance / distance; tb >= the distance of the least clearance, and
    // maxmip's node test bounds exactly this from below, so both exact modes agree
    if (pen && tb > uPenumbraMinT && clr < BIG)
        h.penumbra = min(h.penumbra, uPenumbraK * max(clr, 0.0) / tb);
    return false;
}

Hit noHit() { return Hit(false, -1.0, ivec2(0), 0, 1.0, false); }

bool outsideMap(ivec2 c) {
    return !WRAP && (any(lessThan(c, ivec2(0))) || any(greaterThanEqual(c, uCells)));
}

ivec2 startCell(Ray r, float t0) {
    ivec2 c = ivec2(floor((r.o + r.d * t0).xy));
    return WRAP ? c : clamp(c, ivec2(0), uCells - 1);
}

// ---- classic: fixed step normalised to the largest component, fixed iteration count --------
Hit traverseClassic(Ray r, float t0, float t1, int want) {
    Hit h = noHit();
    float dt = 1.0 / max(max(abs(r.d.x), abs(r.d.y)), abs(r.d.z));
    for (int i = 0; i < uClassicSteps; ++i) {
        float t = t0 + float(i) * dt;
        if (t > t1) return h;
        vec3 p = r.o + r.d * t;
        ivec2 c = ivec2(floor(p.xy));
        float s;
        if (SURFACE == 0) {
            s = sampleHeight(c);
        } else {
            vec2 f = p.xy - vec2(c);
            float a = sampleHeight(c), b = sampleHeight(c + ivec2(1, 0));
            float d = sampleHeight(c + ivec2(0, 1)), e = sampleHeight(c + ivec2(1, 1));
            s = (isVoid(a) || isVoid(b) || isVoid(d) || isVoid(e)) ? VOID_HEIGHT
                : mix(mix(a, b, f.x), mix(d, e, f.x), f.y);
        }
        if (!isVoid(s) && p.z < s) {
            if (h.occluders == 0) { h.hit = true; h.t = t; h.cell = c; }
            h.occluders += 1;
            if (h.occluders >= want) return h;
        }
    }
    gExhausted = true;
    return h;
}

// ---- dda: Amanatides & Woo over the leaf cells --------------------------------------------
Hit traverseDDA(Ray r, float t0, float t1, int want, bool pen) {
    Hit h = noHit();
    ivec2 cell = startCell(r, t0);
    ivec2 stp = ivec2(r.d.x >= 0.0 ? 1 : -1, r.d.y >= 0.0 ? 1 : -1);
    vec2 inv = vec2(safeInv(r.d.x), safeInv(r.d.y));
    float t = t0;
    for (int i = 0; i < uMaxSteps; ++i) {
        // exits recomputed from the integer cell each step: no accumulated error
        vec2 bnd = vec2(cell + max(stp, ivec2(0)));
        vec2 tm = vec2(abs(r.d.x) < 1.0e-30 ? BIG : (bnd.x - r.o.x) * inv.x,
                       abs(r.d.y) < 1.0e-30 ? BIG : (bnd.y - r.o.y) * inv.y);
        float tn = max(min(min(tm.x, tm.y), t1), t);
        if (visitLeaf(r, cell, t, tn, want, pen, h)) return h;
        if (pen && h.penumbra <= 0.0) return h;
        if (tn >= t1) return h;
        if (tm.x < tm.y) cell.x += stp.x; else cell.y += stp.y;
        t = tn;
        if (outsideMap(cell)) return h;
    }
    gExhausted = true;
    return h;
}

// ---- maxmip: Tevs, Ihrke & Seidel 2008, with ascend ----------------------------------------
// Per-iteration work is kept small: the reciprocals and the axis steps are per-ray constants,
// node bounds come from integer shifts of the current cell, and the traversal starts at the
// smallest node holding the whole segment (after clipping it to where the ray lies at or below
// the map's max), not at the 1 x 1 top: the levels above hold the same segment with a larger max,
// so their tests could only descend. The ascend is loop-free too: commonLevel() of the cells
// before and after a step is the lowest level at which they share a node.
int commonLevel(ivec2 a, ivec2 b) {
    // findMSB(x) + 1 (GLSL ES 3.00 has no findMSB): the exponent of float(x), exact below 2^24
    // (unwrapped cells of different sign give x >= 2^31: level 32, clamped by the callers)
    ivec2 d = a ^ b;
    int x = d.x | d.y;
    return x < 0 ? 32 : (x == 0 ? 0 : (floatBitsToInt(float(x)) >> 23) - 126);
}

// Leave node (n, k), which the ray exits at te through the face tm names, for the next node
// at level k, then ascend while that step left the parent (so that one spike does not pin the
// traversal to fine levels). Returns false where the traversal ends: the segment ends in the
// node, or the next cell lies outside the map.
bool stepOut(Ray r, ivec2 stp, vec2 tm, float te, float zb, float t1, ivec2 n,
             inout ivec2 c, inout int k, inout float t, inout float za) {
    if (te >= t1) return false;
    ivec2 lo = n << k, hi = lo + ((1 << k) - 1);
    ivec2 cOld = c;
    if (tm.x < tm.y) {
        c.x = stp.x > 0 ? hi.x + 1 : lo.x - 1;
        c.y = clamp(int(floor(r.o.y + r.d.y * te)), lo.y, hi.y);
    } else {
        c.y = stp.y > 0 ? hi.y + 1 : lo.y - 1;
        c.x = clamp(int(floor(r.o.x + r.d.x * te)), lo.x, hi.x);
    }
    t = te;
    za = zb;
    if (outsideMap(c)) return false;
    k = min(uLevels, max(k, commonLevel(cOld, c) - 1));   // the level below their lowest shared node
    return true;
}

// The loop structure is "while-while" (Aila & Laine 2009): the inner loop takes node steps
// (skip, descend, step out) until it reaches a leaf cell the ray may meet, and the exact leaf
// test runs after it. Hardware that runs a branch's body for all lanes under a mask (llvmpipe,
// SwiftShader) would otherwise pay the four-fetch patch test on every node step; on a GPU the
// lanes of a warp then test their leaves together. Nodes are visited in the same order, and
// counted against uMaxSteps the same way (one per node visit), as a single loop would.
Hit traverseMaxMip(Ray r, float t0, float t1, int want, bool pen) {
    Hit h = noHit();
    ivec2 stp = ivec2(r.d.x >= 0.0 ? 1 : -1, r.d.y >= 0.0 ? 1 : -1);
    ivec2 fwd = max(stp, ivec2(0));        // the node face the ray leaves through: lo (0) or hi (1)
    bvec2 par = lessThan(abs(r.d.xy), vec2(1.0e-30));   // parallel to a grid axis: never crosses
    vec2 inv = vec2(safeInv(r.d.x), safeInv(r.d.y));
    float invDz = safeInv(r.d.z);
    if (!pen) {
        // clip to where the ray lies at or below the top node's max (no occluder elsewhere);
        // penumbra rays keep the whole segment: clearance above the max still softens
        float mTop = nodeMax(ivec2(0), uLevels);
        if (isVoid(mTop)) return h;
        if (r.d.z < 0.0) t0 = max(t0, min((mTop - r.o.z) * invDz, t1));
        else if (r.d.z > 0.0) t1 = min(t1, max((mTop - r.o.z) * invDz, t0));
        else if (r.o.z > mTop) return h;
    }
    ivec2 c = startCell(r, t0);            // leaf cell holding the ray at t
    int k = min(uLevels, commonLevel(c, startCell(r, t1)));
    // the clip above tested the top node already: the ray is at or below its max at t0, so the
    // loop would only descend from it (and t0 is where a descending ray reaches that max)
    if (!pen && k == uLevels && k > 0) k -= 1;
    float t = t0;
    float za = r.o.z + r.d.z * t;
    ivec2 n = ivec2(0);                    // the node (level k) last examined, its exit
    vec2 tm = vec2(BIG);                   // parameters per axis, te and the ray's z there
    float te = t, zb = za;
    int i = 0;
    while (i < uMaxSteps) {
        bool leaf = false;
        for (; i < uMaxSteps; ++i) {
            n = c >> k;                    // node at level k (>> floors negatives: wrap mode)
            tm = (vec2((n + fwd) << k) - r.o.xy) * inv;
            tm = mix(tm, vec2(BIG), par);
            te = max(min(min(tm.x, tm.y), t1), t);
            zb = r.o.z + r.d.z * te;
            // bilinear: level 0 holds the samples, and a cell's max is that of its four corners,
            // which the patch test itself fetches: it decides the cell
            if (SURFACE == 1 && k == 0) { leaf = true; break; }
            float m = nodeMax(n, k);
            float zmin = min(za, zb);
            bool skip = isVoid(m) || zmin > m;   // the ray stays above everything in the node
            if (skip && pen && te > uPenumbraMinT && !isVoid(m))
                skip = uPenumbraK * (zmin - m) >= h.penumbra * te;   // cannot lower the penumbra
            if (skip) {
                if (!stepOut(r, stp, tm, te, zb, t1, n, c, k, t, za)) return h;
                continue;
            }
            if (k == 0) { leaf = true; break; }
            // descend; first move t to where a descending ray reaches the node's max
            if (!pen && r.d.z < 0.0 && za > m) {
                float tz = min((m - r.o.z) * invDz, te);
                if (tz > t) {
                    t = tz;
                    za = r.o.z + r.d.z * t;
                    ivec2 lo = n << k;
                    c = clamp(ivec2(floor(r.o.xy + r.d.xy * t)), lo, lo + ((1 << k) - 1));
                }
            }
            k -= 1;
        }
        if (!leaf) break;
        i += 1;                            // the leaf cell's node visit
        if (visitLeaf(r, c, t, te, want, pen, h)) return h;
        if (pen && h.penumbra <= 0.0) return h;
        if (!stepOut(r, stp, tm, te, zb, t1, n, c, k, t, za)) return h;
    }
    gExhausted = true;
    return h;
}

// want: occluders to find before stopping (1 for view rays and hard shadows); pen: penumbra.
Hit traverse(Ray r, float t0, float t1, int want, bool pen) {
    if (any(lessThanEqual(uCells, ivec2(0)))) return noHit();   // e.g. a 1 x N map, bilinear
    if (MODE == 0) return traverseClassic(r, t0, t1, want);
    if (MODE == 1) return traverseDDA(r, t0, t1, want, pen);
    return traverseMaxMip(r, t0, t1, want, pen);
}

// ---- shading ----------------------------------------------------------------------------
vec3 normalAt(vec3 p, ivec2 cell) {
    if (SURFACE == 1) {
        float h00 = rawHeight(cell), h10 = rawHeight(cell + ivec2(1, 0));
        float h01 = rawHeight(cell + ivec2(0, 1)), h11 = rawHeight(cell + ivec2(1, 1));
        vec2 f = clamp(p.xy - vec2(cell), 0.0, 1.0);
        float e = h00 - h10 - h01 + h11;
        float dx = (h10 - h00) + e * f.y, dy = (h01 - h00) + e * f.x;
        return normalize(vec3(-dx, -dy, 1.0));
    }
    // voxel: the face of the column the hit lies on (the nearest of the five faces)
    float h = rawHeight(cell);
    vec2 f = p.xy - vec2(cell);
    float dTop = abs(p.z - h);
    vec4 dWall = vec4(f.x, 1.0 - f.x, f.y, 1.0 - f.y);
    float best = min(min(dWall.x, dWall.y), min(dWall.z, dWall.w));
    if (dTop <= best) return vec3(0.0, 0.0, 1.0);
    if (best == dWall.x) return vec3(-1.0, 0.0, 0.0);
    if (best == dWall.y) return vec3(1.0, 0.0, 0.0);
    if (best == dWall.z) return vec3(0.0, -1.0, 0.0);
    return vec3(0.0, 1.0, 0.0);
}

vec3 baseColour(vec3 p, ivec2 cell) {
    if (uHasColour) {
        ivec2 ij = SURFACE == 1 ? ivec2(floor(p.xy + 0.5)) : cell;
        ij = WRAP ? imod(ij, uSize) : clamp(ij, ivec2(0), uSize - 1);
        return texelFetch(uColour, ij, 0).rgb;
    }
    float s = clamp((p.z - uBoxMin.z) / max(uBoxMax.z - uBoxMin.z, 1.0e-6), 0.0, 1.0);
    return mix(vec3(0.32, 0.45, 0.22), vec3(0.85, 0.80, 0.72), s);
}

// Water lies only over a bed: a leaf cell under p whose surface exists (voids are holes, and
// a hole holds no water; nor does the box outside the map).
bool bedAt(vec3 p) {
    ivec2 c = ivec2(floor(p.xy));
    if (!WRAP) {
        if (any(lessThan(c, ivec2(0))) || any(greaterThan(c, uCells))) return false;
        c = min(c, uCells - 1);                    // p on the map's far edge
    }
    if (SURFACE == 0) return !isVoid(rawHeight(c));
    return !(isVoid(rawHeight(c)) || isVoid(rawHeight(c + ivec2(1, 0)))
             || isVoid(rawHeight(c + ivec2(0, 1))) || isVoid(rawHeight(c + ivec2(1, 1))));
}

vec3 sky(vec3 d) { return mix(vec3(0.75, 0.82, 0.90), vec3(0.30, 0.48, 0.78), clamp(d.z, 0.0, 1.0)); }

// Fraction of the light reaching p (1 lit, 0 shadowed), by SHADOWS.
float lightVisibility(vec3 p, vec3 n, out vec3 L) {
    float tl = BIG;
    if (uLightKind == 1) { vec3 dl = uLightTexel - p; tl = length(dl); L = dl / max(tl, 1.0e-20); }
    else L = uLightTexel;
    if (SHADOWS == 0) return 1.0;
    Ray s = Ray(p + n * SHADOW_OFFSET, L);
    vec2 tb = boxInterval(s);
    tb.y = min(tb.y, tl);
    if (tb.x > tb.y) return 1.0;
    if (SHADOWS == 1) return traverse(s, tb.x, tb.y, 1, false).hit ? 0.0 : 1.0;
    if (SHADOWS == 2) {
        int want = int(ceil(1.0 / max(uTranslucency, 1.0e-3)));
        Hit h = traverse(s, tb.x, tb.y, want, false);
        return max(0.0, 1.0 - float(h.occluders) * uTranslucency);
    }
    Hit h = traverse(s, tb.x, tb.y, 1, MODE != 0);
    return h.hit ? 0.0 : clamp(h.penumbra, 0.0, 1.0);
}

// Outward normal of the box face a ray enters through (the axis of the latest entry parameter).
vec3 entryFaceNormal(Ray r) {
    vec3 inv = vec3(safeInv(r.d.x), safeInv(r.d.y), safeInv(r.d.z));
    vec3 lo = min((uBoxMin - r.o) * inv, (uBoxMax - r.o) * inv);
    if (lo.z >= lo.x && lo.z >= lo.y) return vec3(0.0, 0.0, r.d.z > 0.0 ? -1.0 : 1.0);
    if (lo.x >= lo.y) return vec3(r.d.x > 0.0 ? -1.0 : 1.0, 0.0, 0.0);
    return vec3(0.0, r.d.y > 0.0 ? -1.0 : 1.0, 0.0);
}

// Outward normal of the side of a leaf cell that a ray enters through (the axis it crosses last).
vec3 cellSideNormal(Ray r, ivec2 c) {
    vec2 side = vec2(c) + vec2(r.d.x > 0.0 ? 0.0 : 1.0, r.d.y > 0.0 ? 0.0 : 1.0);
    vec2 ts = vec2(abs(r.d.x) < 1.0e-30 ? -BIG : (side.x - r.o.x) / r.d.x,
                   abs(r.d.y) < 1.0e-30 ? -BIG : (side.y - r.o.y) / r.d.y);
    return ts.x >= ts.y ? vec3(r.d.x > 0.0 ? -1.0 : 1.0, 0.0, 0.0) : vec3(0.0, r.d.y > 0.0 ? -1.0 : 1.0, 0.0);
}

// A hit exactly at the box entry (t0 > 0) lies where the ray was already inside the terrain
// when it entered: on the box's cut face (e.g. the bottom face, seen from a camera below the
// terrain), whose normal is the face's, not the surface's. Bilinear: a ray that went down through
// a void cell (a hole) and on under the surface enters the next cell through its open side, below
// the patch (h.wall): that hit lies on a wall of the solid terrain and takes the side's normal. A
// ray that meets the surface just at a cell side is below the patch only by float error and keeps
// the patch normal; so does an eye inside the terrain (a hit at the ray's start).
vec3 hitNormal(Ray r, Hit h, vec3 p) {
    vec2 tb = boxInterval(r);
    if (tb.x > 0.0 && h.t <= tb.x) return entryFaceNormal(r);
    if (SURFACE == 1 && h.wall && h.t > tb.x) return cellSideNormal(r, h.cell);
    return normalAt(p, h.cell);
}

vec3 shade(Ray r, Hit h, out float light, out vec3 n) {
    vec3 p = r.o + r.d * h.t;
    n = hitNormal(r, h, p);
    vec3 L;
    light = lightVisibility(p, n, L);
    float diffuse = max(dot(n, L), 0.0) * light;
    return baseColour(p, h.cell) * (uAmbient + (1.0 - uAmbient) * diffuse);
}

vec3 heat(float x) {
    x = clamp(x, 0.0, 1.0);
    return clamp(vec3(1.5 * x, 1.5 * x - 0.5, 3.0 * x - 2.0) + vec3(0.0, 0.0, 0.25 * (1.0 - x)), 0.0, 1.0);
}

Ray primaryRay() {
    vec2 ndc = gl_FragCoord.xy / uViewport * 2.0 - 1.0;
    vec4 a = uInvViewProj * vec4(ndc, -1.0, 1.0);
    vec4 b = uInvViewProj * vec4(ndc, 1.0, 1.0);
    vec3 pn = a.xyz / a.w, pf = b.xyz / b.w;
    if (uOrtho) {
        // origin on the plane through the eye perpendicular to the view direction
        return Ray(pn - uViewDir * dot(pn - uCameraTexel, uViewDir), uViewDir);
    }
    return Ray(uCameraTexel, normalize(pf - uCameraTexel));
}

void main() {
    gFetches = 0;
    gExhausted = false;
    Ray r = primaryRay();
    vec2 tb = boxInterval(r);
    Hit h = noHit();
    if (tb.x <= tb.y) h = traverse(r, tb.x, tb.y, 1, false);

    // water: the plane z = uWaterLevel inside the box, met before the terrain
    float tw = -1.0;
    if (WATER && tb.x <= tb.y && r.o.z > uWaterLevel && r.d.z < 0.0) {
        float t = (uWaterLevel - r.o.z) / r.d.z;
        if (t >= tb.x && t <= tb.y && (!h.hit || t < h.t) && bedAt(r.o + r.d * t)) tw = t;
    }

    vec3 colour = sky(r.d);
    float light = 1.0;
    vec3 n = vec3(0.0, 0.0, 1.0);
    if (h.hit) colour = shade(r, h, light, n);
    float depthT = h.hit ? h.t : -1.0;
    if (tw >= 0.0) {
        vec3 pw = r.o + r.d * tw;
        Ray rr = Ray(pw + vec3(0.0, 0.0, SHADOW_OFFSET), reflect(r.d, vec3(0.0, 0.0, 1.0)));
        vec2 rb = boxInterval(rr);
        vec3 refl = sky(rr.d);
        if (rb.x <= rb.y) {
            Hit hr = traverse(rr, rb.x, rb.y, 1, false);
            float lr; vec3 nr;
            if (hr.hit) refl = shade(rr, hr, lr, nr);
        }
        float depth = h.hit ? h.t - tw : BIG;
        vec3 bed = mix(colour, uWaterColour, 1.0 - exp(-uWaterTint * depth));
        if (!h.hit) bed = uWaterColour;
        float cosi = clamp(-r.d.z, 0.0, 1.0);
        float fresnel = 0.02 + 0.98 * pow(1.0 - cosi, 5.0);   // Schlick, F0 = 0.02
        colour = mix(bed, refl, fresnel);
        depthT = tw;
    }

    if (DEBUG_VIEW == 1) colour = heat(float(gFetches) / max(uHeatMax, 1.0));
    else if (DEBUG_VIEW == 2) colour = gExhausted ? vec3(1.0, 0.0, 0.0) : vec3(0.25) + 0.5 * colour;
    else if (DEBUG_VIEW == 3) colour = h.hit ? n * 0.5 + 0.5 : vec3(0.0);

    if (depthT >= 0.0) {
        vec4 clip = uViewProj * vec4(r.o + r.d * depthT, 1.0);
        gl_FragDepth = clamp(clip.z / clip.w * 0.5 + 0.5, 0.0, 1.0);
    } else {
        gl_FragDepth = 1.0;
    }
    oColour = vec4(colour, 1.0);
    oOriginT = vec4(r.o, h.hit ? h.t : -1.0);
    oDirFetches = vec4(r.d, float(gFetches));
    float flags = (h.hit ? 1.0 : 0.0) + (gExhausted ? 2.0 : 0.0) + (tw >= 0.0 ? 4.0 : 0.0)
                + 8.0 * floor(clamp(light, 0.0, 1.0) * 1000.0 + 0.5);
    oPosFlags = vec4(h.hit ? r.o + r.d * h.t : vec3(0.0), flags);
}
