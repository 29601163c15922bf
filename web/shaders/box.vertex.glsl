#version 300 es
#include "_prelude.glsl"
// box.vertex.glsl: the only geometry — the 12 triangles of an axis-aligned box in heightfield
// space (texels: x = column, y = row, z up), generated from gl_VertexID (draw 36 vertices, no
// attributes; bind an empty vertex array). Both hosts cull front faces (scene.json raster.cullFace),
// so the far faces are drawn and an eye inside the box still covers every pixel; the fragment shader
// recomputes the ray analytically, so which faces are rasterised does not change the image.

uniform vec3 uDrawMin;   // box corner drawn (frame units), slightly larger than the ray box
uniform vec3 uDrawMax;
uniform mat4 uViewProj;  // heightfield space -> clip space

const ivec3 CORNER[8] = ivec3[8](
    ivec3(0, 0, 0), ivec3(1, 0, 0), ivec3(1, 1, 0), ivec3(0, 1, 0),
    ivec3(0, 0, 1), ivec3(1, 0, 1), ivec3(1, 1, 1), ivec3(0, 1, 1));
// Counter-clockwise seen from outside.
const int INDEX[36] = int[36](
    0, 2, 1, 0, 3, 2,   // bottom (z = min), normal -z
    4, 5, 6, 4, 6, 7,   // top, +z
    0, 1, 5, 0, 5, 4,   // south (y = min), -y
    2, 3, 7, 2, 7, 6,   // north, +y
    1, 2, 6, 1, 6, 5,   // east (x = max), +x
    3, 0, 4, 3, 4, 7);  // west, -x

void main() {
    vec3 c = vec3(CORNER[INDEX[gl_VertexID]]);
    gl_Position = uViewProj * vec4(mix(uDrawMin, uDrawMax, c), 1.0);
}
