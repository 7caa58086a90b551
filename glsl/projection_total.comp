#version 450
// The projection total (include/projection_total.glsl) of the estimate a
// submit starts from; the updates give it for the estimates they leave.
// One invocation per lattice point.
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "sampling.glsl"
#include "projection_total.glsl"

layout(set = 0, binding = BINDING_VOLUME, r32f) uniform readonly image3D volume;
layout(set = 0, binding = BINDING_SENSITIVITY, r32f) uniform readonly image3D sensitivity;

void main() {
    ivec3 t = ivec3(gl_GlobalInvocationID);
    float value = 0.0;
    // A slab's own slices only (src/model/geometry.rs, SamplingConstants).
    if (all(lessThan(t, ivec3(g.nx, g.ny, g.nz))) && owned_slice(t.z)) {
        value = imageLoad(volume, t).x * imageLoad(sensitivity, t).x;
    }
    store_projection_total(pc.slot, value);
}
