// Fills the G-buffer's background after the mesh is drawn: a full-screen triangle
// at the far plane with depth test ≤ passes only where no surface wrote depth.
// Cheaper than clearing three RGBA32F targets, and it writes SPEC §2's background
// values (Z = 1e10, everything else 0) where a clear could only write one colour.
#version 450 core

uniform float background_depth;

layout(location = 0) out vec4 normal_depth;
layout(location = 1) out vec4 pref_coverage;
layout(location = 2) out vec4 uv_ndotl_id;
layout(location = 3) out float centre;  // (a target only with --samples > 1)

void main() {
    normal_depth = vec4(0.0, 0.0, 0.0, background_depth);
    pref_coverage = vec4(0.0);
    uv_ndotl_id = vec4(0.0);
    centre = 0.0;
}
