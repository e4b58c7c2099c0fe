// highlights: toon rim light and specular band (CPU twin and the formula: npr_post/nodes/highlights.py)
//   r = 1 − clamp(N·V, 0, 1), h = clamp(N·H, 0, 1), H = normalize(L + V)
//   rim = rim_strength·band(r, 1 − rim_width, soft), spec = band(h, 1 − spec_size, soft)
//   color = mix(base.rgb + a·rim·rim_color, a·spec_color, spec), alpha a = base.a (premultiplied)
float npr_band(float x, float edge, float softness) {
    return softness > 0.0 ? smoothstep(edge - 0.5 * softness, edge + 0.5 * softness, x) : step(edge, x);
}

void highlights(in vec4 base, in vec3 normal, in vec3 view, in float rim_width, in float rim_softness,
                in float rim_strength, in vec3 rim_color, in float spec_size, in float spec_softness,
                in vec3 spec_color, in bool antialias, out vec4 color) {
    vec4 b = clamp(npr_finite(base), -1e30, 1e30);
    float a = clamp(b.a, 0.0, 1.0);
    vec3 n = clamp(npr_finite(normal), -1.0, 1.0);
    float n_length = length(n);
    n = n_length > 0.0 ? n / n_length : vec3(0.0, 0.0, 1.0);
    vec3 v = clamp(npr_finite(view), -1.0, 1.0);
    float r = 1.0 - clamp(dot(n, v), 0.0, 1.0);
    vec3 half_vector = u_light + v;
    float h_length = length(half_vector);
    vec3 h = h_length > 0.0 ? half_vector / h_length : n;
    float s = clamp(dot(n, h), 0.0, 1.0);
    float rim_pixel = fwidthFine(r) * NPR_DERIVATIVE_SCALE;  // in uniform control flow
    float spec_pixel = fwidthFine(s) * NPR_DERIVATIVE_SCALE;
    float rim_soft = antialias ? max(rim_softness, rim_pixel) : rim_softness;
    float spec_soft = antialias ? max(spec_softness, spec_pixel) : spec_softness;
    float rim = rim_width > 0.0 ? rim_strength * npr_band(r, 1.0 - rim_width, rim_soft) : 0.0;
    float spec = spec_size > 0.0 ? npr_band(s, 1.0 - spec_size, spec_soft) : 0.0;
    vec3 lit = b.rgb + a * rim * rim_color;
    color = vec4(mix(lit, a * spec_color, spec), b.a);
}
