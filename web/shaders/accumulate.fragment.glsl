#version 300 es
#include "_prelude.glsl"
// accumulate.fragment.glsl: progressive anti-aliasing (issue 15 item 4; web/src/gl/accumulate.ts).
// One full-viewport draw (fullscreen.vertex.glsl) per pass writes
//   mix(uMean, uSample, uWeight)
// texel by texel: with uWeight = 1 / (k + 1) for sample k (uSample: the RGBA8 picture drawn with
// the primary rays at the sub-pixel offset aaJitter(k)) and uMean the mean of samples 0..k-1 (a
// float texture), the output is the mean of samples 0..k; the display pass reads a mean with
// uWeight 0 into the canvas (RGBA8). The inputs are never the texture written (ping-pong).

uniform sampler2D uMean;      // RGBA32F (or RGBA16F): the running mean so far
uniform sampler2D uSample;    // the new sample (RGBA8), or the mean again for the display pass
uniform float uWeight;        // 1 / (k + 1); 0 to copy uMean

out vec4 oColour;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    oColour = mix(texelFetch(uMean, p, 0), texelFetch(uSample, p, 0), uWeight);
}
