// What both Kuwahara nodes share (nodes/kuwahara.py clamped and sector_mix, the CPU side; the
// node declarations define NPR_KUWAHARA_SECTORS and NPR_KUWAHARA_COLOR_MAX). The sector blend:
// from each sector's mean m_i and mean square s_i of c − c0 (weights normalised to 1),
//   σ_i = sqrt(max(Σ_rgba (s_i − m_i²), 0)),  α_i = ((1 + 255 σ_min) / (1 + 255 σ_i))^q,
//   color = Σ α_i (m_i + c0) / Σ α_i
vec4 npr_kuwahara_sector_mix(in vec4 m[NPR_KUWAHARA_SECTORS], in vec4 s[NPR_KUWAHARA_SECTORS],
                             in vec4 c0, in float q) {
    float spread[NPR_KUWAHARA_SECTORS];
    float least = 1e38;
    for (int i = 0; i < NPR_KUWAHARA_SECTORS; ++i) {
        vec4 v = s[i] - m[i] * m[i];
        spread[i] = sqrt(max(v.r + v.g + v.b + v.a, 0.0));
        least = min(least, spread[i]);
    }
    vec4 total = vec4(0.0);
    float weight = 0.0;
    for (int i = 0; i < NPR_KUWAHARA_SECTORS; ++i) {
        float a = pow((1.0 + 255.0 * least) / (1.0 + 255.0 * spread[i]), q);
        total += a * (m[i] + c0);
        weight += a;
    }
    return total / weight;
}

// A colour tap, kept finite: colour in [0, COLOR_MAX] (squares cannot overflow), alpha in [0, 1].
vec4 npr_kuwahara_clamped(vec4 c) {
    c = npr_finite(c);
    return vec4(clamp(c.rgb, 0.0, NPR_KUWAHARA_COLOR_MAX), clamp(c.a, 0.0, 1.0));
}
