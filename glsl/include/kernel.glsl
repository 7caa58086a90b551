// Basis functions of the projector model (DESIGN section 6). Mirrors
// src/kernel.rs: the same f32 operations in the same order, all `precise`,
// so that the forward pass and the matched gather compute identical weights.
// Exactly one KERNEL_* is defined by the variant table.
#ifndef VKEM_KERNEL_GLSL
#define VKEM_KERNEL_GLSL

#if defined(KERNEL_NN)
#define KERNEL_RADIUS 0
#elif defined(KERNEL_TRILINEAR)
#define KERNEL_RADIUS 1
float kernel_1d(float t) {
    precise float a = abs(t);
    precise float w = max(1.0 - a, 0.0);
    return w;
}
#elif defined(KERNEL_CUBIC)
#define KERNEL_RADIUS 2
float kernel_1d(float t) {
    precise float a = abs(t);
    if (a < 1.0) {
        precise float w = 0.6666667 - a * a + 0.5 * (a * a * a);
        return w;
    } else if (a < 2.0) {
        precise float b = 2.0 - a;
        precise float w = b * b * b * 0.16666667;
        return w;
    }
    return 0.0;
}
#elif defined(KERNEL_LINEAR_BOX)
#define KERNEL_RADIUS 1
#else
#error "define one of KERNEL_NN, KERNEL_TRILINEAR, KERNEL_CUBIC, KERNEL_LINEAR_BOX"
#endif

#if defined(KERNEL_LINEAR_BOX)
// BCC linear box spline: max(0, 1 - (sum of the two largest |d_k|)).
float kernel_weight(vec3 d) {
    precise vec3 a = abs(d);
    precise float two = a.x + a.y + a.z - min(a.x, min(a.y, a.z));
    precise float w = max(1.0 - two, 0.0);
    return w;
}
#elif KERNEL_RADIUS > 0
// Tensor-product weight of offset d (index units).
float kernel_weight(vec3 d) {
    precise float w = kernel_1d(d.x) * kernel_1d(d.y) * kernel_1d(d.z);
    return w;
}
#endif

#endif
