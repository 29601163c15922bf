#version 300 es
#include "_prelude.glsl"
// sky.fragment.glsl: the sky behind the drawn box (with fullscreen.vertex.glsl), drawn by the
// viewer before the stream program when the atmosphere is on and no debug view is shown, so that
// the pixels the box does not cover see the same sky() as a ray that leaves the terrain inside it
// (_stream_sky.glsl: the gradient, the sun's glow and disc). The headless host fills those pixels
// with the CPU twin (server/headless/atmosphere.py) instead. The uniforms are the stream
// program's, by the same names (scene_params streamUniforms sets them all; the others are unused).

uniform mat4 uInvViewProj;
uniform vec2 uViewport;
uniform vec2 uJitter;
uniform vec3 uCameraTexel;
uniform bool uOrtho;
uniform vec3 uViewDir;
uniform vec3 uSun;
uniform int uLightKind;
uniform bool uAtmosphere;
uniform vec2 uHaze;
uniform vec2 uSunDisc;
uniform vec3 uSunColour;
uniform vec3 uGlowColour;
uniform float uGlowExponent;

layout(location = 0) out vec4 oColour;

#include "_stream_sky.glsl"

void main() {
    gAtmosphere = uAtmosphere;
    vec2 ndc = (gl_FragCoord.xy + uJitter) / uViewport * 2.0 - 1.0;
    vec4 b = uInvViewProj * vec4(ndc, 1.0, 1.0);
    vec3 d = uOrtho ? uViewDir : normalize(b.xyz / b.w - uCameraTexel);
    oColour = vec4(sky(d), 1.0);
}
