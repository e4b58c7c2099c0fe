// Area pass, resolve: x = the share of a texel's 4 samples (GL's rotated-grid pattern) the
// surface covers, y = whether the G-buffer pass covered its centre (see area_pass.py).
// CPU twin: none (the rim-alpha test compares it with the analytic covered area).
#version 450 core

uniform sampler2DMS multisampled;
uniform sampler2D pref_coverage;

layout(location = 0) out vec2 share_centre;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    float covered = 0.0;
    for (int i = 0; i < 4; ++i) {
        covered += texelFetch(multisampled, p, i).x;
    }
    share_centre = vec2(0.25 * covered, texelFetch(pref_coverage, p, 0).w);
    // The rim mask for area_spread.frag: covered in part, centre missed.
    gl_FragDepth = (share_centre.y < 0.5 && covered > 0.0) ? 1.0 : 0.0;
}
