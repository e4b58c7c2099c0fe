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
    // The rim mask, as depth: 1 where covered in part with the centre missed (area_spread.frag
    // fills those), 0.75 where the centre is covered but not all of it (area_lines.frag), else 0.
    bool centre = share_centre.y > 0.5;
    gl_FragDepth = (!centre && covered > 0.0) ? 1.0 : (centre && covered < 4.0) ? 0.75 : 0.0;
}
