// Area pass, rim fill, drawn in place over the G-buffer's planes: a texel the surface covers
// partly (share > 0) but whose centre it misses holds background data; it takes the data of
// its front-most covered neighbour (3x3), so that shading it gives the surface's colour, not
// the background's. Every other texel is discarded (left as it is). It reads the planes only
// at texels whose centre is covered, which it never writes (see area_pass.py). CPU twin: none.
#version 450 core
#include "area_common.glsl"

uniform sampler2D normal_depth;
uniform sampler2D pref_coverage;
uniform sampler2D uv_ndotl_id;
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
    if (npr_centre_covered(p) || npr_covered_share(p) <= 0.0) {
        discard;
    }
    ivec2 source = ivec2(-1);
    float nearest = 3.4e38;
    for (int j = -1; j <= 1; ++j) {
        for (int i = -1; i <= 1; ++i) {
            ivec2 q = npr_neighbour(p, ivec2(i, j));
            if (npr_centre_covered(q)) {
                float depth = texelFetch(normal_depth, q, 0).w;
                if (depth < nearest) { nearest = depth; source = q; }
            }
        }
    }
    if (source.x < 0) {
        discard;  // no covered neighbour (a sliver thinner than a texel): stays background
    }
    out_normal_depth = texelFetch(normal_depth, source, 0);
    out_pref_coverage = vec4(texelFetch(pref_coverage, source, 0).xyz, 0.0);  // w: area_share.frag's
    out_uv_ndotl_id = texelFetch(uv_ndotl_id, source, 0);
#ifdef NPR_ALBEDO
    out_albedo = texelFetch(albedo, source, 0);
#endif
}
