// Lattice storage and the nearest-neighbour (Voronoi cell) lookup
// (DESIGN section 2). Mirrors src/model/lattice.rs: same operations, same order.
// Exactly one of LATTICE_CC / LATTICE_BCC is defined by the variant table.
#ifndef VKEM_LATTICE_GLSL
#define VKEM_LATTICE_GLSL

#include "sampling.glsl"

#if defined(LATTICE_CC) == defined(LATTICE_BCC)
#error "define exactly one of LATTICE_CC and LATTICE_BCC"
#endif

#ifdef LATTICE_BCC
// The height's parts of the BCC nearest-neighbour decision at index height
// qz: the even and the odd level's storage slices and squared z distances.
// Every ray lies in a plane z = v, so a ray computes them once for all its
// samples (and a gather once per row).
struct BccHeight {
    float even_z2;
    float odd_z2;
    int even_slice;
    int odd_slice;
};

BccHeight bcc_height(float qz) {
    precise float ez = floor(qz + 0.5);
    precise float oz = floor(qz);
    precise float dez = qz - ez;
    precise float ddz = (qz - oz) - 0.5;
    precise float even_z2 = dez * dez;
    precise float odd_z2 = ddz * ddz;
    // Storage slices of the slab (its offset is even: parity is kept).
    int offset = int(g.slice_offset);
    return BccHeight(even_z2, odd_z2, 2 * int(ez) - offset, 2 * int(oz) + 1 - offset);
}

// The nearest BCC point of in-plane index coordinates qxy at height h:
// the closer of the nearest even point round(q) and odd point
// floor(q) + 1/2; an exact tie goes to the even sub-lattice. The squared
// distances are summed x, y, z, left to right, as on the CPU.
ivec3 nearest_bcc_at(vec2 qxy, BccHeight h) {
    precise vec2 e = floor(qxy + 0.5);
    precise vec2 o = floor(qxy);
    precise vec2 de = qxy - e;
    precise vec2 dd = (qxy - o) - 0.5;
    precise float d2e = de.x * de.x + de.y * de.y + h.even_z2;
    precise float d2o = dd.x * dd.x + dd.y * dd.y + h.odd_z2;
    return d2e <= d2o ? ivec3(ivec2(e), h.even_slice) : ivec3(ivec2(o), h.odd_slice);
}
#endif

// Whether storage texel t is stored.
bool texel_stored(ivec3 t) {
    return all(greaterThanEqual(t, ivec3(0))) && all(lessThan(t, ivec3(g.nx, g.ny, g.nz)));
}

// Nearest lattice point of index coordinates q, as a storage texel; false
// when that point is not stored.
bool nearest_texel(vec3 q, out ivec3 t) {
#ifdef LATTICE_CC
    precise vec3 r = floor(q + 0.5);
    t = ivec3(r) - ivec3(0, 0, int(g.slice_offset));
#else
    t = nearest_bcc_at(q.xy, bcc_height(q.z));
#endif
    return texel_stored(t);
}

// World position of a stored texel: conservative footprints, and the
// chord model's cell centres (chord::texel_position_f32 on the CPU).
vec3 texel_position(ivec3 t) {
    // The whole problem's slice (a slab's offset is even on BCC).
    int z = t.z + int(g.slice_offset);
#ifdef LATTICE_CC
    precise vec3 d = vec3(t.xy, z);
#else
    precise float odd = float(z & 1) * 0.5;
    precise vec3 d = vec3(float(t.x) + odd, float(t.y) + odd, float(z) * 0.5);
#endif
    precise vec3 x = vec3(g.origin_x, g.origin_y, g.origin_z) + g.spacing * d;
    return x;
}

#endif
