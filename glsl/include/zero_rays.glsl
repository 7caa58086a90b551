// Rays that measured 0 (DESIGN section 10): their correction is 0 whatever
// they project, so with pc.skip_zero_rays an MLEM forward pass leaves them
// at 0 instead of projecting them (the log-likelihood gets their sum from
// the slot's projection total, include/projection_total.glsl). With opposite pairs a first angle's projection
// is also its partner's, so it is skipped only when both measured 0.
// Needs the `measured` image declared.
#ifndef VKEM_ZERO_RAYS_GLSL
#define VKEM_ZERO_RAYS_GLSL

#include "bindings.glsl"

bool measured_zero(uint a, uint b, uint k) {
    if (pc.skip_zero_rays == 0u) return false;
    if (imageLoad(measured, ivec3(a, b, k)).x != 0.0) return false;
    // The partner sees pixel Nu - 1 - a (mirror_model.comp).
    return pc.partner_offset == 0u
        || imageLoad(measured, ivec3(g.nu - 1u - a, b, k + pc.partner_offset)).x == 0.0;
}

#endif
