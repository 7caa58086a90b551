#version 450
// The cubic B-spline's interpolation prefilter along one axis, in place:
// solves B c = v on every line, B = tridiag(1, 4, 1)/6 with zero outside the
// lattice (so B, and P = B^-1 over the three axes, is symmetric: applying P
// after the gather keeps the pair an exact transpose). Thomas algorithm with
// the line's factors precomputed on the host (src/kernel.rs,
// prefilter_factors; the f64 twin is prefilter_axis). One invocation per line.
// TARGET 0: coefficients of the volume (the x pass reads the volume);
// 1: the back-projection; 2: the sensitivity.
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;
layout(constant_id = 0) const int AXIS = 0;
layout(constant_id = 1) const int TARGET = 0;

#include "bindings.glsl"
#include "sampling.glsl"

layout(set = 0, binding = BINDING_VOLUME, r32f) uniform readonly image3D volume;
layout(set = 0, binding = BINDING_COEFFICIENTS, r32f) uniform image3D coefficients;
layout(set = 0, binding = BINDING_BACKPROJECTION, r32f) uniform image3D backprojection;
layout(set = 0, binding = BINDING_SENSITIVITY, r32f) uniform image3D sensitivity;
layout(std430, set = 0, binding = BINDING_PREFILTER) readonly buffer PrefilterFactors {
    vec2 factors[];  // per axis, per index: (c'_i, 1 / pivot_i)
};

const float OFF = 0.16666667;

ivec3 texel(ivec2 line, int n) {
    if (AXIS == 0) return ivec3(n, line.x, line.y);
    if (AXIS == 1) return ivec3(line.x, n, line.y);
    return ivec3(line.x, line.y, n);
}

float load_source(ivec3 t) {
    if (TARGET == 0) return AXIS == 0 ? imageLoad(volume, t).x : imageLoad(coefficients, t).x;
    if (TARGET == 1) return imageLoad(backprojection, t).x;
    return imageLoad(sensitivity, t).x;
}

float load(ivec3 t) {
    if (TARGET == 0) return imageLoad(coefficients, t).x;
    if (TARGET == 1) return imageLoad(backprojection, t).x;
    return imageLoad(sensitivity, t).x;
}

void store(ivec3 t, float v) {
    if (TARGET == 0) imageStore(coefficients, t, vec4(v));
    else if (TARGET == 1) imageStore(backprojection, t, vec4(v));
    else imageStore(sensitivity, t, vec4(v));
}

void main() {
    ivec3 dims = ivec3(g.nx, g.ny, g.nz);
    ivec2 other = AXIS == 0 ? dims.yz : (AXIS == 1 ? dims.xz : dims.xy);
    ivec2 line = ivec2(gl_GlobalInvocationID.xy);
    if (any(greaterThanEqual(line, other))) return;
    int n = dims[AXIS];
    int offset = AXIS == 0 ? 0 : (AXIS == 1 ? dims.x : dims.x + dims.y);
    float prev = 0.0;
    for (int i = 0; i < n; ++i) {
        ivec3 t = texel(line, i);
        float d = (load_source(t) - OFF * prev) * factors[offset + i].y;
        store(t, d);
        prev = d;
    }
    float next = 0.0;
    for (int i = n - 1; i >= 0; --i) {
        ivec3 t = texel(line, i);
        float x = load(t) - factors[offset + i].x * next;
        store(t, x);
        next = x;
    }
}
