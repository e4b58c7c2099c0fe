// G-buffer pass, vertex stage: world → camera → clip.
// Normals turn with the rotation part of world_to_camera (rigid, so no inverse
// transpose is needed). camera_to_clip includes the GL_FLIP_Y of npr_post/camera.py.
// CPU twin: none (rasterisation); checked against ray casts in tests/test_gbuffer.py.
#version 450 core

uniform mat4 world_to_camera;
uniform mat4 camera_to_clip;

in vec3 in_position;  // world
in vec3 in_rest;      // object space (Pref)
in vec3 in_normal;    // world
in vec2 in_uv;
in float in_id;

out vec3 v_position;  // camera space
out vec3 v_normal;    // camera space, not yet normalised
out vec3 v_rest;
out vec2 v_uv;
flat out float v_id;
invariant gl_Position;  // the albedo pass tests EQUAL against this depth

void main() {
    vec4 p = world_to_camera * vec4(in_position, 1.0);
    v_position = p.xyz;
    v_normal = mat3(world_to_camera) * in_normal;
    v_rest = in_rest;
    v_uv = in_uv;
    v_id = in_id;
    gl_Position = camera_to_clip * p;
}
