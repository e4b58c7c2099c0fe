// The area pass's reads (npr_post/gpu/area_pass.py): a texel's covered share of its 4
// multisamples (GL's rotated-grid pattern, the union of the triangles: exact k/4), and
// whether the G-buffer pass covered its centre (its flags target, 1 or 0: gbuffer.frag).
uniform sampler2DMS multisampled;
uniform sampler2D centre;

float npr_covered_share(ivec2 p) {
    float covered = 0.0;
    for (int i = 0; i < 4; ++i) {
        covered += texelFetch(multisampled, p, i).x;
    }
    return 0.25 * covered;
}

bool npr_centre_covered(ivec2 p) { return texelFetch(centre, p, 0).x > 0.5; }

// The texel `offset` from p, clamped to the image.
ivec2 npr_neighbour(ivec2 p, ivec2 offset) { return clamp(p + offset, ivec2(0), textureSize(centre, 0) - 1); }
