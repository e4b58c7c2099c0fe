// composite: lines over the shaded surface over the background, with the "over" operator on
// premultiplied RGBA, out = src + (1 − src.a)·dst (SPEC §2). CPU twin: npr_post/nodes/composite.py
//   S = base (premultiplied already),  L = (line_color·l, l),  B = (background·b, b), b = background_alpha
//   color = L + (1 − l)·(S + (1 − S.a)·B)
//   then per line type t = id, crease, depth, silhouette: color = (c_t·a_t, a_t) + (1 − a_t)·color,
//   a_t = edge_type_t · opacity_t (edge_type unconnected reads 0: no layer)
vec4 npr_over(vec3 rgb, float a, vec4 under) { return vec4(rgb * a, a) + (1.0 - a) * under; }

void composite(in vec4 base, in float lines, in vec4 edge_type, in vec3 line_color, in vec3 background,
               in float background_alpha, in vec3 silhouette_color, in vec3 depth_color, in vec3 crease_color,
               in vec3 id_color, in float silhouette_opacity, in float depth_opacity, in float crease_opacity,
               in float id_opacity, out vec4 color) {
    vec4 s = clamp(npr_finite(base), vec4(-1e30), vec4(1e30));
    s.a = clamp(s.a, 0.0, 1.0);
    float l = clamp(npr_finite(lines), 0.0, 1.0);
    vec4 under = s + (1.0 - s.a) * vec4(background * background_alpha, background_alpha);
    color = npr_over(line_color, l, under);
    vec4 t = clamp(npr_finite(edge_type), 0.0, 1.0);
    if (any(greaterThan(t, vec4(0.0)))) {  // most pixels have no line (and unconnected, none has)
        color = npr_over(id_color, t.w * id_opacity, color);
        color = npr_over(crease_color, t.z * crease_opacity, color);
        color = npr_over(depth_color, t.y * depth_opacity, color);
        color = npr_over(silhouette_color, t.x * silhouette_opacity, color);
    }
}
