// anisotropic_kuwahara: kuwahara's 8 smooth sectors on an ellipse along the local edge direction
// (Kyprianidis et al. 2009), on a premultiplied colour. CPU twin (cv2.Sobel and cv2.GaussianBlur
// for the tensor, BORDER_REPLICATE = GL clamp-to-edge; the sums tap by tap) and the formula:
// npr_post/nodes/anisotropic_kuwahara.py.
//   pass 1: tensor = Σ_rgba (g_x², g_x g_y, g_y²), g = 3×3 Sobel of the clamped colour
//   pass 2: the tensor smoothed along x by the Gaussian NPR_AK_TENSOR_WEIGHTS (offsets 0…T)
//   pass 3: the same along y at this pixel, then A = sqrt((E − G)² + 4F²)/(E + G),
//           ψ = atan2(2F, E − G)/2 + π/2; each tap o inside the ellipse (its chords, row by row) maps to
//           p = (u_x·α/(α + A), u_y·(α + A)/α), u = o rotated by −ψ, with weight
//           g(|p|) = exp(−|p|²/2(R/2)²) − exp(−2) (|p| < R) times sector i's lobe
//           (1 + (−1)^i cos 4θ)/2 within π/4 of its centre iπ/4 (= cos²(2(θ − iπ/4)));
//           m_i, s_i² from the weighted sums of c − c(p); α_i = ((1 + 255σ_min)/(1 + 255σ_i))^q;
//           color = Σ α_i m_i / Σ α_i
// NPR_AK_REACH (K, the largest semi-axis), NPR_AK_TENSOR_REACH and NPR_AK_TENSOR_WEIGHTS come
// from specialize.
#ifndef NPR_AK_REACH
#define NPR_AK_REACH 0
#define NPR_AK_TENSOR_REACH 0
#define NPR_AK_TENSOR_WEIGHTS float[](1.0)
#endif
const float npr_ak_tw[NPR_AK_TENSOR_REACH + 1] = NPR_AK_TENSOR_WEIGHTS;
const float NPR_AK_PI = 3.14159265358979;
const float NPR_AK_HALF_WIDTH = 0.70710678118654752;  // cos(π/4)
const vec2 npr_ak_centre[8] = vec2[](vec2(1.0, 0.0), vec2(0.70710678118654752, 0.70710678118654752),
    vec2(0.0, 1.0), vec2(-0.70710678118654752, 0.70710678118654752), vec2(-1.0, 0.0),
    vec2(-0.70710678118654752, -0.70710678118654752), vec2(0.0, -1.0), vec2(0.70710678118654752, -0.70710678118654752));

#include "kuwahara_sectors.glsl"

vec4 npr_ak_fetch(ivec2 offset) { return npr_kuwahara_clamped(color_at(offset)); }

// w of the tensor passes: the largest clamped colour component over a square, 0 where every
// colour in it is 0 (off the surface, a premultiplied colour is). Pass 1 takes the 3×3, pass 2
// that along x within K and pass 3 along y within K: the square of half-size K + 1 holds every
// tap of the ellipse, so where it is 0 each tap's d = c − c0 is 0 and so is the colour, and pass
// 3 returns at once (the time this saves: the node's module docstring).
void anisotropic_kuwahara_tensor(out vec4 tensor) {
    vec4 gx = vec4(0.0), gy = vec4(0.0);
    float peak = 0.0;
    for (int j = -1; j <= 1; ++j) {
        for (int i = -1; i <= 1; ++i) {
            vec4 c = npr_ak_fetch(ivec2(i, j));
            gx += float(i) * (j == 0 ? 2.0 : 1.0) * c;
            gy += float(j) * (i == 0 ? 2.0 : 1.0) * c;
            peak = max(peak, max(max(c.r, c.g), max(c.b, c.a)));  // clamped: never negative
        }
    }
    tensor = vec4(dot(gx, gx), dot(gx, gy), dot(gy, gy), peak);
}

// radius and alpha set K (NPR_AK_REACH), the reach of the w channel.
void anisotropic_kuwahara_tensor_x(in float radius, in float alpha, in float tensor_sigma, out vec4 tensor_x) {
    tensor_x = vec4(0.0);
    for (int i = -NPR_AK_TENSOR_REACH; i <= NPR_AK_TENSOR_REACH; ++i) {
        tensor_x.xyz += npr_ak_tw[abs(i)] * tensor_at(ivec2(i, 0)).xyz;
    }
    for (int i = -NPR_AK_REACH; i <= NPR_AK_REACH; ++i) {
        tensor_x.w = max(tensor_x.w, tensor_at(ivec2(i, 0)).w);
    }
}

void anisotropic_kuwahara(in float radius, in float q, in float alpha, in float tensor_sigma, out vec4 color) {
    float paint = 0.0;
    for (int j = -NPR_AK_REACH; j <= NPR_AK_REACH; ++j) {
        paint = max(paint, tensor_x_at(ivec2(0, j)).w);
    }
    if (!(paint > 0.0)) {
        color = vec4(0.0);  // nothing but 0 within the ellipse's reach
        return;
    }
    vec4 t = vec4(0.0);
    for (int j = -NPR_AK_TENSOR_REACH; j <= NPR_AK_TENSOR_REACH; ++j) {
        t += npr_ak_tw[abs(j)] * tensor_x_at(ivec2(0, j));
    }
    float e = t.x, f = t.y, g = t.z;
    float total = e + g;
    bool some = total > NPR_AK_FLAT;  // else flat: a disk, unturned
    float anisotropy = some ? clamp(sqrt((e - g) * (e - g) + 4.0 * f * f) / total, 0.0, 1.0) : 0.0;
    float psi = (some ? 0.5 * atan(2.0 * f, e - g) : 0.0) + 0.5 * NPR_AK_PI;
    float cs = cos(psi), sn = sin(psi);
    vec2 scale = vec2(alpha / (alpha + anisotropy), (alpha + anisotropy) / alpha);
    float r = min(radius * u_size.y / NPR_REFERENCE_HEIGHT, NPR_AK_MAX_RADIUS);
    float sigma = max(0.5 * r, 1e-6);
    float floor_weight = r > 0.0 ? exp(-r * r / (2.0 * sigma * sigma)) : 0.0;

    vec4 c0 = npr_ak_fetch(ivec2(0));
    float w[NPR_KUWAHARA_SECTORS];
    vec4 m[NPR_KUWAHARA_SECTORS];  // Σ w·(c − c0)
    vec4 s[NPR_KUWAHARA_SECTORS];  // Σ w·(c − c0)²
    float centre = (r > 0.0 ? 1.0 - floor_weight : 1.0) / float(NPR_KUWAHARA_SECTORS);
    for (int i = 0; i < NPR_KUWAHARA_SECTORS; ++i) {
        w[i] = centre;
        m[i] = vec4(0.0);
        s[i] = vec4(0.0);
    }
    // Only the taps inside the ellipse |p|² = oᵀMo < r², M = Rot(ψ)·diag(sx², sy²)·Rot(−ψ), det M = 1:
    // rows |y| < r·sqrt(M11), and in row y the chord x_c ± h, x_c = −M12·y/M11,
    // h = sqrt(M11·r² − y²)/M11 (the twin walks the whole square; the taps left out weigh 0).
    float m11 = cs * cs * scale.x * scale.x + sn * sn * scale.y * scale.y;
    float m12 = cs * sn * (scale.x * scale.x - scale.y * scale.y);
    int ey = min(int(ceil(r * sqrt(m11))), NPR_AK_REACH);
    for (int y = -ey; y <= ey; ++y) {
        float centre_x = -m12 * float(y) / m11;
        float half_chord = sqrt(max(m11 * r * r - float(y * y), 0.0)) / m11;
        int x0 = max(int(ceil(centre_x - half_chord)), -NPR_AK_REACH);
        int x1 = min(int(floor(centre_x + half_chord)), NPR_AK_REACH);
        for (int x = x0; x <= x1; ++x) {
            if (x == 0 && y == 0) continue;
            vec2 o = vec2(x, y);
            vec2 p = vec2(cs * o.x + sn * o.y, -sn * o.x + cs * o.y) * scale;
            float rho2 = dot(p, p);
            if (rho2 >= r * r) continue;
            float weight = exp(-rho2 / (2.0 * sigma * sigma)) - floor_weight;
            // The lobes without an atan: with z = p/|p| = (cos θ, sin θ), cos 4θ = Re(z⁴), and
            // sector i's lobe cos²(2(θ − iπ/4)) = (1 + (−1)^i cos 4θ)/2 where z·(cos iπ/4, sin iπ/4)
            // > cos(π/4) (within π/4 of its centre), else 0.
            vec2 z = p * inversesqrt(rho2);
            float c2 = z.x * z.x - z.y * z.y, s2 = 2.0 * z.x * z.y;
            float c4 = c2 * c2 - s2 * s2;
            vec4 d = npr_ak_fetch(ivec2(x, y)) - c0;
            vec4 d2 = d * d;
            for (int i = 0; i < NPR_KUWAHARA_SECTORS; ++i) {
                float lobe = dot(z, npr_ak_centre[i]) > NPR_AK_HALF_WIDTH ? 0.5 + (i % 2 == 0 ? 0.5 : -0.5) * c4 : 0.0;
                float wi = weight * lobe;
                w[i] += wi;
                m[i] += wi * d;
                s[i] += wi * d2;
            }
        }
    }
    for (int i = 0; i < NPR_KUWAHARA_SECTORS; ++i) {
        m[i] /= w[i];
        s[i] /= w[i];
    }
    color = npr_kuwahara_sector_mix(m, s, c0, q);
}
