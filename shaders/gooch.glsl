// gooch: warm/cool shading + Phong highlight (CPU twin and the formula: npr_post/nodes/gooch.py)
//   color = t·k_warm + (1 − t)·k_cool, t = (1 + N·L)/2;  + specular·max(R·V, 0)^shininess, R = 2(N·L)N − L
//   out: premultiplied (color·coverage, coverage)
void gooch(in vec3 normal, in float ndotl, in vec3 view, in float coverage, in vec3 albedo, in float b, in float y, in float alpha,
           in float beta, in vec3 diffuse_color, in float specular, in float shininess, out vec4 color) {
    float x = clamp(npr_finite(ndotl), -1.0, 1.0);
    vec3 k_d = clamp(npr_finite(albedo), 0.0, 1e30);  // the albedo input, else diffuse_color
    vec3 k_cool = vec3(0.0, 0.0, b) + alpha * k_d;
    vec3 k_warm = vec3(y, y, 0.0) + beta * k_d;
    float t = (1.0 + x) * 0.5;
    vec3 rgb = t * k_warm + (1.0 - t) * k_cool;
    vec3 n = clamp(npr_finite(normal), -1.0, 1.0);  // unit normals lie in [-1, 1]; tames Inf
    float len = length(n);
    if (specular > 0.0 && x > 0.0 && len > 0.0) {
        n /= len;
        vec3 r = 2.0 * x * n - u_light;
        rgb += specular * pow(max(dot(r, clamp(npr_finite(view), -1.0, 1.0)), 0.0), shininess);
    }
    color = npr_premultiply(rgb, coverage);
}
