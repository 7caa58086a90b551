// Basis functions of the projector model (DESIGN section 6). Mirrors
// src/model/kernel.rs: the same f32 operations in the same order, all `precise`,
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
#elif defined(KERNEL_QUINTIC_BOX)
#define KERNEL_RADIUS 2
#else
#error "define one of KERNEL_NN, KERNEL_TRILINEAR, KERNEL_CUBIC, KERNEL_LINEAR_BOX, KERNEL_QUINTIC_BOX"
#endif

#if defined(KERNEL_LINEAR_BOX)
// BCC linear box spline: max(0, 1 - (sum of the two largest |d_k|)).
float kernel_weight(vec3 d) {
    precise vec3 a = abs(d);
    precise float two = a.x + a.y + a.z - min(a.x, min(a.y, a.z));
    precise float w = max(1.0 - two, 0.0);
    return w;
}
#elif defined(KERNEL_QUINTIC_BOX)
// BCC quintic box spline, exactly: the line integral of the product of four
// hats H(a_n + s), a_n the offset's projections on the cube diagonals, as
// five quartic pieces each integrated by three-point Gauss-Legendre (the
// derivation is at quintic_box in src/model/kernel.rs). Straight-line code: no
// loops, so lavapipe's per-invocation loop count is not spent here.
float quintic_factor(bool falling, float an, float s) {
    precise float v = falling ? (2.0 - an - s) : (an + s);
    return v;
}

float quintic_integrand(int k, vec4 a, float s) {
    precise float p = quintic_factor(0 < k, a.x, s) * quintic_factor(1 < k, a.y, s);
    precise float q = p * quintic_factor(2 < k, a.z, s) * quintic_factor(3 < k, a.w, s);
    return q;
}

float quintic_piece(int k, float l, float h, vec4 a) {
    if (h <= l) return 0.0;
    precise float m = 0.5 * (l + h);
    precise float r = 0.5 * (h - l);
    precise float outer = quintic_integrand(k, a, m - r * 0.7745967) + quintic_integrand(k, a, m + r * 0.7745967);
    precise float w = r * (0.5555556 * outer + 0.8888889 * quintic_integrand(k, a, m));
    return w;
}

float kernel_weight(vec3 d) {
    precise vec4 a = vec4(0.5 * (d.x + d.y + d.z), 0.5 * (d.x - d.y - d.z),
                          0.5 * (d.y - d.x - d.z), 0.5 * (d.z - d.x - d.y));
    // Sorting network, largest first.
    precise float a0 = max(a.x, a.y), a1 = min(a.x, a.y);
    precise float a2 = max(a.z, a.w), a3 = min(a.z, a.w);
    precise float b0 = max(a0, a2), b2 = min(a0, a2);
    precise float b1 = max(a1, a3), b3 = min(a1, a3);
    precise float c1 = max(b1, b2), c2 = min(b1, b2);
    vec4 s = vec4(b0, c1, c2, b3);
    precise float lo = -s.w;
    precise float hi = 2.0 - s.x;
    if (hi <= lo) return 0.0;
    precise vec4 split = clamp(vec4(1.0) - s, lo, hi);
    precise float w = quintic_piece(0, lo, split.x, s) + quintic_piece(1, split.x, split.y, s);
    precise float w2 = w + quintic_piece(2, split.y, split.z, s) + quintic_piece(3, split.z, split.w, s);
    precise float w3 = w2 + quintic_piece(4, split.w, hi, s);
    return w3;
}
#elif KERNEL_RADIUS > 0
// Tensor-product weight of offset d (index units).
float kernel_weight(vec3 d) {
    precise float w = kernel_1d(d.x) * kernel_1d(d.y) * kernel_1d(d.z);
    return w;
}
#endif

#endif
