// Partial sums of sum_j l_j s_j, the sum of every ray's projection for the
// matched pair (s = A^T 1): with the zero-ray skip the correction leaves
// out each ray's -p_i, because the rays that measured 0 were not
// projected, and the host subtracts the slot's total instead (DESIGN
// section 10). One partial per workgroup of a lattice pass, per slot.
#ifndef VKEM_PROJECTION_TOTAL_GLSL
#define VKEM_PROJECTION_TOTAL_GLSL

#include "bindings.glsl"

layout(std430, set = 0, binding = BINDING_PROJECTION_TOTALS) writeonly buffer ProjectionTotals {
    float projection_totals[];
};

shared float total_partial[WORKGROUP_INVOCATIONS];

// Adds every invocation's `value` of the workgroup into slot `slot`'s
// partial (all invocations call it, none returned early). Two levels of 8
// rather than a tree: two barriers instead of log2(invocations) (a
// barrier is what costs on a CPU driver; a lattice workgroup is 64).
void store_projection_total(uint slot, float value) {
    uint lid = gl_LocalInvocationIndex;
    total_partial[lid] = value;
    barrier();
    const uint rows = (WORKGROUP_INVOCATIONS + 7u) / 8u;
    if (lid < rows) {
        float row = 0.0;
        for (uint i = lid * 8u; i < min(lid * 8u + 8u, WORKGROUP_INVOCATIONS); ++i) row += total_partial[i];
        total_partial[lid * 8u] = row;
    }
    barrier();
    if (lid == 0u) {
        float sum = 0.0;
        for (uint r = 0u; r < rows; ++r) sum += total_partial[r * 8u];
        uvec3 n = gl_NumWorkGroups;
        uvec3 id = gl_WorkGroupID;
        uint group = id.x + n.x * (id.y + n.y * id.z);
        projection_totals[slot * n.x * n.y * n.z + group] = sum;
    }
}

#endif
