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

const vec3 NPR_GRADIENTS[12] = vec3[12](
    vec3(1, 1, 0), vec3(-1, 1, 0), vec3(1, -1, 0), vec3(-1, -1, 0),
    vec3(1, 0, 1), vec3(-1, 0, 1), vec3(1, 0, -1), vec3(-1, 0, -1),
    vec3(0, 1, 1), vec3(0, -1, 1), vec3(0, 1, -1), vec3(0, -1, -1));

float npr_corner(ivec3 cell, ivec3 corner, vec3 f, uint seed) {
    return dot(NPR_GRADIENTS[npr_hash(cell + corner, seed) % 12u], f - vec3(corner));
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
