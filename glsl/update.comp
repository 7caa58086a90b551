#version 450
// Multiplicative MLEM update l <- l * b / s; lattice points no ray sees
// (s <= 0) are held at 0 and counted (with ordered subsets, keep_unseen:
// points the subset does not see keep their value, and are counted). A negative quotient (only with a
// prefiltered pair, whose b and s can be negative) is set to 0 and counted.
#extension GL_GOOGLE_include_directive : require


#include "bindings.glsl"
#include "sampling.glsl"

layout(set = 0, binding = BINDING_VOLUME, r32f) uniform image3D volume;
layout(set = 0, binding = BINDING_BACKPROJECTION, r32f) uniform readonly image3D backprojection;
layout(set = 0, binding = BINDING_SENSITIVITY, r32f) uniform readonly image3D sensitivity;
layout(std430, set = 0, binding = BINDING_COUNTERS) buffer Counters {
    uint counters[];
};
layout(std430, set = 0, binding = BINDING_SLICE_OCCUPANCY) buffer SliceOccupancy {
    uint occupied[];
};
// Which of this workgroup's slices keep a non-zero point.
shared uint live[WORKGROUP_Z];

shared uint unseen;
shared uint negative;
shared uint zeros;

void main() {
    if (gl_LocalInvocationIndex == 0u) {
        unseen = 0u;
        negative = 0u;
        zeros = 0u;
    }
    if (gl_LocalInvocationIndex < WORKGROUP_Z) live[gl_LocalInvocationIndex] = 0u;
    barrier();
    ivec3 t = ivec3(gl_GlobalInvocationID);
    if (all(lessThan(t, ivec3(g.nx, g.ny, g.nz)))) {
        float s = imageLoad(sensitivity, t).x;
        // A point this subset does not see keeps its value (OSEM); one no
        // ray sees is held at 0 (MLEM, and the start of OSEM).
        float l = pc.keep_unseen != 0u ? imageLoad(volume, t).x : 0.0;
        if (s > 0.0) {
            l = imageLoad(volume, t).x * imageLoad(backprojection, t).x / s;
            if (l < 0.0) {
                l = 0.0;
                atomicAdd(negative, 1u);
            }
        } else {
            atomicAdd(unseen, 1u);
        }
        if (l == 0.0) atomicAdd(zeros, 1u); else live[gl_LocalInvocationID.z] = 1u;
        imageStore(volume, t, vec4(l));
    }
    barrier();
    uint slice = gl_WorkGroupID.z * WORKGROUP_Z + gl_LocalInvocationIndex;
    if (gl_LocalInvocationIndex < WORKGROUP_Z && slice < g.nz && live[gl_LocalInvocationIndex] != 0u) {
        atomicOr(occupied[slice], 1u);
    }
    if (gl_LocalInvocationIndex == 0u && unseen > 0u) {
        atomicAdd(counters[pc.slot * COUNTERS_PER_SLOT + COUNTER_UNSEEN_POINTS], unseen);
    }
    if (gl_LocalInvocationIndex == 0u && zeros > 0u) {
        atomicAdd(counters[pc.slot * COUNTERS_PER_SLOT + COUNTER_ZERO_POINTS], zeros);
    }
    if (gl_LocalInvocationIndex == 0u && negative > 0u) {
        atomicAdd(counters[pc.slot * COUNTERS_PER_SLOT + COUNTER_NEGATIVE_UPDATES], negative);
    }
}
