#version 450
// A prior's gradient grad R(l) at the estimate, or (PRIOR_VALUE) its value
// R(l), for MAP reconstruction (src/model/prior.rs, its f64 twin): each lattice point
// against its neighbours, CC's 26 (3 x 3 x 3 cube) or BCC's 14 (the
// Voronoi cell's faces: 8 of the other sub-lattice at sqrt 3 a / 2, 6 of
// its own at a), weighted d_min / d; a neighbour outside the stored
// lattice is none. The gradient is unscaled by beta; the value goes to
// the slot's partial sums, one per workgroup. Two variants, because the
// value's workgroup sum has barriers, which make lavapipe run a whole
// pipeline as coroutines: the gradient runs every sub-iteration, the value
// only where the objective is logged. Both are of the estimate in
// the data's units: during a reconstruction the device holds it divided
// by the data scale (a power of two, so the product is exact), and R is
// not homogeneous of one degree (quadratic 2, relative difference 1 but
// for epsilon).
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "lattice.glsl"
layout(set = 0, binding = BINDING_VOLUME, r32f) uniform readonly image3D volume;
#ifdef PRIOR_VALUE
#include "workgroup_sum.glsl"
layout(std430, set = 0, binding = BINDING_PRIOR_VALUES) writeonly buffer PriorValues {
    float prior_values[];
};
#else
layout(set = 0, binding = BINDING_PRIOR_GRADIENT, r32f) uniform writeonly image3D prior_gradient;
#endif

// phi(a, b) and d phi / d a (Prior::potential, Prior::potential_slope),
// through r = d / D, which |r| <= 1 bounds for a, b >= 0: d^2 / D^2 would
// underflow to 0 / 0 for values near f32's least.
float potential(float a, float b) {
    float d = a - b;
    if (PRIOR == 1u) return 0.5 * d * d;
    float den = a + b + PRIOR_GAMMA * abs(d) + PRIOR_EPSILON;
    if (d == 0.0 || den <= 0.0) return 0.0;
    float r = d / den;
    return d * r;
}

float potential_slope(float a, float b) {
    float d = a - b;
    if (PRIOR == 1u) return d;
    float den = a + b + PRIOR_GAMMA * abs(d) + PRIOR_EPSILON;
    if (d == 0.0 || den <= 0.0) return 0.0;
    float r = d / den;
    return r * (2.0 - r * (1.0 + PRIOR_GAMMA * sign(d)));
}

float slope_sum = 0.0;
float value_sum = 0.0;

// Neighbour n of the point whose value is a, at weight w.
void visit(float a, ivec3 n, float w) {
    if (!texel_stored(n)) return;
    float b = imageLoad(volume, n).x * pc.data_scale;
#ifdef PRIOR_VALUE
    value_sum += w * potential(a, b);
#else
    slope_sum += w * potential_slope(a, b);
#endif
}

void main() {
    ivec3 t = ivec3(gl_GlobalInvocationID);
    if (all(lessThan(t, ivec3(g.nx, g.ny, g.nz)))) {
        float a = imageLoad(volume, t).x * pc.data_scale;
#ifdef LATTICE_CC
        // 1 / sqrt(n) for n = 1, 2, 3 squared offsets.
        const float weights[4] = float[4](0.0, 1.0, 0.70710678118654752, 0.57735026918962576);
        for (int dz = -1; dz <= 1; ++dz) {
            for (int dy = -1; dy <= 1; ++dy) {
                for (int dx = -1; dx <= 1; ++dx) {
                    int n = dx * dx + dy * dy + dz * dz;
                    if (n > 0) visit(a, t + ivec3(dx, dy, dz), weights[n]);
                }
            }
        }
#else
        // The even sub-lattice (even storage slices; a slab's offset is
        // even) meets the odd one's x, y at i - 1 and i, the odd the
        // even's at i and i + 1, in the slices on either side.
        int shift = (t.z & 1) == 0 ? -1 : 0;
        for (int dz = -1; dz <= 1; dz += 2) {
            for (int dy = 0; dy <= 1; ++dy) {
                for (int dx = 0; dx <= 1; ++dx) {
                    visit(a, t + ivec3(dx + shift, dy + shift, dz), 1.0);
                }
            }
        }
        const float second = 0.86602540378443865;
        visit(a, t + ivec3(1, 0, 0), second);
        visit(a, t + ivec3(-1, 0, 0), second);
        visit(a, t + ivec3(0, 1, 0), second);
        visit(a, t + ivec3(0, -1, 0), second);
        visit(a, t + ivec3(0, 0, 2), second);
        visit(a, t + ivec3(0, 0, -2), second);
#endif
#ifndef PRIOR_VALUE
        imageStore(prior_gradient, t, vec4(slope_sum));
#endif
        // Only a slab's own slices count in the value.
        if (!owned_slice(t.z)) value_sum = 0.0;
    }
#ifdef PRIOR_VALUE
    // Each pair is met from both ends: half of each point's sum.
    uint group;
    float sum = workgroup_sum(0.5 * value_sum, group);
    if (gl_LocalInvocationIndex == 0u) prior_values[pc.slot * workgroup_count() + group] = sum;
#endif
}
