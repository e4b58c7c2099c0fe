// resolve: an N×N-supersampled pipeline output → one value per output pixel (--samples N).
//   box   (mode 0): the mean of the pixel's N×N samples. Colour is premultiplied, so its mean is
//                   the correctly anti-aliased colour and its alpha the covered share of the pixel;
//                   line coverage (edges, edge_type) averages the same way.
//   point (mode 1): the sample at (N/2, N/2) of the pixel: G-buffer data (depth, normals, ids) is
//                   never averaged across an edge.
// `encode` then writes 8-bit sRGB with straight alpha (npr_encode_srgb8), as a PNG stores it.
// CPU twin of the box mode: cv2.resize(INTER_AREA), which averages N×N blocks when N divides the size.
#version 450 core
#include "common.glsl"

uniform sampler2D source;
uniform int samples;
uniform int mode;
uniform bool encode;

in vec2 uv;
out vec4 result;

void main() {
    ivec2 first = ivec2(gl_FragCoord.xy) * samples;
    vec4 value = vec4(0.0);
    if (mode == 1) {
        value = texelFetch(source, first + ivec2(samples / 2), 0);
    } else {
        for (int j = 0; j < samples; ++j) {
            for (int i = 0; i < samples; ++i) {
                value += texelFetch(source, first + ivec2(i, j), 0);
            }
        }
        value /= float(samples * samples);
    }
    result = encode ? npr_encode_srgb8(value) : value;
}
