// Albedo pass, vertex stage: the G-buffer pass's transform (invariant, so the depth test EQUAL
// against that pass's depth keeps exactly its visible fragments), plus UVs and the per-vertex
// linear colour factor (npr_post/io/mesh.py Mesh.albedo).
#version 450 core

uniform mat4 world_to_camera;
uniform mat4 camera_to_clip;

in vec3 in_position;
in vec2 in_uv;
in vec3 in_albedo;

out vec2 v_uv;
out vec3 v_albedo;
invariant gl_Position;

void main() {
    v_uv = in_uv;
    v_albedo = in_albedo;
    gl_Position = camera_to_clip * (world_to_camera * vec4(in_position, 1.0));
}
