// Partial sums of sum_j l_j s_j, the sum of every ray's projection for the
// matched pair (s = A^T 1): with the zero-ray skip the correction leaves
// out each ray's -p_i, because the rays that measured 0 were not
// projected, and the host subtracts the slot's total instead (DESIGN
// section 10). One partial per workgroup of a lattice pass, per slot.
#ifndef VKEM_PROJECTION_TOTAL_GLSL
#define VKEM_PROJECTION_TOTAL_GLSL

#include "bindings.glsl"
#include "workgroup_sum.glsl"

layout(std430, set = 0, binding = BINDING_PROJECTION_TOTALS) writeonly buffer ProjectionTotals {
    float projection_totals[];
};

// Adds every invocation's `value` of the workgroup into slot `slot`'s
// partial (all invocations call it, none returned early).
void store_projection_total(uint slot, float value) {
    uint group;
    float sum = workgroup_sum(value, group);
    if (gl_LocalInvocationIndex == 0u) projection_totals[slot * workgroup_count() + group] = sum;
}

#endif
