#version 450
// The image-space PSF (DESIGN section 12): one step of C = K + D, the
// lattice's truncated Gaussian K plus the diagonal D that keeps each row's
// sum at 1 (src/model/psf.rs, whose Psf::apply is the brute-force twin).
// K is separable on each sub-lattice, so it runs as 1D passes along the
// storage axes, one invocation per lattice point:
//   CC:  0 source -> A (x), 1 A -> B (y), 2 B -> target (z, + D source).
//   BCC: the point's own sub-lattice (whole offsets)
//        0 source -> A (x), 1 A -> B (y), 2 B -> A (z, slices 2 apart);
//        the other one (half offsets: values moved to the other parity's
//        positions in x and y, then gathered from the odd slice offsets)
//        3 source -> B (x), 4 B -> C (y), 5 C -> target (z, + A + D source).
// PSF_TARGET 0: the coefficients image, from the volume (the forward pass
// then samples C l); 1: the back-projection; 2: the sensitivity (C A^T c and
// C A^T 1, in place). PSF_STEP: the step above. Both are #defines (one
// variant each) because they decide which images the step binds.
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "sampling.glsl"

#ifdef LATTICE_CC
#define LAST_STEP 2
#else
#define LAST_STEP 5
#endif
#define AXIS (PSF_STEP % 3)
#define HALF_OFFSETS (PSF_STEP >= 3)

#if PSF_TARGET == 0
#define BINDING_SOURCE BINDING_VOLUME
#define BINDING_TARGET BINDING_COEFFICIENTS
#elif PSF_TARGET == 1
#define BINDING_SOURCE BINDING_BACKPROJECTION
#define BINDING_TARGET BINDING_BACKPROJECTION
#else
#define BINDING_SOURCE BINDING_SENSITIVITY
#define BINDING_TARGET BINDING_SENSITIVITY
#endif

// The step's input.
#if PSF_STEP == 0 || PSF_STEP == 3
layout(set = 0, binding = BINDING_SOURCE, r32f) uniform readonly image3D input_image;
#elif PSF_STEP == 1
layout(set = 0, binding = BINDING_ITERATE_A, r32f) uniform readonly image3D input_image;
#elif PSF_STEP == 2 || PSF_STEP == 4
layout(set = 0, binding = BINDING_ITERATE_B, r32f) uniform readonly image3D input_image;
#else
layout(set = 0, binding = BINDING_ITERATE_C, r32f) uniform readonly image3D input_image;
#endif

// Its output; the last step also reads the source at its own texel (the
// target itself, but for the coefficients) and, on BCC, the first chain's
// result.
#if PSF_STEP == LAST_STEP
#if PSF_TARGET == 0
layout(set = 0, binding = BINDING_SOURCE, r32f) uniform readonly image3D source_image;
layout(set = 0, binding = BINDING_TARGET, r32f) uniform writeonly image3D output_image;
#else
layout(set = 0, binding = BINDING_TARGET, r32f) uniform image3D output_image;
#define source_image output_image
#endif
#ifdef LATTICE_BCC
layout(set = 0, binding = BINDING_ITERATE_A, r32f) uniform readonly image3D own_sublattice;
#endif
#elif PSF_STEP == 0 || PSF_STEP == 2
layout(set = 0, binding = BINDING_ITERATE_A, r32f) uniform writeonly image3D output_image;
#elif PSF_STEP == 1 || PSF_STEP == 3
layout(set = 0, binding = BINDING_ITERATE_B, r32f) uniform writeonly image3D output_image;
#else
layout(set = 0, binding = BINDING_ITERATE_C, r32f) uniform writeonly image3D output_image;
#endif

// The radius r, then the weights at whole offsets 0 ..= r and at half
// offsets 1/2 ..= r + 1/2 (lattice spacings; PsfWeights::to_words).
layout(std430, set = 0, binding = BINDING_PSF_WEIGHTS) readonly buffer PsfWeights {
    uint radius;
    float weights[];
};

// The weight at an offset of e half spacings along one axis (even: whole,
// odd: half), 0 beyond the kernel.
float weight(int e) {
    int a = abs(e);
    int m = a >> 1;
    int r = int(radius);
    if (m > r) return 0.0;
    return (a & 1) == 0 ? weights[m] : weights[r + 1 + m];
}

// Sum of the weights of the points i - d (d = -r - 1 ..= r + 1) inside
// [0, n), at the offsets 2 d + shift half spacings: a row sum of K along x
// or y (shift 0 within a sub-lattice, +-1 across).
float axis_total(int i, int n, int shift) {
    int r = int(radius);
    float s = 0.0;
    for (int d = -r - 1; d <= r + 1; ++d) {
        int j = i - d;
        if (j >= 0 && j < n) s += weight(2 * d + shift);
    }
    return s;
}

// The same along z, over storage slices: on CC each slice is one spacing,
// on BCC half of one (parity 0: the own sub-lattice, 1: the other).
float z_total(int k, int n, int parity) {
    int r = int(radius);
    float s = 0.0;
#ifdef LATTICE_CC
    for (int d = -r; d <= r; ++d) {
        if (k - d >= 0 && k - d < n) s += weight(2 * d);
    }
#else
    for (int e = -2 * r - 1; e <= 2 * r + 1; ++e) {
        if ((e & 1) == parity && k - e >= 0 && k - e < n) s += weight(e);
    }
#endif
    return s;
}

void main() {
    ivec3 t = ivec3(gl_GlobalInvocationID);
    ivec3 n = ivec3(g.nx, g.ny, g.nz);
    if (any(greaterThanEqual(t, n))) return;
    int r = int(radius);
    float sum = 0.0;
#if AXIS < 2
    // Within the slice. Half offsets: the output sits at the other
    // parity's position (odd slices are shifted by +1/2 in x and y).
    int shift = HALF_OFFSETS ? ((t.z & 1) == 0 ? 1 : -1) : 0;
    for (int d = -r - 1; d <= r + 1; ++d) {
        ivec3 q = t;
        q[AXIS] -= d;
        if (q[AXIS] < 0 || q[AXIS] >= n[AXIS]) continue;
        float w = weight(2 * d + shift);
        if (w != 0.0) sum += w * imageLoad(input_image, q).x;
    }
#else
#ifdef LATTICE_CC
    for (int d = -r; d <= r; ++d) {
        int k = t.z - d;
        if (k >= 0 && k < n.z) sum += weight(2 * d) * imageLoad(input_image, ivec3(t.xy, k)).x;
    }
#else
    // Storage slices are half a spacing apart: the own sub-lattice at even
    // slice offsets, the other (already moved to this parity's positions)
    // at odd ones.
    int parity = HALF_OFFSETS ? 1 : 0;
    for (int e = -2 * r - 1; e <= 2 * r + 1; ++e) {
        int k = t.z - e;
        if ((e & 1) == parity && k >= 0 && k < n.z) {
            sum += weight(e) * imageLoad(input_image, ivec3(t.xy, k)).x;
        }
    }
#endif
#endif
#if PSF_STEP == LAST_STEP
    // K's row sum at t, and D = 1 - it (0 far from the edge).
#ifdef LATTICE_CC
    float row = axis_total(t.x, n.x, 0) * axis_total(t.y, n.y, 0) * z_total(t.z, n.z, 0);
#else
    sum += imageLoad(own_sublattice, t).x;
    int across = (t.z & 1) == 1 ? 1 : -1;
    float row = axis_total(t.x, n.x, 0) * axis_total(t.y, n.y, 0) * z_total(t.z, n.z, 0)
              + axis_total(t.x, n.x, across) * axis_total(t.y, n.y, across) * z_total(t.z, n.z, 1);
#endif
    sum += max(1.0 - row, 0.0) * imageLoad(source_image, t).x;
#endif
    imageStore(output_image, t, vec4(sum));
}
