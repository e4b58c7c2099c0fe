// sobel_edges: lines from Sobel on log depth and on normals, an optional object-id boundary,
// widened to a resolution-independent width, merged with the silhouette channel.
// CPU twin (OpenCV, BORDER_REPLICATE = GL clamp-to-edge): npr_post/nodes/sobel_edges.py.
//   ℓ = ln(clamp(Z, 1e-30, 1e10))        relative to depth; the 1e10 background stays finite
//   g_d = |Sobel(ℓ)| / 8                  a step of Δℓ gives Δℓ/2 on the two pixels beside it
//   g_n = |Sobel(N)| / 8,  θ = 2 asin(min(g_n, 1))   the angle between the normals across a crease
//   e = soft threshold of g_d at depth_threshold, of θ at normal_threshold (degrees)
//   core = (max(e_depth, e_normal, e_id), e_depth, e_normal, e_id): one texture for the widening pass
//   widened: max over |o| ≤ R of core(x + o)·clamp(R + 1 − |o|, 0, 1)
//   R = max(0, (line_width·H/480 − 2)/2): the 3×3 core is about 2 pixels wide already.

const int NPR_MAX_RADIUS = 16;

float npr_log_depth(float z) {
    return log(isnan(z) ? 1e10 : clamp(z, 1e-30, 1e10));
}

// 0 below threshold·(1 − softness), 1 above threshold·(1 + softness), smooth between.
float npr_soft_threshold(float x, float threshold, float softness) {
    float lo = threshold * (1.0 - softness), hi = threshold * (1.0 + softness);
    if (hi <= lo) return x >= threshold ? 1.0 : 0.0;
    return smoothstep(lo, hi, x);
}

void sobel_edges_detect(in bool depth_edges, in float depth_threshold, in bool normal_edges,
                        in float normal_threshold, in bool id_edges, in float softness, in float line_width,
                        out vec4 core) {
    // Sobel x = [−1 0 1; −2 0 2; −1 0 1], y its transpose; weights by offset.
    vec2 gl = vec2(0.0);
    vec3 gnx = vec3(0.0), gny = vec3(0.0);
    float id0 = id_at(ivec2(0)), id_change = 0.0;
    for (int j = -1; j <= 1; ++j) {
        for (int i = -1; i <= 1; ++i) {
            vec2 w = vec2(float(i) * (j == 0 ? 2.0 : 1.0), float(j) * (i == 0 ? 2.0 : 1.0));
            float l = npr_log_depth(depth_at(ivec2(i, j)));
            vec3 n = clamp(npr_finite(normal_at(ivec2(i, j))), -1.0, 1.0);
            gl += w * l;
            gnx += w.x * n;
            gny += w.y * n;
            id_change = max(id_change, abs(id_at(ivec2(i, j)) - id0) > 0.5 ? 1.0 : 0.0);
        }
    }
    float g_depth = length(gl) / 8.0;
    float g_normal = sqrt(dot(gnx, gnx) + dot(gny, gny)) / 8.0;
    float angle = degrees(2.0 * asin(min(g_normal, 1.0)));
    float e_depth = depth_edges ? npr_soft_threshold(g_depth, depth_threshold, softness) : 0.0;
    float e_normal = normal_edges ? npr_soft_threshold(angle, normal_threshold, softness) : 0.0;
    float e_id = id_edges ? id_change : 0.0;
    core = vec4(max(max(e_depth, e_normal), e_id), e_depth, e_normal, e_id);
}

void sobel_edges(in float silhouette, in bool depth_edges, in float depth_threshold, in bool normal_edges,
                 in float normal_threshold, in bool id_edges, in float softness, in float line_width,
                 out float edges, out vec4 edge_type) {
    float radius = max(0.0, (line_width * u_size.y / 480.0 - 2.0) * 0.5);
    int reach = min(int(ceil(radius)), NPR_MAX_RADIUS);
    vec4 widened = vec4(0.0);
    for (int j = -reach; j <= reach; ++j) {
        for (int i = -reach; i <= reach; ++i) {
            float weight = clamp(radius + 1.0 - length(vec2(i, j)), 0.0, 1.0);
            if (weight > 0.0) widened = max(widened, core_at(ivec2(i, j)) * weight);
        }
    }
    float s = clamp(npr_finite(silhouette), 0.0, 1.0);
    edges = max(widened.x, s);
    edge_type = vec4(s, widened.yzw);
}
