// _stream_sky.glsl: included by stream.fragment.glsl (after its uniforms, constants and structs);
// the sky a ray that leaves the terrain sees (unit direction d, frame axes: z up) and the aerial
// perspective between the eye and what it sees (web/shaders/README.md "Atmosphere"; the constants
// are scene.json's "atmosphere", the CPU twin server/headless/atmosphere.py).
//
// With the atmosphere off (uAtmosphere false) or in a debug view, sky() is the raw gradient and
// haze() returns its colour unchanged, so those pictures are exactly the raw ones.

bool gAtmosphere;   // set first in main(): uAtmosphere and no debug view

// The raw sky: scene.json's sky horizon (d.z <= 0) to zenith (d.z = 1).
vec3 skyGradient(vec3 d) { return mix(vec3(0.75, 0.82, 0.90), vec3(0.30, 0.48, 0.78), clamp(d.z, 0.0, 1.0)); }

// The sun's glow seen in direction d (forward scattering): uGlowColour x max(cos, 0)^uGlowExponent
// of the angle between d and uSun; none for a point light.
vec3 sunGlow(vec3 d) {
    if (uLightKind == 1) return vec3(0.0);
    return uGlowColour * pow(max(dot(d, uSun), 0.0), uGlowExponent);
}

// The sky (raw, or with the glow and the sun's disc: uSunDisc the cosines of its outer and inner
// radius, the edge between them smoothstepped).
vec3 sky(vec3 d) {
    vec3 c = skyGradient(d);
    if (!gAtmosphere) return c;
    c += sunGlow(d);
    if (uLightKind == 1) return c;
    return mix(c, uSunColour, smoothstep(uSunDisc.x, uSunDisc.y, dot(d, uSun)));
}

// Fraction of the light from o + d t replaced by in-scattered light on the way to o (0 .. 1):
// Beer-Lambert, 1 - exp(-tau), tau = uHaze.x * integral over the path of exp(-z / uHaze.y)
// (uHaze: extinction per frame unit at z = 0, the scale height in frame units; d a unit vector,
// t frame units). In closed form tau = uHaze.x t (e0 - e1) / x, e0 and e1 the densities at the
// ends, x = d.z t / uHaze.y; near-level paths (|x| < 1e-2) take the ends' mean (error x^2 / 12).
float hazeFraction(vec3 o, vec3 d, float t) {
    float H = max(uHaze.y, 1.0e-12);
    float x = d.z * t / H;
    float e0 = exp(-o.z / H), e1 = exp(-(o.z + d.z * t) / H);
    float path = abs(x) > 1.0e-2 ? t * (e0 - e1) / x : t * 0.5 * (e0 + e1);
    return 1.0 - exp(-uHaze.x * path);
}

// colour c seen at o + d t, as it reaches o through the haze: mixed towards the in-scattered light
// (the sky's horizon plus the sun's glow in direction d) by hazeFraction.
vec3 haze(vec3 c, vec3 o, vec3 d, float t) {
    if (!gAtmosphere) return c;
    return mix(c, skyGradient(vec3(0.0)) + sunGlow(d), hazeFraction(o, d, t));
}
