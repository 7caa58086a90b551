#version 450
// Figures of merit of the current estimate against a ground truth on the
// same lattice, as per-workgroup partial sums for this slot:
// (sum of (l - truth)^2, count in region, sum over region of (l - truth),
// sum over region of (l - truth)^2). In a homogeneous region the truth is
// constant, so the variance of l there is the variance of l - truth; the
// difference avoids the cancellation of E[l^2] - E[l]^2 in f32.
// Each invocation strides over z so that the partials have a fixed count.
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "sampling.glsl"

layout(set = 0, binding = BINDING_VOLUME, r32f) uniform readonly image3D volume;
layout(set = 0, binding = BINDING_TRUTH, r32f) uniform readonly image3D truth;
layout(set = 0, binding = BINDING_REGION, r32f) uniform readonly image3D region;
layout(std430, set = 0, binding = BINDING_METRICS) writeonly buffer Metrics {
    vec4 metric_partials[];
};

shared vec4 partial[WORKGROUP_INVOCATIONS];

void main() {
    uint lid = gl_LocalInvocationIndex;
    vec4 acc = vec4(0.0);
    ivec2 xy = ivec2(gl_GlobalInvocationID.xy);
    if (xy.x < int(g.nx) && xy.y < int(g.ny)) {
        for (int z = int(gl_LocalInvocationID.z); z < int(g.nz); z += int(WORKGROUP_Z)) {
            // A slab's own slices only (src/model/geometry.rs, SamplingConstants).
            if (!owned_slice(z)) continue;
            ivec3 t = ivec3(xy, z);
            // In the scaled units the estimate is held in (the data scale is a
            // power of two, so the division is exact): the squares stay in
            // f32's range for data of any size; the host scales the sums back.
            float d = imageLoad(volume, t).x - imageLoad(truth, t).x / pc.data_scale;
            acc.x += d * d;
            if (imageLoad(region, t).x > 0.0) {
                acc.y += 1.0;
                acc.z += d;
                acc.w += d * d;
            }
        }
    }
    partial[lid] = acc;
    barrier();
    for (uint w = WORKGROUP_INVOCATIONS / 2u; w > 0u; w >>= 1u) {
        if (lid < w) partial[lid] += partial[lid + w];
        barrier();
    }
    if (lid == 0u) {
        uint group = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;
        metric_partials[pc.slot * pc.partials_per_slot + group] = partial[0];
    }
}
