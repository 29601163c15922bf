// _stream_surface.glsl: included by stream.fragment.glsl (after its uniforms, constants and structs);
// what a hit looks like: the shading normal, the albedo, and the drawn node / water bed under a frame point.

// Sample (j, q) of a drawn node's grid for the smooth normal's differences: its own, or the drawn
// same-zoom neighbour's beyond the page. state: 0 a height, 1 a hole, 2 missing (beyond the page
// with no drawn same-zoom neighbour: sampleAt would clamp it to the border sample, a copy that
// would halve a central difference, so the normal treats it as absent).
float gridSample(int layer, vec4 nbA, vec4 nbB, int j, int q, out int state) {
    int T = uTileSize;
    float v;
    if (j >= 0 && j < T && q >= 0 && q < T) v = page(layer, j, q);
    else {
        int dx = j < 0 ? -1 : (j >= T ? 1 : 0);
        int dq = q < 0 ? -1 : (q >= T ? 1 : 0);
        float nb = neighbourLayer(nbA, nbB, dx, dq);
        if (nb < 0.0) { state = 2; return 0.0; }
        v = page(int(nb), j - dx * T, q - dq * T);
    }
    state = isVoid(v) ? 1 : 0;
    return v;
}

// One axis of a sample's height gradient (per frame unit) from its neighbours lo and hi (okLo,
// okHi: they exist): central where both do, one-sided where one does, 0 where neither.
float gradAxis(float lo, bool okLo, float c, float hi, bool okHi, float ts) {
    if (okLo && okHi) return (hi - lo) / (2.0 * ts);
    if (okHi) return (hi - c) / ts;
    if (okLo) return (c - lo) / ts;
    return 0.0;
}

// Shading normal at a hit: voxel, the face nearest the point. Bilinear (smooth shading, issue 15):
// the bilinear interpolation, at the hit, of the height gradients at the cell's four samples, each
// the central difference of its axis neighbours (gradAxis: one-sided beside a hole or a missing
// neighbour). A sample's gradient depends on the sample alone, so the normal is continuous across
// cell edges and across page borders at one zoom (neighbours through the node table, as sampleAt);
// a corner sampleAt clamps (beyond the page, no drawn neighbour) takes the gradient of the sample
// it is clamped to. At a level border each node keeps its own samples: the normal jumps there as
// the surface does. The hit itself stays the exact bilinear one (patchHit). The 4 x 4 stencil
// s[a + 4 b] holds samples (j - 1 + a, q - 1 + b) but its four corners (12 fetches).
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
    int T = uTileSize;
    float s[16];
    int st[16];
    for (int b = 0; b < 4; ++b) {
        for (int a = 0; a < 4; ++a) {
            int k = a + 4 * b;
            s[k] = 0.0;
            st[k] = 1;
            if ((a == 0 || a == 3) && (b == 0 || b == 3)) continue;
            s[k] = gridSample(layer, nbA, nbB, h.cell.x - 1 + a, h.cell.y - 1 + b, st[k]);
        }
    }
    vec2 grad[4];
    for (int c = 0; c < 4; ++c) {
        int a = 1 + (c & 1), b = 1 + (c >> 1);
        if (st[a + 4 * b] == 2) {
            // sampleAt's clamp: the nearest own sample (both axes)
            a = clamp(h.cell.x - 1 + a, 0, T - 1) - (h.cell.x - 1);
            b = clamp(h.cell.y - 1 + b, 0, T - 1) - (h.cell.y - 1);
        }
        int k = a + 4 * b;
        grad[c] = st[k] != 0 ? vec2(0.0)
                : vec2(gradAxis(s[k - 1], st[k - 1] == 0, s[k], s[k + 1], st[k + 1] == 0, ts),
                       gradAxis(s[k - 4], st[k - 4] == 0, s[k], s[k + 4], st[k + 4] == 0, ts));
    }
    vec2 d = mix(mix(grad[0], grad[1], f.x), mix(grad[2], grad[3], f.x), f.y);
    return normalize(vec3(-d, 1.0));
}

// The drawn node holding frame point xy (cast.ts heightAt's descent by the child slots), or -1
// (outside the root, or under no drawn node). WRAP: the point's period copy in the window.
int drawnAt(vec2 xy) {
    xy = wrapPoint(xy);
    vec4 rect = field(0, 0);
    if (any(lessThan(xy, rect.xy)) || any(greaterThanEqual(xy, rect.zw))) return -1;
    int n = 0;
    for (int depth = 0; depth < 64; ++depth) {
        vec4 f1 = field(n, 1);
        if (f1.y >= 0.0) return n;
        if (f1.w <= 0.0) return -1;                     // an absent child's placeholder
        vec4 g = field(n, 2);
        float hs = 0.5 * g.z * float(uTileSize);
        n = int(f1.z) + (xy.x >= g.x + hs ? 1 : 0) + (xy.y >= g.y + hs ? 2 : 0);
    }
    return -1;
}

// Water lies only over a bed : a drawn cell under p whose surface
// exists (voxel: its sample; bilinear: its four samples, the neighbour's beyond the page).
bool bedAt(vec3 p) {
    p.xy = wrapPoint(p.xy);
    int n = drawnAt(p.xy);
    if (n < 0) return false;
    int layer = int(field(n, 1).y);
    vec4 g = field(n, 2);
    ivec4 c = ivec4(field(n, 3));
    float ts = g.z;
    vec2 org = g.xy + (SURFACE == 1 ? vec2(0.5 * ts) : vec2(0.0));
    vec2 u = (p.xy - org) / ts;
    int j = clamp(int(floor(u.x)), c.x, c.y), q = clamp(int(floor(u.y)), c.z, c.w);
    if (SURFACE == 0) return !isVoid(page(layer, j, q));
    vec4 nbA = field(n, 4), nbB = field(n, 5);
    return !(isVoid(sampleAt(layer, nbA, nbB, org, ts, j, q)) || isVoid(sampleAt(layer, nbA, nbB, org, ts, j + 1, q))
             || isVoid(sampleAt(layer, nbA, nbB, org, ts, j, q + 1))
             || isVoid(sampleAt(layer, nbA, nbB, org, ts, j + 1, q + 1)));
}

// ---- colour (docs/imagery.md "GPU data", "Sampling") --------------------------------------------
// uColourNodes: COLOUR_NODE_FIELDS texels a node, COLOUR_NODE_ROW a row (layout and order:
// server/headless/stream_render.py build_colour_table): field 0 (ox, oy, texel, layer), field 1
// (first child, child count, z, 0), fields 2, 3 the same-zoom neighbours' colour layers (W, E, S, N;
// SW, SE, NW, NE). A drawn height node's field 7 .x is its own tile's colour node.
const int COLOUR_NODE_FIELDS = 4;
const int COLOUR_NODE_ROW = 1024;

// A colour fetch (a colour node field or a colour texel) counts in gFetches as kind 4 (counted,
// _stream_cast.glsl: all kinds by default; FETCH_KIND 4 colour only; never under FETCH_CAST_ONLY).
void colourCounted() { counted(4); }

vec4 colourField(int n, int k) {
    colourCounted();
    int i = n * COLOUR_NODE_FIELDS + k;
    return texelFetch(uColourNodes, ivec2(i % COLOUR_NODE_ROW, i / COLOUR_NODE_ROW), 0);
}

// The footprint of a pixel (frame units) at path length s from the eye (a reflected hit: the whole
// path eye -> water -> hit): perspective uPixelSpread s, orthographic uPixelSpread.
float footprint(float s) { return uOrtho ? uPixelSpread : uPixelSpread * s; }

// Texel (j, q) of mip level lv of colour layer `layer` (S = uTileSize >> lv a side, row 0 south):
// beyond the page the same-zoom neighbour's (nbA, nbB: colour fields 2, 3) at the wrapped index,
// else the page's nearest own texel (clamped).
vec3 colourTexel(int layer, vec4 nbA, vec4 nbB, int j, int q, int lv) {
    int S = uTileSize >> lv;
    if (j < 0 || j >= S || q < 0 || q >= S) {
        int dx = j < 0 ? -1 : (j >= S ? 1 : 0);
        int dq = q < 0 ? -1 : (q >= S ? 1 : 0);
        float nb = neighbourLayer(nbA, nbB, dx, dq);
        if (nb >= 0.0) { layer = int(nb); j -= dx * S; q -= dq * S; }
        j = clamp(j, 0, S - 1);
        q = clamp(q, 0, S - 1);
    }
    colourCounted();
    return texelFetch(uPageColour, ivec3(j, q, layer), lv).rgb;
}

// B(lv): bilinear at mip level lv of colour node n's page (f0 its field 0), texels at their centres
// (texel tl = texel 2^lv, u = (p - o) / tl - 1/2); the neighbour fields are read only when a texel
// lies beyond the page.
vec3 colourBilinear(vec2 p, int n, vec4 f0, int lv) {
    float tl = f0.z * float(1 << lv);
    vec2 u = (p - f0.xy) / tl - 0.5;
    vec2 i0 = floor(u);
    vec2 f = u - i0;
    ivec2 c = ivec2(i0);
    int S = uTileSize >> lv;
    int layer = int(f0.w);
    vec4 nbA = vec4(-1.0), nbB = vec4(-1.0);
    if (c.x < 0 || c.y < 0 || c.x + 1 >= S || c.y + 1 >= S) { nbA = colourField(n, 2); nbB = colourField(n, 3); }
    vec3 a = colourTexel(layer, nbA, nbB, c.x, c.y, lv), b = colourTexel(layer, nbA, nbB, c.x + 1, c.y, lv);
    vec3 d = colourTexel(layer, nbA, nbB, c.x, c.y + 1, lv), e = colourTexel(layer, nbA, nbB, c.x + 1, c.y + 1, lv);
    return mix(mix(a, b, f.x), mix(d, e, f.x), f.y);
}

// The albedo at frame point p (in the window: the hit's period copy) of hit h with footprint w
// (frame units a pixel): with colour, from the hit's drawn node's colour node (field 7) down the
// refinement children while the node's texel > w (the child slot of p's quadrant; stop at an
// absent slot), then the manual trilinear filter: lod = clamp(log2(w / texel), 0, log2 T),
// L0 = min(floor(lod), log2 T - 1), mix(B(L0), B(L0 + 1), lod - L0) (B(L0 + 1) skipped where the
// weight is 0). Voxel hits too: the colour is the imagery, not the geometry. No colour (or no
// colour node): the elevation ramp.
vec3 albedoAt(vec3 p, CutHit h, float w) {
    int n = uHasColour ? int(field(h.node, 7).x) : -1;
    if (n >= 0) {
        vec4 f0 = colourField(n, 0);
        for (int depth = 0; depth < 32; ++depth) {
            if (f0.z <= w) break;
            vec4 f1 = colourField(n, 1);
            if (f1.y <= 0.0) break;
            float hs = 0.5 * f0.z * float(uTileSize);
            int c = int(f1.x) + (p.x >= f0.x + hs ? 1 : 0) + (p.y >= f0.y + hs ? 2 : 0);
            vec4 c0 = colourField(c, 0);
            if (c0.w < 0.0) break;
            n = c;
            f0 = c0;
        }
        float lod = clamp(log2(max(w, 1.0e-30) / f0.z), 0.0, float(uLevels));
        int l0 = max(min(int(floor(lod)), uLevels - 1), 0);
        float fl = clamp(lod - float(l0), 0.0, 1.0);
        vec3 col = colourBilinear(p.xy, n, f0, l0);
        if (fl > 0.0) col = mix(col, colourBilinear(p.xy, n, f0, min(l0 + 1, uLevels)), fl);
        return col;
    }
    return mix(vec3(0.30, 0.45, 0.25), vec3(0.92, 0.90, 0.86), clamp((p.z - uZFloor) / max(uZTop - uZFloor, 1e-6), 0.0, 1.0));
}
