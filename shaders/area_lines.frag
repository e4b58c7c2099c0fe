// Area pass, lines at the rim, blended with MAX into the silhouette target: a texel whose centre
// the surface covers but whose share is below 1 lies on the outline against the background. Its
// centre hid the silhouette line there (the line's depth test sees only the centre), so its
// uncovered part held neither surface nor line: a pinhole in the outline's alpha after the
// resolve. It takes the largest line coverage of its 3x3 neighbours whose centre the surface
// misses (the line's own texels), so lines over the surface close it: alpha 1, as at N = 1.
// It reads the lines only at texels whose centre is missed and writes only covered ones (see
// area_pass.py). CPU twin: none (tests/test_samples.py measures the outline's alpha).
#version 450 core
#include "area_common.glsl"

uniform sampler2D silhouette;

layout(location = 0) out vec4 line;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    if (!npr_centre_covered(p) || npr_covered_share(p) >= 1.0) {
        discard;  // centre missed (the rim fill's texels) or wholly covered
    }
    float coverage = 0.0;
    for (int j = -1; j <= 1; ++j) {
        for (int i = -1; i <= 1; ++i) {
            ivec2 q = npr_neighbour(p, ivec2(i, j));
            if (!npr_centre_covered(q)) {
                coverage = max(coverage, texelFetch(silhouette, q, 0).x);
            }
        }
    }
    if (coverage <= 0.0) {
        discard;  // no line beside it (the pipeline draws none here)
    }
    line = vec4(coverage, 0.0, 0.0, 1.0);
}
