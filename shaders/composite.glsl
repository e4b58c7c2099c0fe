// composite: rgb = mix(mix(background, base, coverage), line_color, lines),
//            alpha = max(coverage, lines, background_alpha). CPU twin: npr_post/nodes/composite.py
void composite(in vec3 base, in float lines, in float coverage, in vec3 line_color, in vec3 background,
               in float background_alpha, out vec4 color) {
    float a = clamp(npr_finite(coverage), 0.0, 1.0);
    float l = clamp(npr_finite(lines), 0.0, 1.0);
    vec3 surface = mix(background, clamp(npr_finite(base), -1e30, 1e30), a);  // Inf·0 would be NaN
    color = vec4(mix(surface, line_color, l), max(max(a, l), background_alpha));
}
