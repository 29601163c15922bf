// _prelude.glsl: shared by every heightcast program (included by `#include "_prelude.glsl"`).
// Precision, the void sentinel and small integer helpers. No uniforms live here.
precision highp float;
precision highp int;
precision highp sampler2D;

// Void samples (holes) are stored as this sentinel in every R32F height texture; the uploader
// turns NaN into it, because max() and comparisons with NaN are undefined on GPUs.
const float VOID_HEIGHT = -1.0e30;
// Anything below this is void; written as !(h >= VOID_LIMIT) so that a NaN that slipped through
// also counts as void.
const float VOID_LIMIT = -1.0e29;
const float BIG = 1.0e30;

bool isVoid(float h) { return !(h >= VOID_LIMIT); }

// Floor modulo for texel coordinates (wrap mode): result in [0, n).
ivec2 imod(ivec2 a, ivec2 n) { return a - n * ivec2(floor(vec2(a) / vec2(n))); }
