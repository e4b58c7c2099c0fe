// Area pass, first over the rim quads: 0 in every sample they cover of the multisampled
// target, the only texels the rim draws read it at (see area_pass.py). CPU twin: none.
#version 450 core

layout(location = 0) out float covered;

void main() {
    covered = 0.0;
}
