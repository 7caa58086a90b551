// The sum of one value per invocation over a lattice pass's workgroup,
// into that workgroup's slot of a partial-sums buffer (the projection
// total, the prior's value). Two levels of 8 rather than a tree: two
// barriers instead of log2(invocations) (a barrier is what costs on a CPU
// driver; a lattice workgroup is 64). Every invocation must call it, none
// having returned early.
#ifndef VKEM_WORKGROUP_SUM_GLSL
#define VKEM_WORKGROUP_SUM_GLSL

#include "bindings.glsl"

shared float workgroup_partial[WORKGROUP_INVOCATIONS];

// The workgroup's sum, valid in invocation 0 only; also its index among
// the dispatch's workgroups in `group`.
float workgroup_sum(float value, out uint group) {
    uint lid = gl_LocalInvocationIndex;
    workgroup_partial[lid] = value;
    barrier();
    const uint rows = (WORKGROUP_INVOCATIONS + 7u) / 8u;
    if (lid < rows) {
        float row = 0.0;
        for (uint i = lid * 8u; i < min(lid * 8u + 8u, WORKGROUP_INVOCATIONS); ++i) row += workgroup_partial[i];
        workgroup_partial[lid * 8u] = row;
    }
    barrier();
    float sum = 0.0;
    if (lid == 0u) {
        for (uint r = 0u; r < rows; ++r) sum += workgroup_partial[r * 8u];
    }
    uvec3 n = gl_NumWorkGroups;
    uvec3 id = gl_WorkGroupID;
    group = id.x + n.x * (id.y + n.y * id.z);
    return sum;
}

// Workgroups in the dispatch.
uint workgroup_count() {
    uvec3 n = gl_NumWorkGroups;
    return n.x * n.y * n.z;
}

#endif
