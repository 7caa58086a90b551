#version 450
// The cubic B-spline's interpolation prefilter along one axis, in place:
// solves B c = v on every line, B = tridiag(1, 4, 1)/6 with zero outside the
// lattice (so B, and P = B^-1 over the three axes, is symmetric: applying P
// after the gather keeps the pair an exact transpose). Thomas algorithm with
// the line's factors precomputed on the host (src/model/kernel.rs,
// prefilter_factors; the f64 twin is prefilter_axis). One invocation per line.
// PREFILTER_TARGET 0: coefficients of the volume (the x pass reads the
// volume); 1: the back-projection; 2: the sensitivity. PREFILTER_AXIS: 0, 1
// or 2. Both are #defines (one variant each) because they decide which
// images the pass binds (src/engine/recording.rs, Pass::access).
#extension GL_GOOGLE_include_directive : require

const int AXIS = PREFILTER_AXIS;

#include "bindings.glsl"
#include "sampling.glsl"

// The image filtered in place (`line_image`) and, for the x pass of the
// coefficients, the volume it starts from.
#if PREFILTER_TARGET == 0
#if PREFILTER_AXIS == 0
layout(set = 0, binding = BINDING_VOLUME, r32f) uniform readonly image3D source;
#endif
layout(set = 0, binding = BINDING_COEFFICIENTS, r32f) uniform image3D line_image;
#elif PREFILTER_TARGET == 1
layout(set = 0, binding = BINDING_BACKPROJECTION, r32f) uniform image3D line_image;
#else
layout(set = 0, binding = BINDING_SENSITIVITY, r32f) uniform image3D line_image;
#endif
layout(std430, set = 0, binding = BINDING_PREFILTER_FACTORS) readonly buffer PrefilterFactors {
    vec2 factors[];  // per axis, per index: (c'_i, 1 / pivot_i)
};

const float OFF = 0.16666667;

ivec3 texel(ivec2 line, int n) {
    if (AXIS == 0) return ivec3(n, line.x, line.y);
    if (AXIS == 1) return ivec3(line.x, n, line.y);
    return ivec3(line.x, line.y, n);
}

float load_source(ivec3 t) {
#if PREFILTER_TARGET == 0 && PREFILTER_AXIS == 0
    return imageLoad(source, t).x;
#else
    return imageLoad(line_image, t).x;
#endif
}

float load(ivec3 t) { return imageLoad(line_image, t).x; }

void store(ivec3 t, float v) { imageStore(line_image, t, vec4(v)); }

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
