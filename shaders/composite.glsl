// composite: lines over the shaded surface over the background, with the "over" operator on
// premultiplied RGBA, out = src + (1 − src.a)·dst (SPEC §2). CPU twin: npr_post/nodes/composite.py
//   S = base (premultiplied already),  L = (line_color·l, l),  B = (background·b, b), b = background_alpha
//   color = L + (1 − l)·(S + (1 − S.a)·B)
void composite(in vec4 base, in float lines, in vec3 line_color, in vec3 background, in float background_alpha,
               out vec4 color) {
    vec4 s = clamp(npr_finite(base), vec4(-1e30), vec4(1e30));
    s.a = clamp(s.a, 0.0, 1.0);
    float l = clamp(npr_finite(lines), 0.0, 1.0);
    vec4 under = s + (1.0 - s.a) * vec4(background * background_alpha, background_alpha);
    color = vec4(line_color * l, l) + (1.0 - l) * under;
}
