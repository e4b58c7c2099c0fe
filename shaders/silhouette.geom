// Silhouette pass, geometry stage of the brute-force reference (method="brute"): the slides'
// recipe — back faces drawn as lines over the filled surface, the depth test keeping only what
// peeks out — with each line expanded into a screen-space quad, because core profiles do not
// promise glLineWidth above 1. The default method draws only the contour edges instead
// (silhouette.vert); tests/test_silhouette.py compares the two.
//
// Per back-facing triangle, each edge (a, b) becomes a quad reaching `half_width` pixels
// either side of it and past its ends; the fragment stage keeps a capsule of radius `width`
// around the segment (round caps: joints have no gaps, and an edge that points outward does
// not poke a spike past the line). The inner half lies over the object's own front faces and
// fails the depth test; the outer half is the visible line, `width` pixels wide. Quads are
// pushed back by `depth_bias` (NDC) so that edges of back faces seen head-on through openings
// fail against their own fill; seen obliquely, the fill beside an edge is farther than the
// flat quad, and a wireframe shows (the contour-only method draws none). CPU twin: none
// (rasterisation); see tests/test_silhouette.py.
#version 450 core

layout(triangles) in;
layout(triangle_strip, max_vertices = 12) out;

uniform vec2 viewport;      // pixels
uniform float half_width;   // pixels: the line width plus one pixel of anti-aliasing fringe
uniform float depth_bias;   // NDC z added (pushed away from the camera)
uniform float front_sign;   // sign of a front face's screen-space area (GL_FLIP_Y makes it −1)

flat out vec2 v_a;  // the edge's ends, window pixels
flat out vec2 v_b;
flat out vec2 v_depth;  // and their window depths, biased (the fragment stage writes the nearest's)
flat out vec2 v_planar;  // and their planar depths, for the width by depth
in float vs_planar[];

vec2 to_pixels(vec4 clip) { return (clip.xy / clip.w * 0.5 + 0.5) * viewport; }

void emit(vec4 clip, vec2 shift_pixels, vec2 a, vec2 b, vec2 depths, vec2 planar) {
    vec2 shift_ndc = shift_pixels / viewport * 2.0;
    gl_Position = vec4(clip.xy + shift_ndc * clip.w, clip.z + depth_bias * clip.w, clip.w);
    v_a = a;
    v_b = b;
    v_depth = depths;
    v_planar = planar;
    EmitVertex();
}

void main() {
    vec4 p[3] = vec4[3](gl_in[0].gl_Position, gl_in[1].gl_Position, gl_in[2].gl_Position);
    if (p[0].w <= 0.0 || p[1].w <= 0.0 || p[2].w <= 0.0) return;  // behind the camera
    vec2 s[3] = vec2[3](to_pixels(p[0]), to_pixels(p[1]), to_pixels(p[2]));
    vec2 e1 = s[1] - s[0], e2 = s[2] - s[0];
    float area = e1.x * e2.y - e1.y * e2.x;
    if (area * front_sign >= 0.0) return;  // front faces (and edge-on ones) are the fill
    for (int i = 0; i < 3; ++i) {
        vec4 a = p[i], b = p[(i + 1) % 3];
        vec2 d = s[(i + 1) % 3] - s[i];
        float len = length(d);
        d = len > 1e-6 ? d / len : vec2(1.0, 0.0);
        vec2 n = vec2(-d.y, d.x);
        vec2 sa = s[i], sb = s[(i + 1) % 3];
        vec2 depths = vec2(a.z / a.w, b.z / b.w) * 0.5 + 0.5 + 0.5 * depth_bias;
        vec2 planar = vec2(vs_planar[i], vs_planar[(i + 1) % 3]);
        emit(a, (-d + n) * half_width, sa, sb, depths, planar);
        emit(a, (-d - n) * half_width, sa, sb, depths, planar);
        emit(b, (d + n) * half_width, sa, sb, depths, planar);
        emit(b, (d - n) * half_width, sa, sb, depths, planar);
        EndPrimitive();
    }
}
