// _stream_surface.glsl: included by stream.fragment.glsl (after its uniforms, constants and structs);
// what a hit looks like: the shading normal, the albedo, and the drawn node / water bed under a frame point.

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

// The drawn node holding frame point xy (cast.ts heightAt's descent by the child slots), or -1
// (outside the root, or under no drawn node).
int drawnAt(vec2 xy) {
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

// Water lies only over a bed (raycast.fragment.glsl's bedAt): a drawn cell under p whose surface
// exists (voxel: its sample; bilinear: its four samples, the neighbour's beyond the page).
bool bedAt(vec3 p) {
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
    return !(isVoid(sampleAt(layer, nbA, nbB, j, q)) || isVoid(sampleAt(layer, nbA, nbB, j + 1, q))
             || isVoid(sampleAt(layer, nbA, nbB, j, q + 1)) || isVoid(sampleAt(layer, nbA, nbB, j + 1, q + 1)));
}

vec3 albedoAt(vec3 p, CutHit h) {
    if (uHasColour) {
        int layer = int(field(h.node, 1).y);
        vec4 g = field(h.node, 2);
        ivec2 tx = clamp(ivec2(floor((p.xy - g.xy) / g.z)), ivec2(0), ivec2(uTileSize - 1));
        return texelFetch(uPageColour, ivec3(tx, layer), 0).rgb;
    }
    return mix(vec3(0.30, 0.45, 0.25), vec3(0.92, 0.90, 0.86), clamp((p.z - uZFloor) / max(uZTop - uZFloor, 1e-6), 0.0, 1.0));
}
