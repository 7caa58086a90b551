#version 450
// One step of the collimator-detector response's chain on the detector
// (DESIGN section 12; src/model/collimator.rs, whose DetectorResponse::blur
// is the f64 twin). Per view, plane b's blur is K_b = G_0 G_1 ... G_b, each
// G separable, U along u then V along v, zero beyond the detector:
//   forward p = sum_b K_b q_b:   Acc = q_(B-1); for b = B-1 .. 1:
//     Tmp = U_b Acc, Acc = V_b Tmp + q_(b-1); then Tmp = U_0 Acc,
//     Model = V_0 Tmp;
//   back r_b = K_b^T r:   Tmp = U_0 r (or 1, for the sensitivity),
//     r_0 = V_0 Tmp; for b = 1 ..: Tmp = U_b r_(b-1), r_b = V_b Tmp.
// The kernels are symmetric and U, V act on different axes, so the back
// chain is the forward one's transpose. q and r live in the plane
// projections (view k's plane b at depth k B + b); pc.step is b.
// DETECTOR_STEP picks the step (one variant each: it decides the images).
#extension GL_GOOGLE_include_directive : require

#define STEP_START 0
#define STEP_FORWARD_U 1
#define STEP_FORWARD_V 2
#define STEP_FORWARD_LAST 3
#define STEP_BACK_U_RATIO 4
#define STEP_BACK_U_ONES 5
#define STEP_BACK_U 6
#define STEP_BACK_V 7


#include "bindings.glsl"
#include "sampling.glsl"
#include "planes.glsl"

// The step's input (none for the ones) and output.
#if DETECTOR_STEP == STEP_START || DETECTOR_STEP == STEP_BACK_U
layout(set = 0, binding = BINDING_PLANE_PROJECTIONS, r32f) uniform readonly image3D source;
#elif DETECTOR_STEP == STEP_FORWARD_U
layout(set = 0, binding = BINDING_DETECTOR_ACC, r32f) uniform readonly image3D source;
#elif DETECTOR_STEP == STEP_BACK_U_RATIO
layout(set = 0, binding = BINDING_RATIO, r32f) uniform readonly image3D source;
#elif DETECTOR_STEP != STEP_BACK_U_ONES
layout(set = 0, binding = BINDING_DETECTOR_TMP, r32f) uniform readonly image3D source;
#endif
#if DETECTOR_STEP == STEP_START || DETECTOR_STEP == STEP_FORWARD_V
layout(set = 0, binding = BINDING_DETECTOR_ACC, r32f) uniform writeonly image3D target;
#elif DETECTOR_STEP == STEP_FORWARD_LAST
layout(set = 0, binding = BINDING_MODEL, r32f) uniform writeonly image3D target;
#elif DETECTOR_STEP == STEP_BACK_V
layout(set = 0, binding = BINDING_PLANE_PROJECTIONS, r32f) uniform writeonly image3D target;
#else
layout(set = 0, binding = BINDING_DETECTOR_TMP, r32f) uniform writeonly image3D target;
#endif
#if DETECTOR_STEP == STEP_FORWARD_V
layout(set = 0, binding = BINDING_PLANE_PROJECTIONS, r32f) uniform readonly image3D planes;
#endif

#if DETECTOR_STEP == STEP_FORWARD_V || DETECTOR_STEP == STEP_FORWARD_LAST || DETECTOR_STEP == STEP_BACK_V
const int AXIS = 1;
#else
const int AXIS = 0;
#endif

float source_at(ivec3 c) {
#if DETECTOR_STEP == STEP_BACK_U_ONES
    return 1.0;
#else
    return imageLoad(source, c).x;
#endif
}

void main() {
    ivec2 pixel = ivec2(gl_GlobalInvocationID.xy);
    uint k = pc.angle_begin + gl_GlobalInvocationID.z;
    if (pixel.x >= int(g.nu) || pixel.y >= int(g.nv) || k >= pc.angle_end) return;
    uint n = collimator_planes();
    int b = int(pc.step);
    // The source's depth: view k's own for the detector images, a plane's
    // (the last for the start, the one before b for the back chain's U).
    // One workgroup holds one view, so its loops share their bound.
#if DETECTOR_STEP == STEP_START
    int z = int(k * n + n - 1u);
#elif DETECTOR_STEP == STEP_BACK_U
    int z = int(k * n) + b - 1;
#else
    int z = int(k);
#endif
#if DETECTOR_STEP == STEP_START
    float value = imageLoad(source, ivec3(pixel, z)).x;
    imageStore(target, ivec3(pixel, int(k)), vec4(value));
#else
    uint entry = 4u + 2u * ((k * n + uint(b)) * 2u + uint(AXIS));
    uint offset = collimator_words[entry];
    int radius = int(collimator_words[entry + 1u]);
    int length = AXIS == 0 ? int(g.nu) : int(g.nv);
    int here = pixel[AXIS];
    float sum = 0.0;
    for (int d = -radius; d <= radius; ++d) {
        int i = here + d;
        if (i < 0 || i >= length) continue;
        ivec3 c = AXIS == 0 ? ivec3(i, pixel.y, z) : ivec3(pixel.x, i, z);
        sum += uintBitsToFloat(collimator_words[offset + uint(abs(d))]) * source_at(c);
    }
#if DETECTOR_STEP == STEP_FORWARD_V
    sum += imageLoad(planes, ivec3(pixel, int(k * n) + b - 1)).x;
#endif
#if DETECTOR_STEP == STEP_BACK_V
    imageStore(target, ivec3(pixel, int(k * n) + b), vec4(sum));
#else
    imageStore(target, ivec3(pixel, int(k)), vec4(sum));
#endif
#endif
}
