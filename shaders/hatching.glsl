// hatching: UV-aligned pencil strokes, box-filtered by fwidth (CPU twin and the formula:
// npr_post/nodes/hatching.py). Ink of a pulse train of strokes `width` wide centred on integers,
// filtered over w: (I(s + w/2 + width/2) − I(s − w/2 + width/2)) / w, I(t) = floor(t)·width + min(fract(t), width).
#include "noise.glsl"

float npr_stroke_integral(float t, float width) {
    return floor(t) * width + min(t - floor(t), width);
}

float npr_stroke_coverage(float s, float width, float w) {
    float shift = 0.5 * width;
    return (npr_stroke_integral(s + 0.5 * w + shift, width) - npr_stroke_integral(s - 0.5 * w + shift, width)) / w;
}

void hatching(in vec2 uv, in float ndotl, in vec3 pref, in float coverage, in float frequency, in float angle,
              in float stroke_width, in float cross_tone, in float cross_angle, in float noise_amount,
              in float noise_scale, in int seed, in vec3 ink_color, in vec3 paper_color, out vec4 color) {
    float x = clamp(npr_finite(ndotl), 0.0, 1.0);
    vec2 t = clamp(npr_finite(uv), -1e6, 1e6);  // bounded, so Inf inputs stay finite
    float wobble = noise_amount * npr_noise(clamp(npr_finite(pref), -1e6, 1e6) * noise_scale, uint(seed));
    float a1 = radians(angle);
    float a2 = radians(angle + cross_angle);
    float s1 = frequency * (t.x * cos(a1) + t.y * sin(a1)) + wobble;
    float s2 = frequency * (t.x * cos(a2) + t.y * sin(a2)) + wobble;
    float width1 = stroke_width * (1.0 - x);
    float width2 = cross_tone > 0.0 ? stroke_width * clamp((cross_tone - x) / cross_tone, 0.0, 1.0) : 0.0;
    // Fine derivatives (GL 4.5): the CPU twin models per-pixel differences within each quad.
    float ink1 = npr_stroke_coverage(s1, width1, max(fwidthFine(s1), 1e-4));
    float ink2 = npr_stroke_coverage(s2, width2, max(fwidthFine(s2), 1e-4));
    float ink = 1.0 - (1.0 - ink1) * (1.0 - ink2);
    color = npr_premultiply(mix(paper_color, ink_color, ink), coverage);
}
