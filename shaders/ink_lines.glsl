// ink_lines: lines that swell and thin with pressure from the surface noise, wobble, and darken
// where they cross (CPU twin and the formulas: npr_post/nodes/ink_lines.py). Passes: the nearest
// covered Pref along x; along y, then the noise field (ν, wobble); whether a line is near (along
// x here, along y in the next pass, which skips the brush where none is); each line type grown by
// ρ = clamp(½W(1 + pressure·ν), 0, ρ_max) with a round brush; the wobbled, bilinear read and
// lines = 1 − Π(1 − opacity·c_f) over the line families.
#include "noise.glsl"

void ink_lines_fill_x(out vec4 filled) {
    filled = vec4(0.0);
    for (int k = 0; k <= NPR_INK_FILL; ++k) {
        for (int side = 0; side < 2; ++side) {
            int o = side == 0 ? k : -k;
            if ((k == 0 && side == 1) || filled.w > 0.0) continue;
            if (npr_finite(coverage_at(ivec2(o, 0))) > 0.0)
                filled = vec4(clamp(npr_finite(pref_at(ivec2(o, 0))), -1e6, 1e6), 1.0);
        }
    }
}

void ink_lines_field(in float noise_scale, in float wobble, in float wobble_scale, in int seed,
                     out vec4 noise_field) {
    vec4 found = vec4(0.0);
    for (int k = 0; k <= NPR_INK_FILL; ++k) {
        for (int side = 0; side < 2; ++side) {
            int o = side == 0 ? k : -k;
            if ((k == 0 && side == 1) || found.w > 0.0) continue;
            vec4 candidate = filled_at(ivec2(0, o));
            if (candidate.w > 0.0) found = candidate;
        }
    }
    if (found.w == 0.0) {
        noise_field = vec4(0.0);
        return;
    }
    uint s = uint(seed);
    noise_field = vec4(npr_noise(found.xyz * noise_scale, s), 0.0, 0.0, 1.0);
    if (wobble > 0.0) {
        float amplitude = wobble * u_size.y / 480.0;
        vec3 q = found.xyz * wobble_scale;
        noise_field.yz = vec2(amplitude * npr_noise(q, s + 1u), amplitude * npr_noise(q, s + 2u));
    }
}

// The strongest line of any type within the brush's reach along x. The dilate takes its
// maximum along y: where that is 0 every tap of the brush reads 0 and the dilate's result is 0
// exactly, so it skips them (most of an image is far from any line; the taps are the cost).
void ink_lines_near(out float near) {
    near = 0.0;
    for (int i = -NPR_INK_REACH; i <= NPR_INK_REACH; ++i) {
        vec4 e = clamp(npr_finite(edge_type_at(ivec2(i, 0))), 0.0, 1.0);
        near = max(near, max(max(e.x, e.y), max(e.z, e.w)));
    }
}

void ink_lines_dilate(in float width, in float pressure, out vec4 grown) {
    grown = vec4(0.0);
    float near = 0.0;
    for (int j = -NPR_INK_REACH; j <= NPR_INK_REACH; ++j) {
        near = max(near, near_at(ivec2(0, j)));
    }
    if (near == 0.0) {
        return;
    }
    float width_px = width * u_size.y / 480.0;
    float limit = 0.5 * width_px * (1.0 + pressure);
    float rho = clamp(0.5 * width_px * (1.0 + pressure * noise_field_at(ivec2(0)).x), 0.0, limit);
    for (int j = -NPR_INK_REACH; j <= NPR_INK_REACH; ++j) {
        for (int i = -NPR_INK_REACH; i <= NPR_INK_REACH; ++i) {
            float weight = clamp(rho + 1.0 - sqrt(float(i * i + j * j)), 0.0, 1.0);
            grown = max(grown, clamp(npr_finite(edge_type_at(ivec2(i, j))), 0.0, 1.0) * weight);
        }
    }
}

void ink_lines(in float opacity, out float lines) {
    vec2 w = noise_field_at(ivec2(0)).yz;
    vec2 base = floor(w);
    vec2 t = w - base;
    ivec2 b = ivec2(base);
    vec4 top = grown_at(b) * (1.0 - t.x) + grown_at(b + ivec2(1, 0)) * t.x;
    vec4 bottom = grown_at(b + ivec2(0, 1)) * (1.0 - t.x) + grown_at(b + ivec2(1, 1)) * t.x;
    vec4 c = top * (1.0 - t.y) + bottom * t.y;
    // Families: contours (silhouette and depth lines run along each other), creases, ids.
    vec3 keep = 1.0 - clamp(opacity * vec3(max(c.x, c.y), c.z, c.w), 0.0, 1.0);
    lines = 1.0 - keep.x * keep.y * keep.z;
}
