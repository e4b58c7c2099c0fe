// toon: cel shading in flat bands (CPU twin and the formula: npr_post/nodes/toon.py)
//   q = (floor(s) + ramp(fract(s))) / levels,  s = clamp(N·L, 0, 1)·levels
//   lit = ambient + (1 − ambient)·q,  color = lit·albedo + (1 − lit)·shadow_color (albedo: the input, else base_color)
//   ramp width = feather, or with antialias at least one pixel's worth of s (fwidthFine)
//   out: premultiplied (color·coverage, coverage)
void toon(in float ndotl, in float coverage, in vec3 albedo, in int levels, in vec3 base_color, in float ambient, in float feather,
          in vec3 shadow_color, in bool antialias, out vec4 color) {
    float x = clamp(npr_finite(ndotl), 0.0, 1.0);
    float n = float(levels);
    float s = x * n;
    float f = s - floor(s);
    float pixel = min(fwidthFine(s), 1.0);  // in uniform control flow
    float width = antialias ? max(feather, pixel) : feather;
    float ramp = 0.0;
    if (width > 0.0) {
        float t = clamp((f - (1.0 - width)) / width, 0.0, 1.0);
        ramp = t * t * (3.0 - 2.0 * t);
    }
    float q = (floor(s) + ramp) / n;
    float lit = ambient + (1.0 - ambient) * q;
    color = npr_premultiply(lit * clamp(npr_finite(albedo), 0.0, 1e30) + (1.0 - lit) * shadow_color, coverage);
}
