// Silhouette pass, fragment stage: line coverage of a capsule of radius `width` around the
// edge, box-filtered over the pixel: coverage = clamp(width + ½ − distance to the segment, 0, 1).
// With `reach` > 0 also the proximity 1 / (1 + distance) out to `reach` pixels (0 beyond), from
// which any width up to the reach gives the same coverage again: clamp(w + ½ − (1/p − 1), 0, 1).
// Both blended with MAX into R32F targets (the nearest edge wins the proximity).
#version 450 core

uniform float width;  // pixels
uniform float reach;  // pixels; 0: no proximity

flat in vec2 v_a;  // window pixels
flat in vec2 v_b;
flat in vec2 v_depth;  // window depths of a and b, biased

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
    float coverage = clamp(width + 0.5 - distance_to_edge, 0.0, 1.0);
    float near = distance_to_edge <= reach ? 1.0 / (1.0 + distance_to_edge) : 0.0;
    if (coverage <= 0.0 && near <= 0.0) discard;
    silhouette = vec4(coverage, 0.0, 0.0, 1.0);
    proximity = vec4(near, 0.0, 0.0, 1.0);
}
