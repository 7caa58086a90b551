#version 450
// The quintic box spline's interpolation prefilter on BCC: one step of the
// Chebyshev iteration for B c = l, B the spline's values at the lattice
// points (2/5 at the point, 1/20 at its 8 nearest, 1/30 at its 6 second
// nearest, zero outside the lattice). P = the resulting polynomial in B,
// so it is symmetric and applying it after the gather keeps the pair an
// exact transpose. f64 twin: quintic_prefilter in src/kernel.rs; the roles
// of the steps and their images: ChebyshevStep in src/engine/recording.rs.
// TARGET 0: the volume's coefficients; 1: the back-projection; 2: the
// sensitivity. STEP: 0 first, 1 second, 2 odd, 3 even, 4 last.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 4, local_size_y = 4, local_size_z = 4) in;
// As in prefilter.comp: constant 0 the stage (here the step's role), 1 the target.
layout(constant_id = 0) const int STEP = 0;
layout(constant_id = 1) const int TARGET = 0;

#include "bindings.glsl"
#include "sampling.glsl"

layout(set = 0, binding = BINDING_VOLUME, r32f) uniform readonly image3D volume;
layout(set = 0, binding = BINDING_COEFFICIENTS, r32f) uniform writeonly image3D coefficients;
layout(set = 0, binding = BINDING_BACKPROJECTION, r32f) uniform image3D backprojection;
layout(set = 0, binding = BINDING_SENSITIVITY, r32f) uniform image3D sensitivity;
layout(set = 0, binding = BINDING_ITERATE_A, r32f) uniform image3D iterate_a;
layout(set = 0, binding = BINDING_ITERATE_B, r32f) uniform image3D iterate_b;
layout(std430, set = 0, binding = BINDING_PREFILTER) readonly buffer ChebyshevWeights {
    vec2 weights[];  // per step k - 1: (gamma, omega_k)
};

const int FIRST = 0;
const int SECOND = 1;
const int ODD = 2;
const int EVEN = 3;
const int LAST = 4;

ivec3 dims() { return ivec3(g.nx, g.ny, g.nz); }

bool inside(ivec3 t) { return all(greaterThanEqual(t, ivec3(0))) && all(lessThan(t, dims())); }

float rhs(ivec3 t) {
    if (TARGET == 0) return imageLoad(volume, t).x;
    if (TARGET == 1) return imageLoad(backprojection, t).x;
    return imageLoad(sensitivity, t).x;
}

// x_{k-1}, zero outside the lattice.
float current(ivec3 t) {
    if (!inside(t)) return 0.0;
    return STEP == ODD ? imageLoad(iterate_b, t).x : imageLoad(iterate_a, t).x;
}

// x_{k-2} at this invocation's own texel.
float previous(ivec3 t) {
    if (STEP == SECOND) return 0.0;
    return STEP == ODD ? imageLoad(iterate_a, t).x : imageLoad(iterate_b, t).x;
}

void store(ivec3 t, float v) {
    if (STEP == FIRST || STEP == ODD) {
        imageStore(iterate_a, t, vec4(v));
    } else if (STEP == SECOND || STEP == EVEN) {
        imageStore(iterate_b, t, vec4(v));
    } else if (TARGET == 0) {
        imageStore(coefficients, t, vec4(v));
    } else if (TARGET == 1) {
        imageStore(backprojection, t, vec4(v));
    } else {
        imageStore(sensitivity, t, vec4(v));
    }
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
