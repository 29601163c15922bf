#version 300 es
#include "_prelude.glsl"
// maxmip_reduce.fragment.glsl: builds the max-mip chain, one level per full-viewport draw into
// level k of the R32F chain texture (vertex stage: fullscreen.vertex.glsl). Each texel of
// level k > 0 is the MAXIMUM of its 2x2 children in level k - 1 (never generateMipmap, which
// averages). Level 0 holds one texel per leaf cell:
//   uReduceMode 0 (voxel):    the cell's height sample;
//   uReduceMode 1 (bilinear): the max of the cell's four corner samples, void if any is void;
//   uReduceMode 2:            max of the 2x2 children of level uSourceLevel of uSource.
// Texels outside the uCells leaves (power-of-two padding) are void. While reading level k - 1
// of the chain, set its TEXTURE_BASE_LEVEL = TEXTURE_MAX_LEVEL = k - 1 (no feedback loop).

uniform sampler2D uSource;    // modes 0, 1: the height samples (unit 0); mode 2: the chain
uniform int uSourceLevel;     // mode 2: the child level
uniform ivec2 uSourceSize;    // size of that source level (texels)
uniform ivec2 uCells;         // modes 0, 1: leaf cells (x, y)
uniform int uReduceMode;
uniform bool uWrap;           // bilinear corners wrap around (tileable maps)

out vec4 oMax;

float sampleAt(ivec2 ij) {
    if (uWrap) ij = imod(ij, uSourceSize);
    float h = texelFetch(uSource, ij, 0).r;
    return isVoid(h) ? VOID_HEIGHT : h;
}

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    float m = VOID_HEIGHT;
    if (uReduceMode == 2) {
        ivec2 last = uSourceSize - 1;
        float a = texelFetch(uSource, min(2 * p, last), uSourceLevel).r;
        float b = texelFetch(uSource, min(2 * p + ivec2(1, 0), last), uSourceLevel).r;
        float c = texelFetch(uSource, min(2 * p + ivec2(0, 1), last), uSourceLevel).r;
        float d = texelFetch(uSource, min(2 * p + ivec2(1, 1), last), uSourceLevel).r;
        m = max(max(a, b), max(c, d));
    } else if (all(lessThan(p, uCells))) {
        if (uReduceMode == 0) {
            m = sampleAt(p);
        } else {
            float a = sampleAt(p), b = sampleAt(p + ivec2(1, 0));
            float c = sampleAt(p + ivec2(0, 1)), d = sampleAt(p + ivec2(1, 1));
            bool hole = isVoid(a) || isVoid(b) || isVoid(c) || isVoid(d);
            m = hole ? VOID_HEIGHT : max(max(a, b), max(c, d));
        }
    }
    oMax = vec4(m, 0.0, 0.0, 1.0);
}
