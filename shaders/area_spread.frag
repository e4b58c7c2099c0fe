// Area pass, second stage: a texel the surface covers partly (area > 0) but whose centre it
// misses (coverage 0) holds background data; it takes the data of its front-most covered
// neighbour (3x3), so that shading it gives the surface's colour, not the background's.
// Covered texels and empty ones are copied as they are. CPU twin: none (a data fix-up).
#version 450 core

uniform sampler2D normal_depth;
uniform sampler2D pref_coverage;
uniform sampler2D uv_ndotl_id;
uniform sampler2D area;
#ifdef NPR_ALBEDO
uniform sampler2D albedo;
#endif

layout(location = 0) out vec4 out_normal_depth;
layout(location = 1) out vec4 out_pref_coverage;
layout(location = 2) out vec4 out_uv_ndotl_id;
#ifdef NPR_ALBEDO
layout(location = 3) out vec4 out_albedo;
#endif

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    ivec2 last = textureSize(pref_coverage, 0) - 1;
    ivec2 source = p;
    if (texelFetch(pref_coverage, p, 0).w < 0.5 && texelFetch(area, p, 0).x > 0.0) {
        float nearest = 3.4e38;
        for (int j = -1; j <= 1; ++j) {
            for (int i = -1; i <= 1; ++i) {
                ivec2 q = clamp(p + ivec2(i, j), ivec2(0), last);
                if (texelFetch(pref_coverage, q, 0).w > 0.5) {
                    float depth = texelFetch(normal_depth, q, 0).w;
                    if (depth < nearest) { nearest = depth; source = q; }
                }
            }
        }
    }
    out_normal_depth = texelFetch(normal_depth, source, 0);
    out_pref_coverage = vec4(texelFetch(pref_coverage, source, 0).xyz, texelFetch(pref_coverage, p, 0).w);
    out_uv_ndotl_id = texelFetch(uv_ndotl_id, source, 0);
#ifdef NPR_ALBEDO
    out_albedo = texelFetch(albedo, source, 0);
#endif
}
