// Silhouette pass, fragment stage: line coverage of a capsule of radius `width` around the
// edge, box-filtered over the pixel: coverage = clamp(width + ½ − distance to the segment, 0, 1).
// With `reach` > 0 also the proximity 1 / (1 + distance) out to `reach` pixels (0 beyond), from
// which any width up to the reach gives the same coverage again: clamp(w + ½ − (1/p − 1), 0, 1).
// Both blended with MAX into R32F targets (the nearest edge wins the proximity). Drawn only
// where the surface behind lies at least min_gap farther than the edge: relative to the edge's
// depth under perspective, a share of the clip planes' depth range under orthographic (where the
// eye's distance changes nothing in the picture, and planar depths may even be negative).
// Width by depth (sobel_edges' near_depth, far_depth, far_width): the width at the edge's
// nearest point is width · mix(1, far_width, clamp((z − near)/(far − near), 0, 1)), z its planar
// depth (1/z is affine along a projected segment under perspective, z under orthographic).
#version 450 core

uniform float width;  // pixels
uniform float reach;  // pixels; 0: no proximity
uniform vec3 by_depth;  // (near_depth, far_depth, far_width); far ≤ near: off
uniform bool perspective;
uniform sampler2D surface;  // the G-buffer's normal_depth target: .w is the planar depth there
uniform vec2 min_gap;  // (relative, absolute): (MIN_GAP, 0) perspective, (0, MIN_GAP·(far − near)) orthographic

flat in vec2 v_a;  // window pixels
flat in vec2 v_b;
flat in vec2 v_depth;  // window depths of a and b, biased
flat in vec2 v_planar;  // planar depths of a and b

layout(location = 0) out vec4 silhouette;
layout(location = 1) out vec4 proximity;

void main() {
    vec2 p = gl_FragCoord.xy, ab = v_b - v_a;
    float t = clamp(dot(p - v_a, ab) / max(dot(ab, ab), 1e-12), 0.0, 1.0);
    float distance_to_edge = length(p - (v_a + t * ab));
    // The depth of the edge's nearest point (window depth is affine along a projected segment),
    // not the quad's own: the quad reaches past the edge's ends, so its interpolated depth would
    // depend on how far it reaches, and a wider line would be occluded differently.
    gl_FragDepth = mix(v_depth.x, v_depth.y, t);
    float z = perspective ? 1.0 / mix(1.0 / v_planar.x, 1.0 / v_planar.y, t) : mix(v_planar.x, v_planar.y, t);
    float w = width;
    if (by_depth.y > by_depth.x) {
        w *= mix(1.0, by_depth.z, clamp((z - by_depth.x) / (by_depth.y - by_depth.x), 0.0, 1.0));
    }
    // Only over what lies at least min_gap behind the edge (the far surface of a contour, the
    // background at 1e10): not over the edge's own nearly edge-on faces (teeth, doubled lines).
    float behind = texelFetch(surface, ivec2(gl_FragCoord.xy), 0).w;
    if (behind < z + min_gap.x * z + min_gap.y) discard;
    float coverage = clamp(w + 0.5 - distance_to_edge, 0.0, 1.0);
    float near = distance_to_edge <= reach ? 1.0 / (1.0 + distance_to_edge) : 0.0;
    if (coverage <= 0.0 && near <= 0.0) discard;
    silhouette = vec4(coverage, 0.0, 0.0, 1.0);
    proximity = vec4(near, 0.0, 0.0, 1.0);
}
