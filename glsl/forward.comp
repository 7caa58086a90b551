#version 450
// Forward projection p = A l: one invocation per ray (a, b, k), marching the
// ray's clipped sample range and summing the basis functions' values there:
// the nearest texel's value (KERNEL_NN) or the kernel-weighted neighbours.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

#include "bindings.glsl"
#include "lattice.glsl"
#include "kernel.glsl"

layout(set = 0, binding = BINDING_VOLUME, r32f) uniform readonly image3D volume;
layout(std430, set = 0, binding = BINDING_MODEL) writeonly buffer Model {
    float model[];
};

// Value of sum_j l_j phi(q - t_j) at index coordinates q.
float interpolate(vec3 q) {
#if KERNEL_RADIUS == 0
    ivec3 t;
    return nearest_texel(q, t) ? imageLoad(volume, t).x : 0.0;
#else
    ivec3 base = ivec3(floor(q)) - (KERNEL_RADIUS - 1);
    ivec3 dims = ivec3(g.nx, g.ny, g.nz);
    float acc = 0.0;
    for (int z = 0; z < 2 * KERNEL_RADIUS; ++z) {
        for (int y = 0; y < 2 * KERNEL_RADIUS; ++y) {
            for (int x = 0; x < 2 * KERNEL_RADIUS; ++x) {
                ivec3 t = base + ivec3(x, y, z);
                if (all(greaterThanEqual(t, ivec3(0))) && all(lessThan(t, dims))) {
                    precise vec3 d = q - vec3(t);
                    acc += kernel_weight(d) * imageLoad(volume, t).x;
                }
            }
        }
    }
    return acc;
#endif
}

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
            sum += interpolate(sample_coords(e, uv.x, uv.y, s));
        }
    }
    model[(k * g.nv + b) * g.nu + a] = g.dt * sum;
}
