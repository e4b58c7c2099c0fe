// Area pass, fragment stage: 1 wherever a triangle covers a sample of the 4x multisampled
// target; the mean of a texel's 4 samples (area_common.glsl) is the share of it the surface
// covers.
#version 450 core

layout(location = 0) out float covered;

void main() {
    covered = 1.0;
}
