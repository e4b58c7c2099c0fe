// resolve: an N×N-supersampled pipeline output → one value per output pixel (--samples N).
//   box   (mode 0): the mean of the pixel's N×N samples. Colour is premultiplied, so its mean is
//                   the correctly anti-aliased colour and its alpha the covered share of the pixel;
//                   line coverage (edges, edge_type) averages the same way.
//   point (mode 1): the sample at (N/2, N/2) of the pixel: G-buffer data (depth, normals, ids) is
//                   never averaged across an edge.
// NPR_ENCODE then writes 8-bit sRGB with straight alpha (npr_encode_srgb8), as a PNG stores it.
// CPU twin of the box mode: cv2.resize(INTER_AREA), which averages N×N blocks when N divides the size.
// NPR_SAMPLES, NPR_POINT and NPR_ENCODE are compile-time constants (resolve.py compiles one
// program per combination), so llvmpipe unrolls the loop: the 1080p resolve of N = 2 takes
// 17–22 ms, where a uniform loop bound and branches took 40–45 (hand-timed).
#version 450 core
#include "common.glsl"

uniform sampler2D source;

in vec2 uv;
out vec4 result;

void main() {
    ivec2 first = ivec2(gl_FragCoord.xy) * NPR_SAMPLES;
#if NPR_POINT
    vec4 value = texelFetch(source, first + ivec2(NPR_SAMPLES / 2), 0);
#else
    vec4 value = vec4(0.0);
    for (int j = 0; j < NPR_SAMPLES; ++j) {
        for (int i = 0; i < NPR_SAMPLES; ++i) {
            value += texelFetch(source, first + ivec2(i, j), 0);
        }
    }
    value /= float(NPR_SAMPLES * NPR_SAMPLES);
#endif
#if NPR_ENCODE
    result = npr_encode_srgb8(value);
#else
    result = value;
#endif
}
