// Albedo pass, fragment stage: SPEC §2's albedo.R/G/B, linear and never premultiplied.
//   albedo = factor · texture(u, 1 − v).rgb     with a texture (OBJ's and trimesh's v points up,
//   albedo = factor                             images are stored top row first)
// The texture is sRGB (GL decodes it to linear before filtering) and mip-mapped with trilinear,
// anisotropic filtering, so a minified texture does not alias. CPU twin: none (rasterisation).
#version 450 core

uniform sampler2D base_color_texture;
uniform bool textured;

in vec2 v_uv;
in vec3 v_albedo;

layout(location = 0) out vec4 albedo;

void main() {
    vec3 factor = v_albedo;
    if (textured) factor *= texture(base_color_texture, vec2(v_uv.x, 1.0 - v_uv.y)).rgb;
    albedo = vec4(factor, 1.0);
}
