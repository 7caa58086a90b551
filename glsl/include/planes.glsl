// The collimator-detector response's depth planes (DESIGN section 12,
// src/model/collimator.rs): the planes t_b = rho - b D along e_d (plane 0
// nearest the detector), the two each lattice point is shared between, and
// the detector kernels of each view's chain (glsl/detector_response.comp).
// The forward passes and the gather place every point with the same f32
// operations, so the pair stays an exact transpose.
#ifndef VKEM_PLANES_GLSL
#define VKEM_PLANES_GLSL

#include "bindings.glsl"
#include "lattice.glsl"

// Words: the plane count, rho and 1 / D (f32 bits), a pad; then per view,
// plane and detector axis (u, v) the (offset, radius) of its kernel's taps
// 0 ..= radius, which follow as f32 bits (DetectorResponse::to_words).
layout(std430, set = 0, binding = BINDING_COLLIMATOR_KERNELS) readonly buffer CollimatorKernels {
    uint collimator_words[];
};

uint collimator_planes() { return collimator_words[0]; }

// The lower of the two planes storage texel t is shared between in the view
// of table entry e, and the upper one's weight (0 with one plane).
uint plane_of(ivec3 t, vec4 e, out float upper) {
    uint n = collimator_planes();
    upper = 0.0;
    if (n <= 1u) return 0u;
    vec3 x = texel_position(t);
    precise float tj = x.y * e.x - x.x * e.y;
    precise float f = (uintBitsToFloat(collimator_words[1]) - tj) * uintBitsToFloat(collimator_words[2]);
    f = clamp(f, 0.0, float(n - 1u));
    uint b = min(uint(floor(f)), n - 2u);
    upper = f - float(b);
    return b;
}

#endif
