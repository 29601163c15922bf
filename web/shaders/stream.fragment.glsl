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
//
// One castCut() serves the view ray, every shadow ray (hard, translucent, penumbra; sun or point
// light) and the reflected ray at the water plane, so
// each of them crosses page and level borders the same way; classic marches fixed steps of each
// drawn node's texel inside the same descent. Uniform names, codes and defaults:
// web/shaders/README.md, the stream section.

uniform highp sampler2DArray uPages;        // unit 0
uniform highp sampler2D uNodes;             // unit 1
uniform lowp sampler2DArray uPageColour;    // unit 2: colour layers (pages', then refinement), all mips
uniform highp sampler2D uColourNodes;       // unit 3: the colour node table (docs/imagery.md)
uniform bool uHasColour;
uniform float uPixelSpread;                 // perspective: radians a pixel (2 tan(fovy/2) / height);
                                            // orthographic: frame units a pixel (the colour's footprint)
uniform int uTileSize;                      // samples a page side
uniform float uZFloor;                      // frame height at or below every sample (box floor)
uniform float uZTop;                        // the largest sample (for the elevation ramp)
uniform int uMaxSteps;                      // iterations of one descent (nodes + cells)
uniform int uClassicSteps;                  // classic: samples of one march (a fixed iteration count)
uniform int uLevels;                        // log2(uTileSize): the top level of a page's max chain

uniform mat4 uInvViewProj;
uniform mat4 uViewProj;
uniform vec2 uViewport;
uniform vec2 uJitter;                       // sub-pixel offset of the primary ray (pixels, [-0.5, 0.5)^2;
                                            // anti-aliasing sample k of scene_params' aaJitter / aa_jitter)
uniform vec3 uCameraTexel;                  // eye (frame units)
uniform bool uOrtho;
uniform vec3 uViewDir;

// ---- shading (lengths in frame units) ---------------------------------------------------------
uniform vec3 uSun;                          // unit direction towards the sun (uLightKind 0)
uniform int uLightKind;                     // 0 sun (the direction uSun), 1 point light at uLightTexel
uniform vec3 uLightTexel;                   // the point light's position (frame units; read for uLightKind 1)
uniform float uAmbient;                     // 0..1
uniform float uTranslucency;                // light removed per occluding cell (translucent shadows)
uniform float uPenumbraK;                   // Quilez's k (larger = harder)
uniform float uPenumbraMinT;                // cells ending before this ray parameter do not soften
uniform float uWaterLevel;                  // frame units
uniform vec3 uWaterColour;                  // linear RGB of deep water
uniform float uWaterTint;                   // extinction per frame unit of path below the surface
uniform float uHeatMax;                     // fetch count shown as full heat
// ---- atmosphere (_stream_sky.glsl; scene.json "atmosphere"; off: the raw picture) ----------------
uniform bool uAtmosphere;                   // haze and the sun in the sky (never in a debug view)
uniform vec2 uHaze;                         // extinction per frame unit at z = 0, scale height (frame units)
uniform vec2 uSunDisc;                      // cosines of the sun disc's outer and inner angular radius
uniform vec3 uSunColour;                    // the disc's linear RGB
uniform vec3 uGlowColour;                   // the sun's glow towards it (linear RGB added)
uniform float uGlowExponent;                // the glow's falloff: max(cos, 0)^uGlowExponent

// Specialisation: a #define fixes each at compile time, else its uniform.
#ifndef SURFACE
uniform int uSurface;                       // 0 voxel, 1 bilinear
#define SURFACE uSurface
#endif
#ifndef MODE
uniform int uMode;                          // 0 classic (fixed steps of the drawn node's texel), 1 dda
                                            // (every cell), 2 maxmip (the page's max chain)
#define MODE uMode
#endif
#ifndef SHADOWS
uniform int uShadowMode;                    // 0 none, 1 hard, 2 translucent, 3 penumbra (shadow rays
                                            // through the same descent)
#define SHADOWS uShadowMode
#endif
#ifndef WATER
uniform bool uWater;                        // the water plane at uWaterLevel (reflected ray through the descent)
#define WATER uWater
#endif
#ifndef WRAP
uniform bool uWrap;                         // a tileable set: the window repeats (period copies, castCut)
#define WRAP uWrap
#endif
uniform vec2 uPeriod;                       // WRAP: the period, the window's width x height (frame units)
uniform vec2 uWrapMin;                      // WRAP: the ray box's x, y extent (frame units: the window
uniform vec2 uWrapMax;                      // and scene.json's box.wrapPeriods periods beyond every side)
#ifndef DEBUG_VIEW
uniform int uDebug;                         // 0 shaded, 1 fetch heat map, 2 budget exhausted, 3 normals
#define DEBUG_VIEW uDebug
#endif

layout(location = 0) out vec4 oColour;      // RGBA8 image
layout(location = 1) out vec4 oOriginT;     // origin xyz, t of the hit (-1: miss)
layout(location = 2) out vec4 oDirNode;     // unit direction xyz, node table index of the hit (-1: miss)
layout(location = 3) out vec4 oLightFlags;  // light visibility at the hit (1 lit .. 0), t of the water
                                            // plane (-1: none), t of the reflected ray's hit (-1: none),
                                            // flags = hit | exhausted << 1 | water << 2 | fetches << 3
                                            // (node-table and page texel fetches, all rays)

const int NODE_FIELDS = 8;
const int NODE_ROW = 1024;
const int STACK = 64;
const float SLAB_EPS = 1.0e-6;
const float SHADOW_OFFSET = 1.0e-3;

struct Ray { vec3 o; vec3 d; };
// The answer of one cast : the first occluder in ray order, the
// occluding cells met (up to the wanted count) and the penumbra (min of k * clearance / t).
// wall: a bilinear hit on the side of its cell (the ray came in under the patch: at a node
// border or out of a hole; see hitNormal); shift: the period copy of the hit (WRAP; 0 otherwise).
struct CutHit { bool hit; float t; int node; ivec2 cell; int occluders; float penumbra; bool wall; vec2 shift; };

bool gExhausted;
int gFetches;

#include "_stream_cast.glsl"

Ray primaryRay() {
    vec2 ndc = (gl_FragCoord.xy + uJitter) / uViewport * 2.0 - 1.0;
    vec4 a = uInvViewProj * vec4(ndc, -1.0, 1.0);
    vec4 b = uInvViewProj * vec4(ndc, 1.0, 1.0);
    vec3 pn = a.xyz / a.w, pf = b.xyz / b.w;
    if (uOrtho) return Ray(pn - uViewDir * dot(pn - uCameraTexel, uViewDir), uViewDir);
    return Ray(uCameraTexel, normalize(pf - uCameraTexel));
}

#include "_stream_surface.glsl"
#include "_stream_sky.glsl"

// Fraction of the light reaching p (1 lit, 0 shadowed), by SHADOWS: the shadow ray leaves p + n SHADOW_OFFSET through the same descent, up to
// the point light (uLightKind 1) or out of the root (the sun).
float lightVisibility(vec3 p, vec3 n, out vec3 L) {
    float tl = BIG;
    if (uLightKind == 1) { vec3 dl = uLightTexel - p; tl = length(dl); L = dl / max(tl, 1.0e-20); }
    else L = uSun;
    if (SHADOWS == 0) return 1.0;
    Ray s = Ray(p + n * SHADOW_OFFSET, L);
    if (SHADOWS == 1) return castCut(s, tl, 1, false).hit ? 0.0 : 1.0;
    if (SHADOWS == 2) {
        int want = int(ceil(1.0 / max(uTranslucency, 1.0e-3)));
        CutHit h = castCut(s, tl, want, false);
        return max(0.0, 1.0 - float(h.occluders) * uTranslucency);
    }
    CutHit h = castCut(s, tl, 1, MODE != 0);
    return h.hit ? 0.0 : clamp(h.penumbra, 0.0, 1.0);
}

// The shading normal of a hit : a hit exactly at the ray box's
// entry (t0 > 0) lies where the ray was already inside the terrain when it entered: on the box's
// cut face, whose normal is the face's. Bilinear: a ray that came in under the patch (h.wall: through
// a node border beside a higher neighbour, or up out of a hole) hit a wall of the solid terrain and
// takes the side's normal; one that meets the surface just at a cell side is below the patch only by
// float error (WALL_EPS) and keeps the patch normal, as does an eye inside the terrain (a hit at the
// ray's start). Else normalAt.
vec3 hitNormal(Ray r, CutHit h, vec3 p) {
    vec2 tb = rayBoxSlab(r);
    if (tb.x > 0.0 && h.t <= tb.x) return entryFaceNormal(r);
    if (SURFACE == 1 && h.wall && h.t > tb.x) return wallNormal(r, h);
    return normalAt(p - vec3(h.shift, 0.0), h);   // in the hit's period copy (WRAP)
}

// before: the path length from the eye to the ray's origin (a reflected ray: the water's t), for the
// colour's footprint.
vec3 shade(Ray r, CutHit h, float before, out float light, out vec3 n) {
    vec3 p = r.o + r.d * h.t;
    n = hitNormal(r, h, p);
    vec3 L;
    light = lightVisibility(p, n, L);
    float diffuse = max(dot(n, L), 0.0) * light;
    return albedoAt(p - vec3(h.shift, 0.0), h, footprint(before + h.t)) * (uAmbient + (1.0 - uAmbient) * diffuse);
}

vec3 heat(float x) {
    x = clamp(x, 0.0, 1.0);
    return clamp(vec3(1.5 * x, 1.5 * x - 0.5, 3.0 * x - 2.0) + vec3(0.0, 0.0, 0.25 * (1.0 - x)), 0.0, 1.0);
}

void main() {
    gExhausted = false;
    gFetches = 0;
    gAtmosphere = uAtmosphere && DEBUG_VIEW == 0;
    Ray r = primaryRay();
    CutHit h = castCut(r, BIG, 1, false);

    // water: the plane z = uWaterLevel inside the box (the root's rectangle x [uZFloor, max(its
    // bound, uWaterLevel)]), met before the terrain, over a bed
    float tw = -1.0;
    if (WATER && r.o.z > uWaterLevel && r.d.z < 0.0) {
        vec2 tb = waterSlab(r);
        float t = (uWaterLevel - r.o.z) / r.d.z;
        if (tb.x <= tb.y && t >= tb.x && t <= tb.y && (!h.hit || t < h.t) && bedAt(r.o + r.d * t)) tw = t;
    }

    vec3 colour = sky(r.d);
    float light = 1.0;
    vec3 n = vec3(0.0, 0.0, 1.0);
    if (h.hit) colour = shade(r, h, 0.0, light, n);
    float tr = -1.0;
    if (tw >= 0.0) {
        vec3 pw = r.o + r.d * tw;
        Ray rr = Ray(pw + vec3(0.0, 0.0, SHADOW_OFFSET), reflect(r.d, vec3(0.0, 0.0, 1.0)));
        vec3 refl = sky(rr.d);
        CutHit hr = castCut(rr, BIG, 1, false);
        if (hr.hit) {
            float lr; vec3 nr;
            refl = haze(shade(rr, hr, tw, lr, nr), rr.o, rr.d, hr.t);   // the air from the water up to it
            tr = hr.t;
        }
        float depth = h.hit ? h.t - tw : BIG;
        vec3 bed = mix(colour, uWaterColour, 1.0 - exp(-uWaterTint * depth));
        if (!h.hit) bed = uWaterColour;
        float cosi = clamp(-r.d.z, 0.0, 1.0);
        float fresnel = 0.02 + 0.98 * pow(1.0 - cosi, 5.0);   // Schlick, F0 = 0.02
        colour = haze(mix(bed, refl, fresnel), r.o, r.d, tw);     // the air down to the water
    } else if (h.hit) {
        colour = haze(colour, r.o, r.d, h.t);
    }

    if (DEBUG_VIEW == 1) colour = heat(float(gFetches) / max(uHeatMax, 1.0));
    else if (DEBUG_VIEW == 2) colour = gExhausted ? vec3(1.0, 0.0, 0.0) : vec3(0.25) + 0.5 * colour;
    else if (DEBUG_VIEW == 3) colour = h.hit ? n * 0.5 + 0.5 : vec3(0.0);

    float flags = (h.hit ? 1.0 : 0.0) + (gExhausted ? 2.0 : 0.0) + (tw >= 0.0 ? 4.0 : 0.0) + 8.0 * float(min(gFetches, 1 << 20));
    // depth: of the hit, or of the water plane where the water is in front; 1.0 on a miss
    float depthT = tw >= 0.0 ? tw : (h.hit ? h.t : -1.0);
    if (depthT >= 0.0) {
        vec4 clip = uViewProj * vec4(r.o + r.d * depthT, 1.0);
        gl_FragDepth = clamp(clip.z / clip.w * 0.5 + 0.5, 0.0, 1.0);
    } else {
        gl_FragDepth = 1.0;
    }
    oColour = vec4(colour, 1.0);
    oOriginT = vec4(r.o, h.hit ? h.t : -1.0);
    oDirNode = vec4(r.d, h.hit ? float(h.node) : -1.0);
    oLightFlags = vec4(h.hit ? light : 1.0, tw, tr, flags);
}
