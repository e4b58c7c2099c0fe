// One triangle that covers the viewport, made from gl_VertexID (no vertex buffer):
// vertices (−1,−1), (3,−1), (−1,3). `uv` runs over [0, 1] across the viewport.
#version 450 core

uniform float clip_depth;  // NDC z of the triangle

out vec2 uv;

void main() {
    vec2 corner = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);
    uv = corner;
    gl_Position = vec4(corner * 2.0 - 1.0, clip_depth, 1.0);
}
