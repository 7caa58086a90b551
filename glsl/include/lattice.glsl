// Lattice storage and the nearest-neighbour (Voronoi cell) lookup
// (DESIGN section 2). Mirrors src/model/lattice.rs: same operations, same order.
// Exactly one of LATTICE_CC / LATTICE_BCC is defined by the variant table.
#ifndef VKEM_LATTICE_GLSL
#define VKEM_LATTICE_GLSL

#include "sampling.glsl"

#if defined(LATTICE_CC) == defined(LATTICE_BCC)
#error "define exactly one of LATTICE_CC and LATTICE_BCC"
#endif

// Nearest lattice point of index coordinates q, as a storage texel; false
// when that point is not stored.
bool nearest_texel(vec3 q, out ivec3 t) {
#ifdef LATTICE_CC
    precise vec3 r = floor(q + 0.5);
    t = ivec3(r);
#else
    // Closer of the nearest even point round(q) and odd point floor(q) + 1/2;
    // an exact tie goes to the even sub-lattice.
    precise vec3 e = floor(q + 0.5);
    precise vec3 o = floor(q);
    precise vec3 de = q - e;
    precise vec3 dd = (q - o) - 0.5;
    precise float d2e = de.x * de.x + de.y * de.y + de.z * de.z;
    precise float d2o = dd.x * dd.x + dd.y * dd.y + dd.z * dd.z;
    if (d2e <= d2o) {
        t = ivec3(int(e.x), int(e.y), 2 * int(e.z));
    } else {
        t = ivec3(int(o.x), int(o.y), 2 * int(o.z) + 1);
    }
#endif
    return all(greaterThanEqual(t, ivec3(0))) && all(lessThan(t, ivec3(g.nx, g.ny, g.nz)));
}

// World position of a stored texel: conservative footprints, and the
// chord model's cell centres (chord::texel_position_f32 on the CPU).
vec3 texel_position(ivec3 t) {
#ifdef LATTICE_CC
    precise vec3 d = vec3(t);
#else
    precise float odd = float(t.z & 1) * 0.5;
    precise vec3 d = vec3(float(t.x) + odd, float(t.y) + odd, float(t.z) * 0.5);
#endif
    precise vec3 x = vec3(g.origin_x, g.origin_y, g.origin_z) + g.spacing * d;
    return x;
}

#endif
