// Area pass, last: gbuffer.coverage (pref_coverage's A, the only channel the draw writes)
// becomes the texel's covered share wherever that differs from the 0 or 1 the G-buffer pass
// wrote for its centre; elsewhere the two agree. It reads no texel of what it writes.
// CPU twin: none (the rim-alpha test compares it with the analytic covered area).
#version 450 core
#include "area_common.glsl"

layout(location = 0) out vec4 pref_coverage;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    float share = npr_covered_share(p);
    if (share == (npr_centre_covered(p) ? 1.0 : 0.0)) {
        discard;
    }
    pref_coverage = vec4(0.0, 0.0, 0.0, share);  // (xyz masked off)
}
