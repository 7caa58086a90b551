// Attenuation inside the pair (DESIGN section 12): the transmission of a
// lattice point to the detector in one view, T_k(j), which weighs its basis
// function in that view's rows, a_ij(mu) = a_ij T_k(j). The forward passes
// and the gathers read the same table (glsl/transmission.comp fills it
// once per attenuation map), so the pair stays an exact transpose. Without
// attenuation it is 1, and x * 1 is x to the bit.
#ifndef VKEM_TRANSMISSION_GLSL
#define VKEM_TRANSMISSION_GLSL

#include "sampling.glsl"

layout(std430, set = 0, binding = BINDING_TRANSMISSION) readonly buffer TransmissionTable {
    float transmission_table[];
};

// T of storage texel t at engine angle k (angle-major, then z, y, x).
// ATTENUATION is a specialisation constant: without it this is 1.
float transmission(ivec3 t, uint k) {
    if (ATTENUATION) {
        uint point = (uint(t.z) * g.ny + uint(t.y)) * g.nx + uint(t.x);
        return transmission_table[k * (g.nx * g.ny * g.nz) + point];
    }
    return 1.0;
}

#endif
