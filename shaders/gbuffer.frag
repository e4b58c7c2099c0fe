// G-buffer pass, fragment stage: writes every SPEC §2 role in three RGBA32F targets.
//   normal_depth     = (N.x, N.y, N.z, Z)   Z = −z_camera (planar depth)
//   pref_coverage    = (Pref.x, Pref.y, Pref.z, A = 1)
//   uv_ndotl_id      = (U, V, N·L, id)
//   centre           = 1 (the area pass's flag: this texel's centre is covered; R8)
// N faces the camera: back faces (open meshes) flip it, and interpolated normals
// that still point away at a smooth rim are bent onto the plane ⟂ to the view
// vector V, n ← normalize(n − (n·V) V), so shading stays continuous there.
// Background texels are written by gbuffer_background.frag, not by a clear.
#version 450 core

uniform vec3 light;  // camera space, unit, toward the light
uniform bool orthographic;  // parallel rays: the view vector is the camera axis everywhere

in vec3 v_position;
in vec3 v_normal;
in vec3 v_rest;
in vec2 v_uv;
flat in float v_id;

layout(location = 0) out vec4 normal_depth;
layout(location = 1) out vec4 pref_coverage;
layout(location = 2) out vec4 uv_ndotl_id;
layout(location = 3) out float centre;  // the area pass's flags (a target only with --samples > 1)

void main() {
    vec3 view = orthographic ? vec3(0.0, 0.0, 1.0) : normalize(-v_position);
    vec3 n = v_normal;
    float len = length(n);
    if (!(len > 1e-20)) {
        // Vertex normals are unit (npr_post/mesh.py), so only opposing ones cancel here.
        n = view;
    } else {
        n /= len;
        if (!gl_FrontFacing) n = -n;
    }
    float nv = dot(n, view);
    if (nv < 0.0) {
        vec3 bent = n - nv * view;
        float bent_len = length(bent);
        n = bent_len > 1e-6 ? bent / bent_len : view;
    }
    normal_depth = vec4(n, -v_position.z);
    pref_coverage = vec4(v_rest, 1.0);
    uv_ndotl_id = vec4(v_uv, dot(n, light), v_id);
    centre = 1.0;
}
