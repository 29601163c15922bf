#version 300 es
#include "_prelude.glsl"
// fullscreen.vertex.glsl: one triangle covering the viewport, from gl_VertexID (draw 3 vertices,
// empty vertex array). Used by maxmip_reduce, sky (the sky behind the box) and accumulate (the
// anti-aliasing mean).
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
