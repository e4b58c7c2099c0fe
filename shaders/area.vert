// Area pass, vertex stage: the G-buffer pass's transform, nothing else (see area_pass.py).
#version 450 core

uniform mat4 world_to_camera;
uniform mat4 camera_to_clip;

in vec3 in_position;

void main() {
    gl_Position = camera_to_clip * (world_to_camera * vec4(in_position, 1.0));
}
