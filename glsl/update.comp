#version 450
// Multiplicative MLEM update l <- l * b / s; lattice points no ray sees
// (s <= 0) are held at 0 and counted (with ordered subsets, keep_unseen:
// points the subset does not see keep their value, and are counted). A negative quotient (only with a
// prefiltered pair, whose b and s can be negative) is set to 0 and counted.
// It keeps the slice occupancy and, for the zero-ray skip, the projection
// total of what it leaves. The counts and rectangles are reduced per
// subgroup, with no barrier: lavapipe runs a shader with a workgroup
// barrier as coroutines, which had made the update 2.5 times slower
// (docs/choices.md).
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_ballot : require

#include "bindings.glsl"
#include "sampling.glsl"
#include "projection_total.glsl"

layout(set = 0, binding = BINDING_VOLUME, r32f) uniform image3D volume;
layout(set = 0, binding = BINDING_BACKPROJECTION, r32f) uniform readonly image3D backprojection;
layout(set = 0, binding = BINDING_SENSITIVITY, r32f) uniform readonly image3D sensitivity;
// MAP by one-step-late (PRIOR, a specialisation constant): the prior's
// gradient at the estimate this sub-iteration started from (glsl/prior.comp).
layout(set = 0, binding = BINDING_PRIOR_GRADIENT, r32f) uniform readonly image3D prior_gradient;
layout(std430, set = 0, binding = BINDING_COUNTERS) buffer Counters {
    uint counters[];
};
// The bounding rectangle of each slice's non-zero points, in
// occupancy.glsl's encoding (cleared before the update).
layout(std430, set = 0, binding = BINDING_SLICE_OCCUPANCY) buffer SliceOccupancy {
    uint bounds[];
};
// Whether it sums the projection total (MLEM with the zero-ray skip; the
// push constant skip_zero_rays says the same): a specialisation constant,
// because the total's workgroup barriers, present in a pipeline at all, make
// lavapipe run the whole update as coroutines (three times its time).
layout(constant_id = 11) const bool PROJECTION_TOTAL = false;

// What each invocation's point came to.
#define POINT_LIVE 1u
#define POINT_ZERO 2u
#define POINT_UNSEEN 4u
#define POINT_NEGATIVE 8u
#define POINT_GUARDED 16u
// The most a BSREM step may raise a point, in units of its value
// (src/reference.rs, BSREM_STEP_CAP).
#define BSREM_STEP_CAP 10.0

void main() {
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
            // One step late: s + beta grad R(l0) (s + 0 is s to the bit at
            // beta = 0); where that is not positive the point keeps l0.
            float penalty = PRIOR != 0u ? PRIOR_BETA * imageLoad(prior_gradient, t).x : 0.0;
            if (BSREM) {
                // BSREM: l + alpha (l / s) grad(L - beta R), with grad L =
                // b - s; its clamp at 0 follows. A point the subset barely
                // sees (s near 0) would take the prior's pull times 1 / s:
                // a step is capped at BSREM_STEP_CAP times l (counted).
                float b = imageLoad(backprojection, t).x;
                float step = pc.relaxation * (l0 / s) * ((b - s) - penalty);
                if (step > BSREM_STEP_CAP * l0) {
                    step = BSREM_STEP_CAP * l0;
                    state |= POINT_GUARDED;
                }
                l = l0 == 0.0 ? 0.0 : l0 + step;
            } else {
                float den = s + penalty;
                if (den > 0.0) {
                    l = l0 == 0.0 ? 0.0 : l0 * imageLoad(backprojection, t).x / den;
                } else {
                    l = l0;
                    state |= POINT_GUARDED;
                }
            }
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
        // A slab's other slices (its halo) count in no sum; their live
        // state still marks the occupancy, which only the slab reads.
        if (!owned_slice(t.z)) {
            projected = 0.0;
            state &= POINT_LIVE;
        }
    }
    // The zero-ray skip (MLEM): the next slot's correction, of the
    // estimate left here, takes its rays' projections from this total.
    if (PROJECTION_TOTAL) store_projection_total(pc.slot + 1u, projected);
    // Every invocation gets here (none returned), so the subgroup is whole.
    uint unseen = subgroupBallotBitCount(subgroupBallot((state & POINT_UNSEEN) != 0u));
    uint negative = subgroupBallotBitCount(subgroupBallot((state & POINT_NEGATIVE) != 0u));
    uint zero = subgroupBallotBitCount(subgroupBallot((state & POINT_ZERO) != 0u));
    uint guarded = subgroupBallotBitCount(subgroupBallot((state & POINT_GUARDED) != 0u));
    if (subgroupElect()) {
        uint base = pc.slot * COUNTERS_PER_SLOT;
        if (unseen > 0u) atomicAdd(counters[base + COUNTER_UNSEEN_POINTS], unseen);
        if (negative > 0u) atomicAdd(counters[base + COUNTER_NEGATIVE_UPDATES], negative);
        if (zero > 0u) atomicAdd(counters[base + COUNTER_ZERO_POINTS], zero);
        if (guarded > 0u) atomicAdd(counters[base + COUNTER_PRIOR_GUARDED], guarded);
    }
    // The rectangles only with track_occupancy (uniform): the last ones
    // still bound the live points, since a point at 0 stays at 0.
    if (pc.track_occupancy == 0u) return;
    // Each slice's rectangle of live points: nx - x_min, x_max + 1,
    // ny - y_min, y_max + 1 (occupancy.glsl), one slice of the subgroup's
    // at a time (a subgroup may span several layers of the workgroup).
    bool live = (state & POINT_LIVE) != 0u;
    uint z = uint(t.z);
    uint first = subgroupMin(z), last = subgroupMax(z);
    for (uint slice = first; slice <= last; ++slice) {
        bool mine = live && z == slice;
        uvec4 box = mine ? uvec4(g.nx - uint(t.x), uint(t.x) + 1u, g.ny - uint(t.y), uint(t.y) + 1u)
                         : uvec4(0u);
        box = subgroupMax(box);
        if (subgroupElect() && slice < g.nz && box.y != 0u) {
            for (uint w = 0u; w < 4u; ++w) {
                // Read first: most subgroups of a slice do not widen it.
                if (bounds[4u * slice + w] < box[w]) atomicMax(bounds[4u * slice + w], box[w]);
            }
        }
    }
}
