// The zero-point skip (DESIGN section 10): a lattice point whose value is
// 0 stays 0 under the multiplicative update whatever its back-projection,
// so a gather (never the sensitivity's) may leave it out. With the skip on
// (pc.skip_zero), a skipped point's back-projection is 0.
#ifndef VKEM_SKIP_GLSL
#define VKEM_SKIP_GLSL

#include "bindings.glsl"

#ifndef SENSITIVITY
layout(set = 0, binding = BINDING_VOLUME, r32f) uniform readonly image3D current_volume;

// The storage slices [x, y] among the `count` from k0 of column (x, y)
// that a gather must visit: from the first to the last one holding a
// non-zero value (x > y when none does), or all of them with the skip off.
ivec2 live_slices(ivec2 xy, int k0, int count) {
    if (pc.skip_zero == 0u) return ivec2(k0, k0 + count - 1);
    int lo = k0 + count;
    int hi = k0 - 1;
    for (int k = k0; k < k0 + count; ++k) {
        if (imageLoad(current_volume, ivec3(xy, k)).x != 0.0) {
            lo = min(lo, k);
            hi = k;
        }
    }
    return ivec2(lo, hi);
}

// True when the skip is on and the `count` storage slices from k0 of
// column (x, y) all hold 0.
bool zero_column(ivec2 xy, int k0, int count) {
    ivec2 live = live_slices(xy, k0, count);
    return live.x > live.y;
}
#endif

#endif
