// hatching: pencil strokes on the surface at a constant density on screen (CPU twin and the
// formulas: npr_post/nodes/hatching.py). Strokes are level lines of A = F·D, F the UVs
// (NPR_HATCH_DIRECTION 0) or Pref (1: triplanar, 2: across the light); derivatives are
// differences of F between neighbouring pixels, never 2×2 quads, so a shifted G-buffer gives the
// shifted picture. Two nested octaves s_m = (A + W) / 2^m, m = floor(λ) and floor(λ) + 1,
// λ = log2(P·|∇A|), are blended by fract(λ); each stroke is box-filtered over the pixel.
#include "noise.glsl"

vec3 npr_hatch_field(ivec2 offset) {
#if NPR_HATCH_DIRECTION == 0
    return vec3(clamp(npr_finite(uv_at(offset)), -1e6, 1e6), 0.0);
#else
    return clamp(npr_finite(pref_at(offset)), -1e6, 1e6);
#endif
}

// dF along `step`: central where both one-sided differences are within a factor 2, else the
// shorter (the other crosses an occlusion); neighbours off the image or the surface are not used.
vec3 npr_hatch_derivative(vec3 here, ivec2 step, bool inside_ahead, bool inside_behind) {
    vec3 ahead = npr_hatch_field(step) - here;
    vec3 behind = here - npr_hatch_field(-step);
    bool ok_ahead = inside_ahead && npr_finite(coverage_at(step)) > 0.0;
    bool ok_behind = inside_behind && npr_finite(coverage_at(-step)) > 0.0;
    float a = length(ahead);
    float b = length(behind);
    vec3 one_sided = (ok_ahead && (!ok_behind || a < b)) ? ahead : behind;
    bool both_close = ok_ahead && ok_behind && a <= 2.0 * b && b <= 2.0 * a;
    vec3 d = both_close ? 0.5 * (ahead + behind) : one_sided;
    return (ok_ahead || ok_behind) ? d : vec3(0.0);
}

// Stroke directions D and along-stroke directions E of tone layer `layer`, projection `axis`.
void npr_hatch_direction(int layer, int axis, float angle, float cross_angle, out vec3 d, out vec3 e) {
#if NPR_HATCH_DIRECTION == 2
    vec3 ell = normalize(u_object_light);
    vec3 l = abs(ell);
    vec3 helper = (l.x <= l.y && l.x <= l.z) ? vec3(1, 0, 0) : (l.y <= l.z ? vec3(0, 1, 0) : vec3(0, 0, 1));
    vec3 e1 = normalize(cross(ell, helper));
    vec3 e2 = cross(ell, e1);
    vec3 turned = cos(radians(angle)) * e1 + sin(radians(angle)) * e2;
    vec3 f = cross(ell, turned);
    if (layer == 0) { d = ell; e = turned; }
    else if (layer == 1) { d = normalize(ell + turned); e = f; }
    else { d = normalize(ell - f); e = turned; }
#else
    float a = radians(angle + (layer == 0 ? 0.0 : (layer == 1 ? cross_angle : 0.5 * cross_angle)));
    float c = cos(a);
    float s = sin(a);
    // UVs and the plane across axis 2 hold (x, y); across axis 0 (y, z); across axis 1 (z, x).
    if (axis == 0) { d = vec3(0.0, c, s); e = vec3(0.0, -s, c); }
    else if (axis == 1) { d = vec3(s, 0.0, c); e = vec3(c, 0.0, -s); }
    else { d = vec3(c, s, 0.0); e = vec3(-s, c, 0.0); }
#endif
}

// φ in [0, 1) of stroke k at `level`, the same at every level: k's odd part and its first level.
float npr_hatch_phase(int k, int level, int layer, uint seed) {
    int v = k == 0 ? 0 : findLSB(abs(k));
    int odd = k == 0 ? 0 : (k >> v);
    int top = k == 0 ? NPR_HATCH_TOP_LEVEL : level + v;
    return float(npr_hash(ivec3(odd, top, layer), seed) >> 8u) / 16777216.0;
}

// τ: 1 inside a stroke, easing to 0 over NPR_HATCH_TAPER of its length at each end, 0 in the gap.
float npr_hatch_taper(float u, float gap) {
    float f = u - floor(u);
    return smoothstep(0.0, NPR_HATCH_TAPER, f) * smoothstep(0.0, NPR_HATCH_TAPER, (1.0 - gap) - f);
}

float npr_hatch_layer_ink(vec3 field, vec3 dx, vec3 dy, vec3 d, vec3 e, int layer, float width, float spacing_px,
                          float length_px, float noise_amount, float wobble, float press, float dark, float gap,
                          uint seed) {
    float a = dot(field, d);
    float gx = dot(dx, d);
    float gy = dot(dy, d);
    float gradient = sqrt(gx * gx + gy * gy);
    float lam = clamp(log2(max(spacing_px * gradient, 1e-30)), -NPR_HATCH_LEVEL_RANGE, NPR_HATCH_LEVEL_RANGE);
    float n = floor(lam);
    float t = lam - n;
    float b = dot(field, e);
    float along_per_stroke = b * (spacing_px / length_px);  // B in stroke lengths at level 0
    float shifted = a + noise_amount * exp2(lam) * wobble;
    float footprint = abs(gx) + abs(gy);
    float total = 0.0;
    for (int m = 0; m < 2; ++m) {
        float level = n + float(m);
        float weight = m == 0 ? 1.0 - t : t;
        float scale = exp2(-level);
        float s = clamp(shifted * scale, -NPR_HATCH_STROKE_RANGE, NPR_HATCH_STROKE_RANGE);
        float f = max(footprint * scale, 1e-4);
        float k0 = floor(s + 0.5);
        // A level's strokes are L/P times their spacing long: L/2 … L pixels on screen at level
        // n, L … 2L at n + 1.
        float u = clamp(along_per_stroke * scale, -NPR_HATCH_STROKE_RANGE, NPR_HATCH_STROKE_RANGE);
        float level_ink = 0.0;
        // Stroke k reaches the footprint only if |k − s| < half width + f/2 ≤ width·press/2 + f/2
        // (τ ≤ 1): the others ink nothing, and skipping them is exact.
        float reach = 0.5 * width * press + 0.5 * f;
        for (int o = -1; o <= 1; ++o) {
            float k = k0 + float(o);
            if (abs(k - s) >= reach) continue;
            float phase = npr_hatch_phase(int(k), int(level), layer, seed);
            float half_width = 0.5 * width * npr_hatch_taper(u + phase, gap) * press;
            float overlap = min(k + half_width, s + 0.5 * f) - max(k - half_width, s - 0.5 * f);
            level_ink += max(overlap, 0.0) / f;
        }
        total += weight * min(level_ink, 1.0) * dark;
    }
    return total;
}

// full · clamp((tone − x) / tone, 0, 1): a tone layer's width.
float npr_hatch_width(float x, float tone, float full) {
    return tone > 0.0 ? full * clamp((tone - x) / tone, 0.0, 1.0) : 0.0;
}

void hatching(in float ndotl, in int direction, in float spacing, in float angle, in float cross_angle,
              in float stroke_width, in float single_tone, in float cross_tone, in float third_tone, in float shade,
              in float stroke_length, in float stroke_gap, in float pressure, in float noise_amount,
              in float noise_scale, in int seed, in vec3 ink_color, in vec3 paper_color, out vec4 color) {
    float coverage = npr_finite(coverage_at(ivec2(0)));
    if (!(coverage > 0.0)) {
        // Off the surface the colour is premultiplied to 0 whatever the strokes: skip them. On
        // llvmpipe a block of background pixels then runs none of the rest (sketch's hatching
        // + composite pass at 1080p on spot: 325 -> 182 ms hand-timed, the same bytes).
        color = vec4(0.0);
        return;
    }
    float x = clamp(npr_finite(ndotl), 0.0, 1.0);
    vec3 pref = clamp(npr_finite(pref_at(ivec2(0))), -1e6, 1e6);  // bounded, so Inf inputs stay finite
    vec3 field = npr_hatch_field(ivec2(0));
    ivec2 pixel = ivec2(floor(uv * u_size));
    ivec2 size = ivec2(u_size);
    vec3 dx = npr_hatch_derivative(field, ivec2(1, 0), pixel.x + 1 < size.x, pixel.x > 0);
    vec3 dy = npr_hatch_derivative(field, ivec2(0, 1), pixel.y + 1 < size.y, pixel.y > 0);
    uint s = uint(seed);
    vec3 q = pref * noise_scale;
    float wobble = npr_noise(q, s);
    float push = npr_noise(q * NPR_HATCH_PRESSURE_SCALE, s + NPR_HATCH_SEED_PRESSURE);
    float press = max(1.0 + pressure * push, 0.0);
    float dark = clamp(1.0 - pressure * 0.5 * (1.0 - push), 0.0, 1.0);
    float spacing_px = max(spacing * u_size.y / 480.0, NPR_HATCH_MIN_SPACING);
    float length_px = max(stroke_length * u_size.y / 480.0, 1e-3);
#if NPR_HATCH_DIRECTION == 1
    vec3 normal = cross(dx, dy);
    float normal_length = length(normal);
    normal = normal_length > 0.0 ? normal / normal_length : vec3(0.0);
    vec3 n2 = normal * normal;
    vec3 n4 = n2 * n2;
    float n4_sum = n4.x + n4.y + n4.z;
    vec3 weights = n4_sum > 0.0 ? n4 / max(n4_sum, 1e-30) : vec3(1.0 / 3.0);
    // Projections that weigh under NPR_HATCH_MIN_WEIGHT are dropped (the rest renormalised), so most
    // pixels draw one or two of the three.
    weights *= vec3(greaterThanEqual(weights, vec3(NPR_HATCH_MIN_WEIGHT)));
    weights /= weights.x + weights.y + weights.z;
#endif
    float blank = 1.0;
    for (int layer = 0; layer < 3; ++layer) {
        float tone = layer == 0 ? single_tone : (layer == 1 ? cross_tone : third_tone);
        float width = npr_hatch_width(x, tone, stroke_width);
        if (width <= 0.0) continue;  // a zero-width layer inks nothing: skipping it is exact
        float ink = 0.0;
        vec3 d, e;
#if NPR_HATCH_DIRECTION == 1
        // The three projections written out: no dynamic indexing, which llvmpipe spills to memory.
        if (weights.x > 0.0) {
            npr_hatch_direction(layer, 0, angle, cross_angle, d, e);
            ink += weights.x * npr_hatch_layer_ink(field, dx, dy, d, e, layer, width, spacing_px, length_px,
                                                   noise_amount, wobble, press, dark, stroke_gap, s);
        }
        if (weights.y > 0.0) {
            npr_hatch_direction(layer, 1, angle, cross_angle, d, e);
            ink += weights.y * npr_hatch_layer_ink(field, dx, dy, d, e, layer, width, spacing_px, length_px,
                                                   noise_amount, wobble, press, dark, stroke_gap, s);
        }
        if (weights.z > 0.0) {
            npr_hatch_direction(layer, 2, angle, cross_angle, d, e);
            ink += weights.z * npr_hatch_layer_ink(field, dx, dy, d, e, layer, width, spacing_px, length_px,
                                                   noise_amount, wobble, press, dark, stroke_gap, s);
        }
#else
        npr_hatch_direction(layer, 2, angle, cross_angle, d, e);
        ink = npr_hatch_layer_ink(field, dx, dy, d, e, layer, width, spacing_px, length_px, noise_amount, wobble,
                                  press, dark, stroke_gap, s);
#endif
        blank *= 1.0 - clamp(ink, 0.0, 1.0);
    }
    float graphite = npr_hatch_width(x, third_tone, 1.0);
    float ink = 1.0 - (1.0 - shade * graphite * graphite) * blank;
    color = npr_premultiply(mix(paper_color, ink_color, ink), coverage);
}
