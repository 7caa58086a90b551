// Which storage slices hold a non-zero point (the update marks them,
// the host for an uploaded volume): a forward ray whose samples or chords
// can only fall in empty slices projects to 0, exactly, so the forward
// passes skip it when pc.skip_zero is set (DESIGN section 10).
#ifndef VKEM_OCCUPANCY_GLSL
#define VKEM_OCCUPANCY_GLSL

#include "bindings.glsl"

layout(std430, set = 0, binding = BINDING_SLICE_OCCUPANCY) readonly buffer SliceOccupancy {
    uint occupied[];
};

// True when the skip is on and the storage slices [lo, hi] (clamped to the
// lattice) hold only zeros.
bool empty_slices(int lo, int hi) {
    if (pc.skip_zero == 0u) return false;
    for (int k = max(lo, 0); k <= min(hi, int(g.nz) - 1); ++k) {
        if (occupied[k] != 0u) return false;
    }
    return true;
}

// True when the skip is on and every slice a nearest-neighbour sub-ray at
// height v can meet is empty: on CC the slice its height rounds to, on BCC
// those within a/2 of it (storage slices a/2 apart), each grown by one
// slice against rounding.
bool ray_slices_empty(float v) {
    float q = (v - g.origin_z) * g.inv_spacing;
#ifdef LATTICE_CC
    int k = int(floor(q + 0.5));
    return empty_slices(k - 1, k + 1);
#else
    return empty_slices(int(floor(2.0 * q - 2.0)), int(ceil(2.0 * q + 2.0)));
#endif
}

#endif
