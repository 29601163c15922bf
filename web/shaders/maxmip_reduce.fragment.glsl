#version 300 es
#include "_prelude.glsl"
// maxmip_reduce.fragment.glsl: builds the max mips of the height texture, one level per
// full-viewport draw into level k >= 1 of that same R32F texture (vertex stage:
// fullscreen.vertex.glsl); level 0 holds the height samples themselves. Each texel of level
// k >= 1 is the MAXIMUM of its 2x2 children (never generateMipmap, which averages): at level 1
// the children are leaf cells, whose max the surface model gives,
//   uReduceMode 0 (voxel):    the cell's height sample;
//   uReduceMode 1 (bilinear): the max of the cell's four corner samples, void if any is void;
// (cells outside the uCells leaves, the power-of-two padding, are void), and above it they are
//   uReduceMode 2:            the 2x2 texels of level k - 1.
// While reading level k - 1, set the texture's TEXTURE_BASE_LEVEL = TEXTURE_MAX_LEVEL = k - 1
// (no feedback loop with level k; texelFetch's lod then counts from there, so it is 0).

uniform sampler2D uSource;    // the height texture, restricted to level k - 1
uniform ivec2 uSourceSize;    // modes 0, 1: the samples (W, H); mode 2: size of level k - 1
uniform ivec2 uCells;         // modes 0, 1: leaf cells (x, y)
uniform int uReduceMode;
uniform bool uWrap;           // bilinear corners wrap around (tileable maps)

out vec4 oMax;

float sampleAt(ivec2 ij) {
    if (uWrap) ij = imod(ij, uSourceSize);
    float h = texelFetch(uSource, ij, 0).r;
    return isVoid(h) ? VOID_HEIGHT : h;
}

// The max of leaf cell c (VOID_HEIGHT outside the cells, and for a bilinear cell with a void corner).
float cellMax(ivec2 c) {
    if (any(greaterThanEqual(c, uCells))) return VOID_HEIGHT;
    if (uReduceMode == 0) return sampleAt(c);
    float a = sampleAt(c), b = sampleAt(c + ivec2(1, 0));
    float d = sampleAt(c + ivec2(0, 1)), e = sampleAt(c + ivec2(1, 1));
    bool hole = isVoid(a) || isVoid(b) || isVoid(d) || isVoid(e);
    return hole ? VOID_HEIGHT : max(max(a, b), max(d, e));
}

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    float m;
    if (uReduceMode == 2) {
        ivec2 last = uSourceSize - 1;
        float a = texelFetch(uSource, min(2 * p, last), 0).r;
        float b = texelFetch(uSource, min(2 * p + ivec2(1, 0), last), 0).r;
        float c = texelFetch(uSource, min(2 * p + ivec2(0, 1), last), 0).r;
        float d = texelFetch(uSource, min(2 * p + ivec2(1, 1), last), 0).r;
        m = max(max(a, b), max(c, d));
    } else {
        ivec2 c = 2 * p;
        m = max(max(cellMax(c), cellMax(c + ivec2(1, 0))), max(cellMax(c + ivec2(0, 1)), cellMax(c + ivec2(1, 1))));
    }
    oMax = vec4(m, 0.0, 0.0, 1.0);
}
