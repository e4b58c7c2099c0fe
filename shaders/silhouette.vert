// Silhouette pass, vertex stages: three programs from this file (npr_post/gpu/silhouette_pass.py);
// the area pass draws its rim with the default one's quads too (npr_post/gpu/area_pass.py).
//
// EDGE_TEST — which edges are drawn this frame. One vertex (a point, rasterizer discarded)
// per edge record (c, a, b, d) of npr_post/core/adjacency.py: the edge a → b, the face
// (a, b, c) on one side and (b, a, d) on the other. The slides' recipe draws every edge of
// every back face and lets the depth test keep what peeks out past the fill; an edge can
// peek out only where the surface folds away from the viewer, where a front face meets a
// back face (the contour), so the edge is appended to `drawn` when exactly one of its two
// faces is back-facing. Open boundaries and non-manifold edges come once per face with
// d = a: that degenerate "face" counts as front-facing, so the edge is drawn when its own
// face is back-facing, exactly as the brute force draws it. Facing is the sign of the
// screen-space area, as in silhouette.geom (perspective and orthographic alike); edge-on
// faces (area 0) count as front-facing, as the fill. The vertex count of the quads (6 per
// appended edge) is counted into an indirect draw command. Appends come in a different
// order from run to run; the MAX blend makes the image independent of it.
//
// default — the quads of the appended edges, 6 vertices (two triangles) per edge from
// gl_VertexID, no vertex buffer. Edge (a, b) becomes the quad reaching `half_width` pixels
// either side of it and past its ends: silhouette.geom's corners and triangulation (the same
// for either direction of the edge). The fragment stage keeps a capsule of radius `width`
// around the segment; the inner half lies over the object's own front faces and fails the
// depth test, the outer half is the visible line. Quads are pushed back by `depth_bias` (NDC)
// so that lines fail against their own fill.
//
// BRUTE_FORCE — world → clip of the mesh's vertices for silhouette.geom, which expands the
// edges of every back face itself (the tests' reference).
//
// The transform is gbuffer.vert's, in the same order, so the lines meet the fill's depth;
// camera_to_clip includes the GL_FLIP_Y of npr_post/core/camera.py. CPU twin: none; the
// tests compare the default with BRUTE_FORCE.
#version 450 core

uniform mat4 world_to_camera;
uniform mat4 camera_to_clip;

#ifdef BRUTE_FORCE
in vec3 in_position;
out float vs_planar;  // planar depth −z_camera, for the width by depth

void main() {
    vec4 camera_position = world_to_camera * vec4(in_position, 1.0);
    vs_planar = -camera_position.z;
    gl_Position = camera_to_clip * camera_position;
}
#else
uniform vec2 viewport;  // pixels

layout(std430, binding = 0) readonly buffer Positions { float positions[]; };  // world xyz per vertex

vec4 camera_position(uint vertex) {
    uint i = 3u * vertex;
    return world_to_camera * vec4(positions[i], positions[i + 1u], positions[i + 2u], 1.0);
}

vec4 clip_position(uint vertex) { return camera_to_clip * camera_position(vertex); }

vec2 to_pixels(vec4 clip) { return (clip.xy / clip.w * 0.5 + 0.5) * viewport; }

#ifdef EDGE_TEST
uniform float front_sign;  // sign of a front face's screen-space area (GL_FLIP_Y makes it −1)
uniform uint capacity;     // entries `drawn` holds

layout(std430, binding = 1) readonly buffer Records { uvec4 records[]; };  // (c, a, b, d)
layout(std430, binding = 2) buffer Command {
    uint vertex_count;  // a DrawArraysIndirectCommand: (count, instances, first, base instance)
    uint instance_count;
    uint first_vertex;
    uint base_instance;
    uint appended;      // edges appended (more than capacity only in a pathological mesh)
};
layout(std430, binding = 3) writeonly buffer Drawn { uvec2 drawn[]; };  // (a, b) per drawn edge

bool back_facing(vec2 p, vec2 q, vec2 r) {
    vec2 e1 = q - p, e2 = r - p;
    return (e1.x * e2.y - e1.y * e2.x) * front_sign < 0.0;
}

void main() {
    gl_Position = vec4(0.0);  // rasterizer discard: only the appends count
    uvec4 record = records[gl_VertexID];
    vec4 c = clip_position(record.x), a = clip_position(record.y), b = clip_position(record.z),
         d = clip_position(record.w);
    if (a.w <= 0.0 || b.w <= 0.0 || c.w <= 0.0 || d.w <= 0.0) return;  // behind the camera
    vec2 sa = to_pixels(a), sb = to_pixels(b);
    if (back_facing(sa, sb, to_pixels(c)) == back_facing(sb, sa, to_pixels(d))) return;
    uint slot = atomicAdd(appended, 1u);
    if (slot >= capacity) return;
    atomicAdd(vertex_count, 6u);
    drawn[slot] = record.yz;
}
#else
uniform float half_width;  // pixels: the line width plus one pixel of anti-aliasing fringe
uniform float depth_bias;  // NDC z added (pushed away from the camera)

layout(std430, binding = 3) readonly buffer Drawn { uvec2 drawn[]; };  // (a, b) per drawn edge

flat out vec2 v_a;  // the edge's ends, window pixels
flat out vec2 v_b;
flat out vec2 v_depth;  // and their window depths, biased (the fragment stage writes the nearest's)
flat out vec2 v_planar;  // and their planar depths −z_camera, for the width by depth

// Corner k of the quad: which end (0 = a, 1 = b) and which side (±1); the triangles
// (a+, a−, b+) and (b+, a−, b−) of silhouette.geom's strip.
const ivec2 CORNERS[6] = ivec2[6](ivec2(0, 1), ivec2(0, -1), ivec2(1, 1), ivec2(1, 1), ivec2(0, -1), ivec2(1, -1));

void main() {
    uvec2 edge = drawn[gl_VertexID / 6];
    ivec2 corner = CORNERS[gl_VertexID % 6];
    vec4 camera_a = camera_position(edge.x), camera_b = camera_position(edge.y);
    vec4 a = camera_to_clip * camera_a, b = camera_to_clip * camera_b;
    vec2 sa = to_pixels(a), sb = to_pixels(b);
    vec2 d = sb - sa;
    float len = length(d);
    d = len > 1e-6 ? d / len : vec2(1.0, 0.0);
    vec2 n = vec2(-d.y, d.x);
    vec4 clip = corner.x == 0 ? a : b;
    vec2 shift_pixels = ((corner.x == 0 ? -d : d) + float(corner.y) * n) * half_width;
    vec2 shift_ndc = shift_pixels / viewport * 2.0;
    gl_Position = vec4(clip.xy + shift_ndc * clip.w, clip.z + depth_bias * clip.w, clip.w);
    v_a = sa;
    v_b = sb;
    v_depth = vec2(a.z / a.w, b.z / b.w) * 0.5 + 0.5 + 0.5 * depth_bias;
    v_planar = vec2(-camera_a.z, -camera_b.z);
}
#endif
#endif
