// kuwahara: the generalised Kuwahara filter (Papari et al. 2007, Kyprianidis et al. 2009) on a
// premultiplied colour, 8 smooth sectors. CPU twin (cv2.filter2D, BORDER_REPLICATE = GL
// clamp-to-edge) and the formula: npr_post/nodes/kuwahara.py.
//   m_i = Σ_o K_i(o)·c(p + o)                         sector means, K_i normalised to sum 1
//   s_i² = Σ_o K_i(o)·(c(p + o) − c(p))² − (m_i − c(p))²   per channel: the twin's Σ K c² − m_i²,
//                                                     shifted by the centre so little cancels
//   σ_i = sqrt(max(Σ_rgba s_i², 0)),  α_i = ((1 + 255 σ_min) / (1 + 255 σ_i))^q
//   color = Σ α_i m_i / Σ α_i
// NPR_KUWAHARA_TAPS (specialize, from nodes/kuwahara.py glsl_taps) is the kernel: a list of
// NPR_KT(x, y) (fetch the tap at offset (x, y)) each followed by NPR_KS(i, w) (add it to sector i
// with weight w) for its non-zero weights only, so the unrolled sum skips what is zero and no
// fragment computes a weight.
#ifndef NPR_KUWAHARA_TAPS
#define NPR_KUWAHARA_TAPS NPR_KT(0, 0) NPR_KS(0, 1.0) NPR_KS(1, 1.0) NPR_KS(2, 1.0) NPR_KS(3, 1.0) \
    NPR_KS(4, 1.0) NPR_KS(5, 1.0) NPR_KS(6, 1.0) NPR_KS(7, 1.0)
#endif

#include "kuwahara_sectors.glsl"

vec4 npr_kuwahara_fetch(ivec2 offset) { return npr_kuwahara_clamped(color_at(offset)); }

void kuwahara(in float radius, in float q, out vec4 color) {
    vec4 c0 = npr_kuwahara_fetch(ivec2(0));
    vec4 m[NPR_KUWAHARA_SECTORS];   // Σ K_i·(c − c0)
    vec4 s[NPR_KUWAHARA_SECTORS];   // Σ K_i·(c − c0)²
    for (int i = 0; i < NPR_KUWAHARA_SECTORS; ++i) {
        m[i] = vec4(0.0);
        s[i] = vec4(0.0);
    }
    vec4 d, d2;
#define NPR_KT(x, y) d = npr_kuwahara_fetch(ivec2(x, y)) - c0; d2 = d * d;
#define NPR_KS(i, w) m[i] += (w) * d; s[i] += (w) * d2;
    NPR_KUWAHARA_TAPS
#undef NPR_KT
#undef NPR_KS
    color = npr_kuwahara_sector_mix(m, s, c0, q);
}
