// Helpers every generated node shader includes. Frame uniforms (npr_post/gbuffer.py Frame):
//   u_light      camera-space unit vector toward the light
//   u_object_light the same light in world (rest-position) space
//   u_ndc_to_ray (1/P00, 1/P11, P02, P12): camera ray through NDC (x, y) = ((x+P02)/P00, (y+P12)/P11, −1);
//                (0, 0, 0, 0) for an orthographic camera: every ray is the axis (0, 0, −1)
//   u_size       image size in pixels
uniform vec3 u_light;
uniform vec3 u_object_light;
uniform vec4 u_ndc_to_ray;
uniform vec2 u_size;

// What fwidth measures, as a share of its own: 1/N in a pass that evaluates N×N samples per
// pixel and averages them (the executor's in-shader resolve, --samples N), where neighbouring
// fragments lie N samples apart; the nodes multiply their fwidthFine by it.
#ifndef NPR_DERIVATIVE_SCALE
#define NPR_DERIVATIVE_SCALE 1.0
#endif

// Texture uv (row 0 = top) → unit vector toward the camera: −normalize(ray), or (0, 0, 1)
// everywhere for parallel (orthographic) rays. CPU twin: gbuffer.view_vectors.
vec3 npr_view_vector(vec2 uv) {
    if (u_ndc_to_ray.xy == vec2(0.0)) return vec3(0.0, 0.0, 1.0);
    vec2 ndc = vec2(uv.x * 2.0 - 1.0, 1.0 - uv.y * 2.0);
    vec3 ray = vec3((ndc + u_ndc_to_ray.zw) * u_ndc_to_ray.xy, -1.0);
    return -normalize(ray);
}

// NaN → 0 (Inf is left for clamp to settle). CPU twin: nodes/_math.py finite().
float npr_finite(float x) { return isnan(x) ? 0.0 : x; }
vec2 npr_finite(vec2 v) { return vec2(npr_finite(v.x), npr_finite(v.y)); }
vec3 npr_finite(vec3 v) { return vec3(npr_finite(v.x), npr_finite(v.y), npr_finite(v.z)); }
vec4 npr_finite(vec4 v) { return vec4(npr_finite(v.xyz), npr_finite(v.w)); }

// Colour sockets carry premultiplied RGBA: a shading node's colour times the pixel's coverage.
// CPU twin: nodes/_math.py premultiply(). Colour is kept finite first (Inf·0 would be NaN).
vec4 npr_premultiply(vec3 rgb, float coverage) {
    float a = clamp(npr_finite(coverage), 0.0, 1.0);
    return vec4(clamp(npr_finite(rgb), -1e30, 1e30) * a, a);
}

// Premultiplied linear RGBA → what an 8-bit PNG stores: straight alpha (colour divided by
// alpha; 0 where alpha is 0), IEC 61966-2-1 sRGB, 12.92·x up to 0.0031308, else
// 1.055·x^(1/2.4) − 0.055, on colour clamped to [0, 1] (NaN → 0); alpha stays linear. The
// RGBA8 target quantises to round(255·x). CPU twin: npr_post/io/images.py encode_srgb8.
vec4 npr_encode_srgb8(vec4 premultiplied) {
    float a = clamp(npr_finite(premultiplied.a), 0.0, 1.0);
    vec3 c = a > 0.0 ? clamp(npr_finite(premultiplied.rgb) / a, 0.0, 1.0) : vec3(0.0);
    vec3 curve = 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055;
    return vec4(mix(curve, 12.92 * c, vec3(lessThanEqual(c, vec3(0.0031308)))), a);
}
