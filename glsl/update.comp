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
// What each invocation's point came to (the bits below), then, per layer
// of the workgroup, that layer's counts and rectangle: scanned by one
// invocation per layer after a barrier instead of shared atomics per point
// (which a CPU driver serialises).
#define POINT_LIVE 1u
#define POINT_ZERO 2u
#define POINT_UNSEEN 4u
#define POINT_NEGATIVE 8u
shared uint point_state[WORKGROUP_INVOCATIONS];
// Per layer: unseen, negative, zero counts.
shared uint layer_counts[WORKGROUP_Z][3];

void main() {
    uint lid = gl_LocalInvocationIndex;
    ivec3 t = ivec3(gl_GlobalInvocationID);
    uint state = 0u;
    // The projection of what it leaves: l s.
    float projected = 0.0;
    if (all(lessThan(t, ivec3(g.nx, g.ny, g.nz)))) {
        float s = imageLoad(sensitivity, t).x;
        // A point this subset does not see keeps its value (OSEM); one no
        // ray sees is held at 0 (MLEM, and the start of OSEM).
        float l = pc.keep_unseen != 0u ? imageLoad(volume, t).x : 0.0;
        if (s > 0.0) {
            // A point at 0 stays 0 (its b, 0 under the zero-point skip, is
            // not needed).
            float l0 = imageLoad(volume, t).x;
            l = l0 == 0.0 ? 0.0 : l0 * imageLoad(backprojection, t).x / s;
            if (l < 0.0) {
                l = 0.0;
                state |= POINT_NEGATIVE;
            }
        } else {
            state |= POINT_UNSEEN;
        }
        state |= l == 0.0 ? POINT_ZERO : POINT_LIVE;
        imageStore(volume, t, vec4(l));
        projected = l * s;
    }
    point_state[lid] = state;
    // The zero-ray skip (MLEM): the next slot's correction, of the
    // estimate left here, takes its rays' projections from this total.
    if (pc.skip_zero_rays != 0u) store_projection_total(pc.slot + 1u, projected);
    barrier();
    const uint layer = WORKGROUP_X * WORKGROUP_Y;
    uint slice = gl_WorkGroupID.z * WORKGROUP_Z + lid;
    if (lid < WORKGROUP_Z) {
        uint counts[3] = uint[3](0u, 0u, 0u);
        // nx - x_min, x_max + 1, ny - y_min, y_max + 1 (occupancy.glsl).
        uvec4 box = uvec4(0u);
        for (uint i = 0u; i < layer; ++i) {
            uint st = point_state[lid * layer + i];
            counts[0] += (st & POINT_UNSEEN) != 0u ? 1u : 0u;
            counts[1] += (st & POINT_NEGATIVE) != 0u ? 1u : 0u;
            counts[2] += (st & POINT_ZERO) != 0u ? 1u : 0u;
            if ((st & POINT_LIVE) != 0u) {
                uint x = gl_WorkGroupID.x * WORKGROUP_X + i % WORKGROUP_X;
                uint y = gl_WorkGroupID.y * WORKGROUP_Y + i / WORKGROUP_X;
                box = max(box, uvec4(g.nx - x, x + 1u, g.ny - y, y + 1u));
            }
        }
        for (int c = 0; c < 3; ++c) layer_counts[lid][c] = counts[c];
        if (slice < g.nz && box.y != 0u) {
            for (uint w = 0u; w < 4u; ++w) {
                // Read first: most workgroups of a slice do not widen it.
                if (bounds[4u * slice + w] < box[w]) atomicMax(bounds[4u * slice + w], box[w]);
            }
        }
    }
    barrier();
    if (lid == 0u) {
        uint counts[3] = uint[3](0u, 0u, 0u);
        for (uint z = 0u; z < WORKGROUP_Z; ++z) {
            for (int c = 0; c < 3; ++c) counts[c] += layer_counts[z][c];
        }
        uint base = pc.slot * COUNTERS_PER_SLOT;
        if (counts[0] > 0u) atomicAdd(counters[base + COUNTER_UNSEEN_POINTS], counts[0]);
        if (counts[1] > 0u) atomicAdd(counters[base + COUNTER_NEGATIVE_UPDATES], counts[1]);
        if (counts[2] > 0u) atomicAdd(counters[base + COUNTER_ZERO_POINTS], counts[2]);
    }
}
