// Area pass, fragment stage: 1 wherever a triangle covers a sample of the 4x multisampled
// target; resolved, each texel holds the share of its 4 samples (GL's rotated-grid pattern)
// the surface covers.
#version 450 core

layout(location = 0) out float covered;

void main() {
    covered = 1.0;
}
