// toon: cel shading in flat bands (CPU twin and the formula: npr_post/nodes/toon.py)
//   q = (floor(s) + ramp(fract(s))) / levels,  s = clamp(N·L, 0, 1)·levels
//   lit = ambient + (1 − ambient)·q,  color = lit·albedo + (1 − lit)·shadow_color (albedo: the input, else base_color)
//   ramp width = feather, or with antialias at least one pixel's worth of s (fwidthFine)
//   out: premultiplied (color·coverage, coverage)
//   a ramp (stops: position, r, g, b; padding at position 2, an empty ramp at −1) replaces the bands:
//   color = ramp(x)·albedo, linear between stops or (ramp_constant) each held until the next
//   (with antialias, blended over one pixel's worth of x at each stop)
#if NPR_TOON_RAMP
// `blur`: with antialias, a constant ramp's steps blend over one pixel's worth of x (fwidth).
vec3 npr_color_ramp(vec4 stops[8], float x, bool constant, float blur) {
    vec3 c = stops[0].yzw;
    if (constant) {
        for (int i = 1; i < 8; ++i) {  // each stop a step, over the last; padding lies past 1
            float e = stops[i].x;
            float t = blur > 0.0 ? smoothstep(e - 0.5 * blur, e + 0.5 * blur, x) : step(e, x);
            c = mix(c, stops[i].yzw, t);
        }
        return c;
    }
    for (int i = 1; i < 8; ++i) {
        vec4 previous = stops[i - 1];
        vec4 stop = stops[i];
        if (x >= stop.x) {
            c = stop.yzw;
        } else if (x >= previous.x) {
            float t = clamp((x - previous.x) / max(stop.x - previous.x, 1e-9), 0.0, 1.0);
            c = mix(previous.yzw, stop.yzw, t);
        }
    }
    return c;
}
#endif

void toon(in float ndotl, in float coverage, in vec3 albedo, in int levels, in vec3 base_color, in float ambient, in float feather,
          in vec3 shadow_color, in bool antialias, in vec4 ramp[8], in bool ramp_constant, out vec4 color) {
    float x = clamp(npr_finite(ndotl), 0.0, 1.0);
    float n = float(levels);
    float s = x * n;
    float f = s - floor(s);
    float pixel = min(fwidthFine(s) * NPR_DERIVATIVE_SCALE, 1.0);  // in uniform control flow
    float ramp_blur = antialias ? min(fwidthFine(x) * NPR_DERIVATIVE_SCALE, 1.0) : 0.0;
    float width = antialias ? max(feather, pixel) : feather;
    float blend = 0.0;  // the band edge's smoothstep (`ramp` in the CPU twin)
    if (width > 0.0) {
        float t = clamp((f - (1.0 - width)) / width, 0.0, 1.0);
        blend = t * t * (3.0 - 2.0 * t);
    }
    float q = (floor(s) + blend) / n;
    float lit = ambient + (1.0 - ambient) * q;
    vec3 surface = clamp(npr_finite(albedo), 0.0, 1e30);
    vec3 rgb = lit * surface + (1.0 - lit) * shadow_color;
#if NPR_TOON_RAMP
    if (ramp[0].x >= 0.0) {  // this step's ramp (another toon step in the pass may have none)
        rgb = npr_color_ramp(ramp, x, ramp_constant, ramp_blur) * surface;
    }
#endif
    color = npr_premultiply(rgb, coverage);
}
