#version 450
// The sum of every ray's projection, sum_i p_i = sum_j l_j s_j (s = A^T 1,
// the matched pair's sensitivity), as minus partial sums of the slot's
// log-likelihood: with the zero-ray skip the correction leaves out each
// ray's -p_i, because the rays that measured 0 were not projected
// (DESIGN section 10). A fixed grid strides over the lattice; its
// partials are the second half of the slot's (the correction's the first).
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "sampling.glsl"

layout(set = 0, binding = BINDING_VOLUME, r32f) uniform readonly image3D volume;
layout(set = 0, binding = BINDING_SENSITIVITY, r32f) uniform readonly image3D sensitivity;
layout(std430, set = 0, binding = BINDING_LOG_LIKELIHOOD) writeonly buffer LogLikelihood {
    float loglik_partials[];
};

shared float partial[WORKGROUP_INVOCATIONS];

void main() {
    uint lid = gl_LocalInvocationID.x;
    float total = 0.0;
    uint stride = gl_NumWorkGroups.x * WORKGROUP_X;
    uint plane = g.nx * g.ny;
    uint n = plane * g.nz;
    for (uint i = gl_GlobalInvocationID.x; i < n; i += stride) {
        ivec3 t = ivec3(i % g.nx, (i / g.nx) % g.ny, i / plane);
        total += imageLoad(volume, t).x * imageLoad(sensitivity, t).x;
    }
    partial[lid] = total;
    barrier();
    for (uint w = WORKGROUP_INVOCATIONS / 2u; w > 0u; w >>= 1u) {
        if (lid < w) partial[lid] += partial[lid + w];
        barrier();
    }
    if (lid == 0u) {
        uint half_slot = pc.partials_per_slot / 2u;
        loglik_partials[pc.slot * pc.partials_per_slot + half_slot + gl_WorkGroupID.x] = -partial[0];
    }
}
