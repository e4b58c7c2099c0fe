// fill_outside: the texels of a pass's output outside its bbox (npr_post/core/bbox.py), each
// the value of the nearest texel inside: the box's edge holds the value the pass gives
// everywhere outside it. Drawn in place over the same texture, scissored to the strips
// outside the box, so it reads only the box and writes only outside it (disjoint texels).
// CPU twin: none (the bbox tests compare every output with the whole-image run's).
#version 450 core

uniform sampler2D source;
uniform ivec4 box;  // first and last texel of the box, inclusive: (x0, y0, x1, y1)

layout(location = 0) out vec4 value;

void main() {
    value = texelFetch(source, clamp(ivec2(gl_FragCoord.xy), box.xy, box.zw), 0);
}
