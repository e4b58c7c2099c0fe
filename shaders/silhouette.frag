// Silhouette pass, fragment stage: line coverage of a capsule of radius `width` around the
// edge, box-filtered over the pixel: coverage = clamp(width + ½ − distance to the segment, 0, 1).
// Blended with MAX into an R32F target.
#version 450 core

uniform float width;  // pixels

flat in vec2 v_a;  // window pixels
flat in vec2 v_b;

out vec4 silhouette;

void main() {
    vec2 p = gl_FragCoord.xy, ab = v_b - v_a;
    float t = clamp(dot(p - v_a, ab) / max(dot(ab, ab), 1e-12), 0.0, 1.0);
    float coverage = clamp(width + 0.5 - length(p - (v_a + t * ab)), 0.0, 1.0);
    if (coverage <= 0.0) discard;
    silhouette = vec4(coverage, 0.0, 0.0, 1.0);
}
