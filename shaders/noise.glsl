// Seeded 3D gradient noise (Perlin's 2002 gradient set, quintic fade), range about [−1, 1].
// CPU twin: npr_post/nodes/noise.py. Integer hash: a lowbias32-style finaliser.
uint npr_hash(ivec3 p, uint seed) {
    uint h = (seed * 0x9E3779B9u) ^ (uint(p.x) * 0x85EBCA6Bu) ^ (uint(p.y) * 0xC2B2AE35u) ^ (uint(p.z) * 0x27D4EB2Fu);
    h ^= h >> 16;
    h *= 0x7FEB352Du;
    h ^= h >> 15;
    h *= 0x846CA68Bu;
    h ^= h >> 16;
    return h;
}

// Gradient g_h of corner hash h mod 12 (Perlin's 12 edges of the cube, the CPU twin's table):
// h < 4: (±1, ±1, 0), 4 ≤ h < 8: (±1, 0, ±1), h ≥ 8: (0, ±1, ±1); bit 0 negates the first
// non-zero component, bit 1 the second. g·f is then the sum of two signed components of f:
// exact products, so the same float as the table's dot product. Selects, not a table: llvmpipe
// reads a dynamically indexed constant array through memory (sketch's hatching pass 68 → 62 ms
// at 1080p, hand-timed; the same bytes).
float npr_corner(ivec3 cell, ivec3 corner, vec3 f, uint seed) {
    uint h = npr_hash(cell + corner, seed) % 12u;
    vec3 g = f - vec3(corner);
    float first = h < 8u ? g.x : g.y;
    float second = h < 4u ? g.y : g.z;
    return ((h & 1u) != 0u ? -first : first) + ((h & 2u) != 0u ? -second : second);
}

float npr_noise(vec3 p, uint seed) {
    p = clamp(p, -1.0e6, 1.0e6);
    vec3 i = floor(p);
    vec3 f = p - i;
    ivec3 c = ivec3(i);
    vec3 u = f * f * f * (f * (f * 6.0 - 15.0) + 10.0);
    float x00 = mix(npr_corner(c, ivec3(0, 0, 0), f, seed), npr_corner(c, ivec3(1, 0, 0), f, seed), u.x);
    float x10 = mix(npr_corner(c, ivec3(0, 1, 0), f, seed), npr_corner(c, ivec3(1, 1, 0), f, seed), u.x);
    float x01 = mix(npr_corner(c, ivec3(0, 0, 1), f, seed), npr_corner(c, ivec3(1, 0, 1), f, seed), u.x);
    float x11 = mix(npr_corner(c, ivec3(0, 1, 1), f, seed), npr_corner(c, ivec3(1, 1, 1), f, seed), u.x);
    return mix(mix(x00, x10, u.y), mix(x01, x11, u.y), u.z);
}

// 2D gradient noise, about [−1, 1]: the four axes and the four diagonals; `plane` picks one of
// many independent fields (the hash's third coordinate). CPU twin: noise.py gradient_noise_2d.
// Gradient of corner hash h mod 8, selected as npr_corner's: h < 4 the axes (±1, 0), (0, ±1)
// (bit 1 picks y, bit 0 negates), h ≥ 4 the diagonals (±√½, ±√½) (bit 0 negates x, bit 1 y);
// the same vector as the twin's table, so the same dot product (paper's pass 50 → 41 ms at
// 1080p, hand-timed; the same bytes).
float npr_corner_2d(ivec2 cell, ivec2 corner, vec2 f, int plane, uint seed) {
    ivec2 at = cell + corner;
    uint h = npr_hash(ivec3(at, plane), seed) % 8u;
    vec2 axis = vec2(h < 2u ? 1.0 : 0.0, h < 2u ? 0.0 : 1.0) * ((h & 1u) != 0u ? -1.0 : 1.0);
    vec2 diagonal = vec2((h & 1u) != 0u ? -0.70710678 : 0.70710678, (h & 2u) != 0u ? -0.70710678 : 0.70710678);
    return dot(h < 4u ? axis : diagonal, f - vec2(corner));
}

float npr_noise_2d(vec2 p, int plane, uint seed) {
    p = clamp(p, -1.0e6, 1.0e6);
    vec2 i = floor(p);
    vec2 f = p - i;
    ivec2 c = ivec2(i);
    vec2 u = f * f * f * (f * (f * 6.0 - 15.0) + 10.0);
    float bottom = mix(npr_corner_2d(c, ivec2(0, 0), f, plane, seed), npr_corner_2d(c, ivec2(1, 0), f, plane, seed), u.x);
    float top = mix(npr_corner_2d(c, ivec2(0, 1), f, plane, seed), npr_corner_2d(c, ivec2(1, 1), f, plane, seed), u.x);
    return 1.41421356 * mix(bottom, top, u.y);
}
