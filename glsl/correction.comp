#version 450
// Division-based correction with the safety rules of src/mlem/mod.rs, and
// this slot's Poisson log-likelihood partial sums and rule counters. With
// per-ray factors n and a background b (DESIGN section 12) the model of a
// ray is ybar = n p + b and its correction c = n y / ybar (what the gather
// turns into sum_i n_i a_ij y_i / ybar_i); a ray with n = 0 is not
// measured and adds nothing. Without them (n = 1, b = 0) every operation
// below gives y / p bit for bit.
// A fixed grid strides over the data so the partials have a fixed count.
#extension GL_GOOGLE_include_directive : require

layout(constant_id = 0) const float MODEL_FLOOR = 1e-30;
layout(constant_id = 1) const float RATIO_CAP = 1e6;

#include "bindings.glsl"
#include "sampling.glsl"

// Projection sets are 3D images (Nu x Nv x M), which no storage-buffer
// range limits.
layout(set = 0, binding = BINDING_MEASURED, r32f) uniform readonly image3D measured;
layout(set = 0, binding = BINDING_MODEL, r32f) uniform readonly image3D model;
layout(set = 0, binding = BINDING_RATIO, r32f) uniform writeonly image3D ratio;
// Read only where pc.ray_factors and pc.background say so (else a single
// texel keeps the set complete).
layout(set = 0, binding = BINDING_RAY_FACTORS, r32f) uniform readonly image3D ray_factors;
layout(set = 0, binding = BINDING_BACKGROUND, r32f) uniform readonly image3D background;
layout(std430, set = 0, binding = BINDING_LOG_LIKELIHOOD) writeonly buffer LogLikelihood {
    float loglik_partials[];
};
layout(std430, set = 0, binding = BINDING_COUNTERS) buffer Counters {
    uint counters[];
};

shared float partial[WORKGROUP_INVOCATIONS];
shared uint group_counts[4];

void main() {
    uint lid = gl_LocalInvocationID.x;
    if (lid < 4u) group_counts[lid] = 0u;
    barrier();

    float ll = 0.0;
    uint empty = 0u, unexplained = 0u, capped = 0u, skipped = 0u;
    uint stride = gl_NumWorkGroups.x * WORKGROUP_X;
    // The data of the angles [angle_begin, angle_end) (all of them for MLEM).
    uint view = g.nu * g.nv;
    uint end = pc.angle_end * view;
    for (uint i = pc.angle_begin * view + gl_GlobalInvocationID.x; i < end; i += stride) {
        ivec3 t = ivec3(i % g.nu, (i / g.nu) % g.nv, i / (g.nu * g.nv));
        float y = imageLoad(measured, t).x;
        float n = pc.ray_factors != 0u ? imageLoad(ray_factors, t).x : 1.0;
        float b = pc.background != 0u ? imageLoad(background, t).x : 0.0;
        float c;
        bool skip = pc.skip_zero_rays != 0u && y == 0.0;
        // Only a slab's own rows count in its sums (every row unsplit).
        bool mine = owned_row(t.y);
        // Not read where it was not projected.
        float p = skip || n == 0.0 ? 0.0 : imageLoad(model, t).x;
        if (n == 0.0) {
            // Not measured (a detector gap): neither corrected nor in the
            // log-likelihood; A^T n leaves it out of the sensitivity.
            c = 0.0;
        } else if (skip) {
            // Not projected (or not needed): 0 whatever p is; the -n p of
            // every ray comes from the slot's projection total
            // (include/projection_total.glsl), its -b from here.
            c = 0.0;
            if (mine) {
                skipped += 1u;
                ll -= b;
            }
        } else {
            float ybar = n * p + b;
            if (ybar <= MODEL_FLOOR) {
                c = 0.0;
                if (mine) {
                    if (y > 0.0) unexplained += 1u; else empty += 1u;
                }
            } else {
                c = (n * y) / ybar;
                if (c > RATIO_CAP) {
                    c = RATIO_CAP;
                    if (mine) capped += 1u;
                }
                // In the data's units, divided by the scale:
                // y (log ybar + log scale) - ybar.
                if (mine) {
                    ll += (y > 0.0 ? y * (log(ybar) + pc.log_data_scale) : 0.0);
                    if (pc.skip_zero_rays == 0u) ll -= ybar;
                    else ll -= b;
                }
            }
        }
        imageStore(ratio, t, vec4(c));
    }

    if (empty > 0u) atomicAdd(group_counts[0], empty);
    if (unexplained > 0u) atomicAdd(group_counts[1], unexplained);
    if (capped > 0u) atomicAdd(group_counts[2], capped);
    if (skipped > 0u) atomicAdd(group_counts[3], skipped);
    partial[lid] = ll;
    barrier();
    for (uint w = WORKGROUP_INVOCATIONS / 2u; w > 0u; w >>= 1u) {
        if (lid < w) partial[lid] += partial[lid + w];
        barrier();
    }
    if (lid == 0u) {
        loglik_partials[pc.slot * pc.partials_per_slot + gl_WorkGroupID.x] = partial[0];
        uint base = pc.slot * COUNTERS_PER_SLOT;
        if (group_counts[0] > 0u) atomicAdd(counters[base + COUNTER_EMPTY_RAYS], group_counts[0]);
        if (group_counts[1] > 0u) atomicAdd(counters[base + COUNTER_UNEXPLAINED_RAYS], group_counts[1]);
        if (group_counts[2] > 0u) atomicAdd(counters[base + COUNTER_CAPPED_RATIOS], group_counts[2]);
        if (group_counts[3] > 0u) atomicAdd(counters[base + COUNTER_SKIPPED_RAYS], group_counts[3]);
    }
}
