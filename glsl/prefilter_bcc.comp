#version 450
// The quintic box spline's interpolation prefilter on BCC: one step of the
// Chebyshev iteration for B c = l, B the spline's values at the lattice
// points (2/5 at the point, 1/20 at its 8 nearest, 1/30 at its 6 second
// nearest, zero outside the lattice). P = the resulting polynomial in B,
// so it is symmetric and applying it after the gather keeps the pair an
// exact transpose. f64 twin: quintic_prefilter in src/model/kernel.rs; the roles
// of the steps and their images: ChebyshevStep in src/engine/recording.rs.
// PREFILTER_TARGET 0: the volume's coefficients; 1: the back-projection;
// 2: the sensitivity. CHEBYSHEV_STEP: 0 first, 1 second, 2 odd, 3 even,
// 4 last. Both are #defines (one variant each) because they decide which
// images the step binds and how (ChebyshevStep in src/engine/recording.rs).
#extension GL_GOOGLE_include_directive : require

#define STEP_FIRST 0
#define STEP_SECOND 1
#define STEP_ODD 2
#define STEP_EVEN 3
#define STEP_LAST 4
const int STEP = CHEBYSHEV_STEP;
const int FIRST = STEP_FIRST;
const int SECOND = STEP_SECOND;
const int ODD = STEP_ODD;
const int EVEN = STEP_EVEN;
const int LAST = STEP_LAST;

#include "bindings.glsl"
#include "sampling.glsl"

// The right-hand side l and, in the last step, the target; they are one
// image except for the coefficients, which start from the volume.
#if PREFILTER_TARGET == 0
layout(set = 0, binding = BINDING_VOLUME, r32f) uniform readonly image3D rhs_image;
#if CHEBYSHEV_STEP == STEP_LAST
layout(set = 0, binding = BINDING_COEFFICIENTS, r32f) uniform writeonly image3D target_image;
#endif
#else
#if PREFILTER_TARGET == 1
#define BINDING_RHS BINDING_BACKPROJECTION
#else
#define BINDING_RHS BINDING_SENSITIVITY
#endif
#if CHEBYSHEV_STEP == STEP_LAST
layout(set = 0, binding = BINDING_RHS, r32f) uniform image3D rhs_image;
#else
layout(set = 0, binding = BINDING_RHS, r32f) uniform readonly image3D rhs_image;
#endif
#define target_image rhs_image
#endif
// The iterates: A holds x_1 and the odd steps, B x_2 and the even ones.
#if CHEBYSHEV_STEP == STEP_FIRST
layout(set = 0, binding = BINDING_ITERATE_A, r32f) uniform writeonly image3D iterate_a;
#elif CHEBYSHEV_STEP == STEP_SECOND
layout(set = 0, binding = BINDING_ITERATE_A, r32f) uniform readonly image3D iterate_a;
layout(set = 0, binding = BINDING_ITERATE_B, r32f) uniform writeonly image3D iterate_b;
#elif CHEBYSHEV_STEP == STEP_ODD
layout(set = 0, binding = BINDING_ITERATE_A, r32f) uniform image3D iterate_a;
layout(set = 0, binding = BINDING_ITERATE_B, r32f) uniform readonly image3D iterate_b;
#elif CHEBYSHEV_STEP == STEP_EVEN
layout(set = 0, binding = BINDING_ITERATE_A, r32f) uniform readonly image3D iterate_a;
layout(set = 0, binding = BINDING_ITERATE_B, r32f) uniform image3D iterate_b;
#else
layout(set = 0, binding = BINDING_ITERATE_A, r32f) uniform readonly image3D iterate_a;
layout(set = 0, binding = BINDING_ITERATE_B, r32f) uniform readonly image3D iterate_b;
#endif
layout(std430, set = 0, binding = BINDING_PREFILTER_FACTORS) readonly buffer ChebyshevWeights {
    vec2 weights[];  // per step k - 1: (gamma, omega_k)
};

ivec3 dims() { return ivec3(g.nx, g.ny, g.nz); }

bool inside(ivec3 t) { return all(greaterThanEqual(t, ivec3(0))) && all(lessThan(t, dims())); }

float rhs(ivec3 t) { return imageLoad(rhs_image, t).x; }

// x_{k-1}, zero outside the lattice.
float current(ivec3 t) {
    if (!inside(t)) return 0.0;
#if CHEBYSHEV_STEP == STEP_FIRST
    return 0.0;
#elif CHEBYSHEV_STEP == STEP_ODD
    return imageLoad(iterate_b, t).x;
#else
    return imageLoad(iterate_a, t).x;
#endif
}

// x_{k-2} at this invocation's own texel.
float previous(ivec3 t) {
#if CHEBYSHEV_STEP == STEP_FIRST || CHEBYSHEV_STEP == STEP_SECOND
    return 0.0;
#elif CHEBYSHEV_STEP == STEP_ODD
    return imageLoad(iterate_a, t).x;
#else
    return imageLoad(iterate_b, t).x;
#endif
}

void store(ivec3 t, float v) {
#if CHEBYSHEV_STEP == STEP_FIRST || CHEBYSHEV_STEP == STEP_ODD
    imageStore(iterate_a, t, vec4(v));
#elif CHEBYSHEV_STEP == STEP_SECOND || CHEBYSHEV_STEP == STEP_EVEN
    imageStore(iterate_b, t, vec4(v));
#else
    imageStore(target_image, t, vec4(v));
#endif
}

void main() {
    ivec3 t = ivec3(gl_GlobalInvocationID);
    if (!inside(t)) return;
    vec2 w = weights[pc.step];
    float gamma = w.x;
    float omega = w.y;
    float l = rhs(t);
    if (STEP == FIRST) {
        store(t, gamma * l);
        return;
    }
    // The nearest points lie in the adjacent slices, on the far side in x
    // and y: -1 for the even sub-lattice, +1 for the odd one.
    int side = (t.z & 1) == 0 ? -1 : 1;
    float nearest = 0.0;
    for (int dz = -1; dz <= 1; dz += 2) {
        nearest += current(t + ivec3(0, 0, dz)) + current(t + ivec3(side, 0, dz))
                 + current(t + ivec3(0, side, dz)) + current(t + ivec3(side, side, dz));
    }
    float second = current(t + ivec3(-1, 0, 0)) + current(t + ivec3(1, 0, 0))
                 + current(t + ivec3(0, -1, 0)) + current(t + ivec3(0, 1, 0))
                 + current(t + ivec3(0, 0, -2)) + current(t + ivec3(0, 0, 2));
    float x = current(t);
    float bx = 0.4 * x + 0.05 * nearest + 0.033333335 * second;
    float next = omega * (x + gamma * (l - bx)) + (1.0 - omega) * previous(t);
    store(t, next);
}
