// paper: a seeded procedural sheet under the drawing (CPU twin and the formulas:
// npr_post/nodes/paper.py). q = pixel centre · 480 / H; grain = two octaves of gradient noise of
// q / grain_size; fibres = the zero lines of noise stretched along three directions; the drawing
// (premultiplied, over white) is multiplied onto the sheet, catching on the grain's ridges.
#include "noise.glsl"

void paper(in vec4 drawing, in float coverage, in vec3 paper_color, in float grain_size, in float grain_amount, in float fibre_size,
           in float fibres, in float tooth, in int seed, in bool sheet, out vec4 color) {
    uint s = uint(seed);
    float scale = 480.0 / u_size.y;
    vec2 q = vec2((floor(uv.x * u_size.x) + 0.5) * scale, (floor(uv.y * u_size.y) + 0.5) * scale);
    float g = max(grain_size, 1e-3);
    float grain = clamp(0.5 + 0.35 * (npr_noise_2d(q / g, NPR_PAPER_GRAIN_PLANE_0, s)
                                      + 0.5 * npr_noise_2d(2.0 * q / g, NPR_PAPER_GRAIN_PLANE_1, s)), 0.0, 1.0);
    float f = max(fibre_size, 1e-3);
    float fibre = 0.0;
    for (int j = 0; j < 3; ++j) {
        float a = radians(NPR_PAPER_FIBRE_TURN + NPR_PAPER_FIBRE_STEP * float(j));
        float c = cos(a);
        float sn = sin(a);
        vec2 r = vec2((c * q.x + sn * q.y) * NPR_PAPER_FIBRE_STRETCH, -sn * q.x + c * q.y) / f;
        float streak = 1.0 - abs(npr_noise_2d(r, NPR_PAPER_FIBRE_PLANE + j, s));
        fibre = max(fibre, pow(max(streak, 0.0), NPR_PAPER_FIBRE_SHARPNESS));
    }
    float tone = 1.0 - grain_amount * (1.0 - grain) - fibres * fibre;
    vec3 sheet_rgb = paper_color * tone;
    vec4 d = npr_finite(drawing);
    float alpha = clamp(d.a, 0.0, 1.0);
    vec3 taken = clamp(1.0 - (clamp(d.rgb, -1e30, 1e30) + (1.0 - alpha)), 0.0, 1.0);
    float catch_ = 1.0 - tooth * (1.0 - grain);
    if (sheet) {
        color = vec4(sheet_rgb * (1.0 - taken * catch_), 1.0);
    } else {
        // Without the sheet: ink on the surface skips to white, beside it to the plate.
        float surface = min(clamp(npr_finite(coverage), 0.0, 1.0), alpha);
        float kept = surface + (alpha - surface) * catch_;
        color = vec4(kept - catch_ * (alpha - clamp(d.rgb, -1e30, 1e30)), kept);
    }
}
