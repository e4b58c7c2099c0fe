// sobel_edges: lines from Sobel on log depth and on normals, an optional object-id boundary,
// widened to a resolution-independent width, merged with the silhouette channel.
// CPU twin (OpenCV, BORDER_REPLICATE = GL clamp-to-edge): npr_post/nodes/sobel_edges.py.
//   ℓ = ln(clamp(Z, 1e-30, 1e10))        relative to depth; the 1e10 background stays finite
//   g_d = |Sobel(ℓ)| / 8                  a step of Δℓ gives Δℓ/2 on the two pixels beside it
//   g_n = |Sobel(N)| / 8,  θ = 2 asin(min(g_n, 1))   the angle between the normals across a crease
//   id change = 1 where a neighbour belongs to another object (both ids non-zero)
//   e = soft threshold of g_d at depth_threshold, of θ at normal_threshold (degrees)
//   pass 1 stores (g_d, θ, id change, ±z_near): no parameter touches it, so a threshold sweep
//   keeps it; z_near is the 3×3 neighbourhood's smallest depth, negative where the
//   neighbourhood reaches the background or the silhouette (an inner contour)
//   core = (outline, e_depth, e_normal, e_id), the depth and crease lines of outline pixels
//   being the outline; each scaled by min(1, W/2) (a line under 2 px: two pixels covering W/2)
//   widened = max over |i|, |j| ≤ R of core(x + i, y + j)·w(i)·w(j), w(k) = clamp(R + 1 − |k|, 0, 1),
//   R per channel: pass 2 thresholds each texel's core, pass 3 widens along x, pass 4 along y
//   and merges
//   W = line_width·scale·H/480·f(z) px, R = max(0, (W − 2)/2): the 3×3 core is about 2 pixels wide
//   already; f(z) = mix(1, far_width, clamp((z − near_depth)/(far_depth − near_depth), 0, 1)) with
//   z = |z_near| of each x tap, and along y of the tap's row in this column (width by depth).

// NPR_MAX_RADIUS and NPR_REFERENCE_HEIGHT come from npr_post/nodes/sobel_edges.py (defines);
// NPR_REACH = min(ceil(R), NPR_MAX_RADIUS) too (specialize), so the widening loops have
// compile-time bounds and unroll: each line width in pixels compiles once.
#ifndef NPR_REACH
#define NPR_REACH NPR_MAX_RADIUS
#endif
// NPR_ID_EDGES = 0 when the G-buffer holds one object: no id boundary can exist (ids differ
// only between two objects, both non-zero), so the id taps are left out.
#ifndef NPR_ID_EDGES
#define NPR_ID_EDGES 1
#endif
// NPR_WIDTH_BY_DEPTH = 1 when far_depth > near_depth for some step (specialize): else f = 1
// and the widening reads no depth.
#ifndef NPR_WIDTH_BY_DEPTH
#define NPR_WIDTH_BY_DEPTH 0
#endif
// NPR_CONNECTED_SILHOUETTE (the executor's): whether the silhouette input holds data.
#ifndef NPR_CONNECTED_SILHOUETTE
#define NPR_CONNECTED_SILHOUETTE 0
#endif

// 0 below threshold·(1 − softness), 1 above threshold·(1 + softness), smooth between.
float npr_soft_threshold(float x, float threshold, float softness) {
    float lo = threshold * (1.0 - softness), hi = threshold * (1.0 + softness);
    if (hi <= lo) return x >= threshold ? 1.0 : 0.0;
    return smoothstep(lo, hi, x);
}

// Pass 1, independent of every parameter: gradient = (g_d, θ in degrees, id change, ±z_near).
void sobel_edges_gradient(out vec4 gradient) {
    // Sobel x = [−1 0 1; −2 0 2; −1 0 1], y its transpose; weights by offset.
    vec2 gl = vec2(0.0);
    vec3 gnx = vec3(0.0), gny = vec3(0.0);
    float id_change = 0.0;
    float outline = 0.0;  // 1 when the neighbourhood reaches the background or the silhouette
    float near = 1e10;
#if NPR_ID_EDGES
    float id0 = id_at(ivec2(0));
#endif
    for (int j = -1; j <= 1; ++j) {
        for (int i = -1; i <= 1; ++i) {
            vec2 w = vec2(float(i) * (j == 0 ? 2.0 : 1.0), float(j) * (i == 0 ? 2.0 : 1.0));
            float z = depth_at(ivec2(i, j));
            float clamped = isnan(z) ? 1e10 : clamp(z, 1e-30, 1e10);
            float l = log(clamped);
            near = min(near, clamped);
            outline = max(outline, clamp(npr_finite(z), 0.0, 1e30) >= NPR_OUTLINE_DEPTH ? 1.0 : 0.0);
            vec3 n = clamp(npr_finite(normal_at(ivec2(i, j))), -1.0, 1.0);
            gl += w * l;
            gnx += w.x * n;
            gny += w.y * n;
#if NPR_ID_EDGES
            float idn = npr_finite(id_at(ivec2(i, j)));
            bool between_objects = abs(idn - npr_finite(id0)) > 0.5 && idn > 0.5 && npr_finite(id0) > 0.5;
            id_change = max(id_change, between_objects ? 1.0 : 0.0);
#endif
        }
    }
#if NPR_CONNECTED_SILHOUETTE
    // The silhouette anywhere in the 3×3 neighbourhood (an inner contour: the silhouette drawn
    // on the far surface beside it): four gathers at the pixel's corners cover the 3×3.
    if (outline < 0.5) {  // (a neighbourhood that reaches the background is an outline already)
        vec4 s = max(max(npr_finite(silhouette_gather(vec2(-0.5, -0.5))), npr_finite(silhouette_gather(vec2(0.5, -0.5)))),
                     max(npr_finite(silhouette_gather(vec2(-0.5, 0.5))), npr_finite(silhouette_gather(vec2(0.5, 0.5)))));
        outline = max(max(s.x, s.y), max(s.z, s.w)) > 0.0 ? 1.0 : 0.0;
    }
#endif
    float g_normal = sqrt(dot(gnx, gnx) + dot(gny, gny)) / 8.0;
    gradient = vec4(length(gl) / 8.0, degrees(2.0 * asin(min(g_normal, 1.0))), id_change,
                    outline > 0.5 ? -near : near);
}

// (outline, e_depth, e_normal, e_id) of one gradient texel: at an outline pixel (g.w < 0) the
// depth and crease lines are the outline.
vec4 npr_edge_core(vec4 g, bool depth_edges, float depth_threshold, bool normal_edges, float normal_threshold,
                   bool id_edges, float softness) {
    float e_depth = depth_edges ? npr_soft_threshold(g.x, depth_threshold, softness) : 0.0;
    float e_normal = normal_edges ? npr_soft_threshold(g.y, normal_threshold, softness) : 0.0;
    float e_id = id_edges ? g.z : 0.0;
    return g.w < 0.0 ? vec4(max(e_depth, e_normal), 0.0, 0.0, e_id) : vec4(0.0, e_depth, e_normal, e_id);
}

// The widening weight of an offset k along one axis: w(k) = clamp(R + 1 − |k|, 0, 1), R per
// edge_type channel (its x, the silhouette's, is unused). The 2D weight is w(i)·w(j), so the
// weighted maximum splits into a pass along x, then one along y.
vec4 npr_widen_weight(int k, vec4 radius) { return clamp(radius + 1.0 - abs(float(k)), 0.0, 1.0); }
vec4 npr_line_widths(float line_width, float depth_width, float crease_width, float id_width) {
    // (outline, depth, crease, id): the outline as wide as the depth lines
    return line_width * vec4(depth_width, depth_width, crease_width, id_width) * u_size.y / NPR_REFERENCE_HEIGHT;
}
vec4 npr_widen_radius(vec4 widths) { return max(vec4(0.0), (widths - 2.0) * 0.5); }
// f(z) of a gradient texel's |z_near|: the width by depth.
float npr_depth_scale(float z, float near_depth, float far_depth, float far_width) {
#if NPR_WIDTH_BY_DEPTH
    if (far_depth > near_depth) return mix(1.0, far_width, clamp((z - near_depth) / (far_depth - near_depth), 0.0, 1.0));
#endif
    return 1.0;
}

// Pass 2: each texel's thresholded core, scaled by its line's thin share (what pass 3 widens):
// once per texel here, where pass 3 would compute it again for each of its 2R + 1 taps. It
// reads the gradient at its pixel only, so it runs in pass 1's shader (except in a sweep).
void sobel_edges_core(in vec4 gradient, in bool depth_edges, in float depth_threshold, in bool normal_edges,
                      in float normal_threshold, in bool id_edges, in float softness, in float line_width,
                      in float depth_width, in float crease_width, in float id_width, in float near_depth,
                      in float far_depth, in float far_width, out vec4 core) {
    vec4 g = gradient;
    vec4 w = npr_line_widths(line_width, depth_width, crease_width, id_width)
             * npr_depth_scale(abs(g.w), near_depth, far_depth, far_width);
    // Below 2 px each of the two core pixels takes its share W/2: the line covers W pixels.
    core = min(vec4(1.0), w * 0.5) * npr_edge_core(g, depth_edges, depth_threshold, normal_edges,
                                                   normal_threshold, id_edges, softness);
}

// Pass 3: the weighted maximum of a row of cores. NPR_COMPUTED_CORE = 0 (the executor's: a
// sweep left pass 2 out) thresholds each tap's gradient here instead, as pass 2 would.
#ifndef NPR_COMPUTED_CORE
#define NPR_COMPUTED_CORE 1
#endif
void sobel_edges_widen_x(in bool depth_edges, in float depth_threshold, in bool normal_edges,
                         in float normal_threshold, in bool id_edges, in float softness, in float line_width,
                         in float depth_width, in float crease_width, in float id_width, in float near_depth,
                         in float far_depth, in float far_width, out vec4 partial) {
    vec4 widths = npr_line_widths(line_width, depth_width, crease_width, id_width);
    partial = vec4(0.0);
    for (int i = -NPR_REACH; i <= NPR_REACH; ++i) {
#if NPR_COMPUTED_CORE
        vec4 core = core_at(ivec2(i, 0));
#else
        vec4 core;
        sobel_edges_core(gradient_at(ivec2(i, 0)), depth_edges, depth_threshold, normal_edges, normal_threshold,
                         id_edges, softness, line_width, depth_width, crease_width, id_width, near_depth,
                         far_depth, far_width, core);
#endif
#if NPR_WIDTH_BY_DEPTH
        vec4 w = widths * npr_depth_scale(abs(gradient_at(ivec2(i, 0)).w), near_depth, far_depth, far_width);
#else
        vec4 w = widths;
#endif
        partial = max(partial, core * npr_widen_weight(i, npr_widen_radius(w)));
    }
}

// Pass 4: the same along y, then the silhouette merged in (already drawn at its own width).
void sobel_edges(in float silhouette_proximity, in float line_width, in float depth_width,
                 in float crease_width, in float id_width, in bool merge_outline, in float silhouette_width,
                 in float near_depth, in float far_depth, in float far_width, out float edges, out vec4 edge_type) {
    vec4 widths = npr_line_widths(line_width, depth_width, crease_width, id_width);
    vec4 widened = vec4(0.0);
    for (int j = -NPR_REACH; j <= NPR_REACH; ++j) {
#if NPR_WIDTH_BY_DEPTH
        vec4 w = widths * npr_depth_scale(abs(gradient_at(ivec2(0, j)).w), near_depth, far_depth, far_width);
#else
        vec4 w = widths;
#endif
        widened = max(widened, partial_at(ivec2(0, j)) * npr_widen_weight(j, npr_widen_radius(w)));
    }
    float s = clamp(npr_finite(silhouette_at(ivec2(0))), 0.0, 1.0);
    // A saved silhouette drawn again at silhouette_width: its distance d = 1/p − 1 to the contour.
    float p = clamp(npr_finite(silhouette_proximity), 0.0, 1.0);
    if (silhouette_width > 0.0 && p > 0.0) {
        float radius = silhouette_width * u_size.y / NPR_REFERENCE_HEIGHT;
        s = clamp(radius + 0.5 - (1.0 / p - 1.0), 0.0, 1.0);
    }
    float outline = widened.x;
#if NPR_CONNECTED_SILHOUETTE
    // The silhouette draws the outline: no second line half a width inward of it.
    if (merge_outline) outline = 0.0;
#endif
    float depth_lines = max(widened.y, outline);
    edges = max(max(max(depth_lines, widened.z), widened.w), s);
    edge_type = vec4(s, depth_lines, widened.zw);
}
