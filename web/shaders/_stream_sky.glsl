// _stream_sky.glsl: included by stream.fragment.glsl (after its uniforms, constants and structs);
// the sky a ray that leaves the terrain sees (unit direction d, frame axes: z up).

vec3 sky(vec3 d) { return mix(vec3(0.75, 0.82, 0.90), vec3(0.30, 0.48, 0.78), clamp(d.z, 0.0, 1.0)); }
