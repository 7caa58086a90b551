#version 450
// Forward projection p = A l: one invocation per ray (a, b, k), marching the
// ray's clipped sample range and summing the nearest texel's value.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

#include "bindings.glsl"
#include "lattice.glsl"

layout(set = 0, binding = BINDING_VOLUME, r32f) uniform readonly image3D volume;
layout(std430, set = 0, binding = BINDING_MODEL) writeonly buffer Model {
    float model[];
};

void main() {
    uint a = gl_GlobalInvocationID.x;
    uint b = gl_GlobalInvocationID.y;
    uint k = gl_GlobalInvocationID.z;
    if (a >= g.nu || b >= g.nv) return;
    vec4 e = angle_table[k];
    vec2 uv = pixel_uv(a, b);
    float sum = 0.0;
    uint lo, hi;
    if (ray_sample_range(e, uv.x, uv.y, lo, hi)) {
        for (uint s = lo; s <= hi; ++s) {
            ivec3 t;
            if (nearest_texel(sample_coords(e, uv.x, uv.y, s), t)) {
                sum += imageLoad(volume, t).x;
            }
        }
    }
    model[(k * g.nv + b) * g.nu + a] = g.dt * sum;
}
