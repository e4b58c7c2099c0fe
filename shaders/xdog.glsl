// xdog: ink wash from the extended difference of Gaussians (Winnemöller et al. 2012) of a colour's
// luminance. CPU twin (cv2.GaussianBlur, BORDER_REPLICATE = GL clamp-to-edge) and the formula:
// npr_post/nodes/xdog.py.
//   Y = Rec. 709 luminance of the premultiplied colour (= a·Y of the straight one), A its alpha
//   G_s = Gaussian of deviation s px, weights exp(−i²/2s²) over |i| ≤ R normalised to sum 1, per axis
//   pass 1 (xdog_blur_x): partial = (G_σ(Y), G_σ(A), G_kσ(Y), G_kσ(A)) along x
//   pass 2 (xdog): the same along y, then
//   T_s = G_s(Y) + 1 − G_s(A) (outline: over white paper), or G_s(Y) / G_s(A) (the surface alone)
//   D = (1 + τ)·T_σ − τ·T_kσ;  ink = D ≥ ε ? 0 : tanh(φ·(ε − D));  wash = ink
//   color = mix(paper_color, ink_color, ink), premultiplied by the coverage
// σ_px = sigma·H/480. From specialize: NPR_XDOG_REACH = R = min(ceil(3kσ_px), 32) and
// NPR_XDOG_WEIGHTS, the R + 1 normalised weights (w_σ, w_kσ) at offsets 0…R (nodes/xdog.py
// kernel()), so the loops have compile-time bounds and constant weights: they unroll, and no
// fragment evaluates an exp. `sigma` and `k` reach the passes only through them.
#ifndef NPR_XDOG_REACH
#define NPR_XDOG_REACH 0
#define NPR_XDOG_WEIGHTS vec2[](vec2(1.0))
#endif
const vec2 npr_xdog_w[NPR_XDOG_REACH + 1] = NPR_XDOG_WEIGHTS;

// (w_σ, w_σ, w_kσ, w_kσ) at offset i, for the (Y, A, Y, A) lanes.
vec4 npr_xdog_weight(int i) { return npr_xdog_w[abs(i)].xxyy; }

void xdog_blur_x(in float sigma, in float k, out vec4 partial) {
    partial = vec4(0.0);
    for (int i = -NPR_XDOG_REACH; i <= NPR_XDOG_REACH; ++i) {
        vec4 c = npr_finite(color_at(ivec2(i, 0)));
        float y = dot(clamp(c.rgb, 0.0, 1e30), NPR_XDOG_LUMA);
        float a = clamp(c.a, 0.0, 1.0);
        partial += npr_xdog_weight(i) * vec4(y, a, y, a);
    }
}

void xdog(in float coverage, in float sigma, in float k, in float tau, in float epsilon, in float phi,
          in bool outline, in vec3 ink_color, in vec3 paper_color, out vec4 color, out float wash) {
    vec4 b = vec4(0.0);
    for (int j = -NPR_XDOG_REACH; j <= NPR_XDOG_REACH; ++j) {
        b += npr_xdog_weight(j) * partial_at(ivec2(0, j));
    }
    vec2 tone;
    if (outline) {
        tone = b.xz + (1.0 - b.yw);
    } else {
        tone = vec2(b.y > NPR_XDOG_EMPTY ? b.x / b.y : 1.0, b.w > NPR_XDOG_EMPTY ? b.z / b.w : 1.0);
    }
    float d = (1.0 + tau) * tone.x - tau * tone.y;
    float ink = d >= epsilon ? 0.0 : tanh(min(phi * (epsilon - d), NPR_XDOG_TANH_CAP));
    wash = ink;
    color = npr_premultiply(mix(paper_color, ink_color, ink), coverage);
}
