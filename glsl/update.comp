#version 450
// Multiplicative MLEM update l <- l * b / s; lattice points no ray sees
// (s <= 0) are held at 0 and counted (with ordered subsets, keep_unseen:
// points the subset does not see keep their value, and are counted). A negative quotient (only with a
// prefiltered pair, whose b and s can be negative) is set to 0 and counted.
// It keeps the slice occupancy and, for the zero-ray skip, the projection
// total of what it leaves.
#extension GL_GOOGLE_include_directive : require


#include "bindings.glsl"
#include "sampling.glsl"
#include "projection_total.glsl"

layout(set = 0, binding = BINDING_VOLUME, r32f) uniform image3D volume;
layout(set = 0, binding = BINDING_BACKPROJECTION, r32f) uniform readonly image3D backprojection;
layout(set = 0, binding = BINDING_SENSITIVITY, r32f) uniform readonly image3D sensitivity;
layout(std430, set = 0, binding = BINDING_COUNTERS) buffer Counters {
    uint counters[];
};
// The bounding rectangle of each slice's non-zero points, in
// occupancy.glsl's encoding (cleared before the update).
layout(std430, set = 0, binding = BINDING_SLICE_OCCUPANCY) buffer SliceOccupancy {
    uint bounds[];
};
// The same for this workgroup's part of each of its slices.
shared uint live[WORKGROUP_Z][4];

shared uint unseen;
shared uint negative;
shared uint zeros;

void main() {
    if (gl_LocalInvocationIndex == 0u) {
        unseen = 0u;
        negative = 0u;
        zeros = 0u;
    }
    if (gl_LocalInvocationIndex < WORKGROUP_Z) {
        for (int w = 0; w < 4; ++w) live[gl_LocalInvocationIndex][w] = 0u;
    }
    barrier();
    ivec3 t = ivec3(gl_GlobalInvocationID);
    // The projection of what it leaves: l s.
    float projected = 0.0;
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
        if (l == 0.0) {
            atomicAdd(zeros, 1u);
        } else {
            uint z = gl_LocalInvocationID.z;
            atomicMax(live[z][0], g.nx - uint(t.x));
            atomicMax(live[z][1], uint(t.x) + 1u);
            atomicMax(live[z][2], g.ny - uint(t.y));
            atomicMax(live[z][3], uint(t.y) + 1u);
        }
        imageStore(volume, t, vec4(l));
        projected = l * s;
    }
    // The zero-ray skip (MLEM): the next slot's correction, of the
    // estimate left here, takes its rays' projections from this total.
    if (pc.skip_zero_rays != 0u) store_projection_total(pc.slot + 1u, projected);
    barrier();
    uint slice = gl_WorkGroupID.z * WORKGROUP_Z + gl_LocalInvocationIndex;
    if (gl_LocalInvocationIndex < WORKGROUP_Z && slice < g.nz && live[gl_LocalInvocationIndex][1] != 0u) {
        for (uint w = 0u; w < 4u; ++w) {
            // Read first: most workgroups of a slice do not widen it.
            uint v = live[gl_LocalInvocationIndex][w];
            if (bounds[4u * slice + w] < v) atomicMax(bounds[4u * slice + w], v);
        }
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
