#version 450
// Matched back-projection b = A^T c by gather (DESIGN section 5): one
// invocation per lattice point, no atomics. For every angle it enumerates
// the samples inside the box that bounds its basis function's support (its
// Voronoi cell for nearest neighbour) and weighs each as forward.comp does:
// the same sample placement, lookup and kernel, so the pair is the exact
// transpose.
// With SENSITIVITY the ratio is taken as 1 everywhere: s = A^T 1.
// With MODEL_CHORD (nearest neighbour) the weight of each pixel's sub-ray
// is its chord through the cell (chord.glsl, as forward.comp's), with no
// sample loop.
#extension GL_GOOGLE_include_directive : require


#include "bindings.glsl"
#include "lattice.glsl"
#include "kernel.glsl"
#include "skip.glsl"
#include "transmission.glsl"
#include "planes.glsl"
#ifdef MODEL_CHORD
#include "chord.glsl"
#else
// The sampled variants carry no chord constants (a placeholder argument).
#define ChordEntry int
#endif

// Weight of this lattice point's basis function at sample q: 1 when the
// sample lies in its Voronoi cell (KERNEL_NN), else the kernel weight.
float basis_weight(vec3 q, ivec3 self) {
#if KERNEL_RADIUS == 0
    ivec3 t;
    return (nearest_texel(q, t) && t == self) ? 1.0 : 0.0;
#else
    // This point in index units, as forward.comp places it.
    // (The whole problem's slice: a slab's offset is even on BCC.)
    int z = self.z + int(g.slice_offset);
#ifdef LATTICE_CC
    precise vec3 p = vec3(self.xy, z);
#else
    float shift = 0.5 * float(z & 1);
    precise vec3 p = vec3(ivec3(self.x, self.y, z >> 1)) + shift;
#endif
    precise vec3 d = q - p;
    return kernel_weight(d);
#endif
}

// Adds this lattice point's weight for sub-ray uv at angle k (the point at
// x, uj and tj along e_u and e_d; samples s_range of the footprint): the
// chord through its cell (MODEL_CHORD), else its basis function at each of
// the sub-ray's samples, one by one.
void add_sub_ray_weight(vec4 e, ChordEntry ce, vec3 x, float uj, float tj, ivec2 s_range, vec2 uv,
                        ivec3 self, inout float weight) {
#ifdef MODEL_CHORD
    weight += cell_chord(e, ce, x, uj, self.z, uv.x, uv.y);
#else
    int s_lo = s_range.x;
    int s_hi = s_range.y;
#ifdef KERNEL_QUINTIC_BOX
    // The support lies in the ball of radius 2a: only the ray's chord
    // through that ball can weigh, a fraction of the box. Grown by the
    // margin, so the cut is conservative (weights outside are exactly 0).
    float ball = 2.0 * g.spacing + g.margin;
    float du = uv.x - uj;
    float dv = uv.y - x.z;
    float h2 = ball * ball - du * du - dv * dv;
    if (h2 <= 0.0) return;
    float h = sqrt(h2);
    s_lo = max(s_lo, int(ceil((tj - h - g.t0) * g.inv_dt)));
    s_hi = min(s_hi, int(floor((tj + h - g.t0) * g.inv_dt)));
#endif
    for (int s = s_lo; s <= s_hi; ++s) {
        weight += basis_weight(sample_coords(e, uv.x, uv.y, uint(s)), self);
    }
#endif
}

// The gathered image: the sensitivity, or the back-projection of the ratios.
#ifdef SENSITIVITY
layout(set = 0, binding = BINDING_SENSITIVITY, r32f) uniform image3D gathered;
#else
layout(set = 0, binding = BINDING_RATIO, r32f) uniform readonly image3D ratio;
layout(set = 0, binding = BINDING_BACKPROJECTION, r32f) uniform image3D gathered;
// With the collimator response (COLLIMATOR) the gather reads each view's
// ratios blurred per depth plane (glsl/detector_response.comp), mixing the
// point's two planes as the forward pass shared it between them.
layout(set = 0, binding = BINDING_PLANE_PROJECTIONS, r32f) uniform readonly image3D plane_ratios;
#endif

void main() {
    ivec3 self = ivec3(gl_GlobalInvocationID);
    if (any(greaterThanEqual(self, ivec3(g.nx, g.ny, g.nz)))) return;
#ifndef SENSITIVITY
    if (zero_column(self.xy, self.z, 1)) {
        if (pc.accumulate == 0u) imageStore(gathered, self, vec4(0.0));
        return;
    }
#endif
    vec3 x = texel_position(self);

    float acc = 0.0;
    if (VIEW_FRAMES) {
#ifndef MODEL_CHORD
        // A per-view geometry: the point's detector coordinates and depth
        // in each view's frame, and the pixels and samples its support can
        // meet there (every row's own: rows no longer follow z alone).
        for (uint k = pc.angle_begin; k < pc.angle_end; ++k) {
            ViewEntry w = view_table[k];
            vec3 r = x - w.origin.xyz;
            ivec4 f = view_pixels(w, dot(r, w.u_dual.xyz), dot(r, w.v_dual.xyz));
            ivec2 s_range = view_samples(w, dot(r, w.ray.xyz));
            for (int b = f.z; b <= f.w; ++b) {
                for (int a = f.x; a <= f.y; ++a) {
                    vec2 centre = pixel_uv(uint(a), uint(b));
                    float weight = 0.0;
                    for (uint j = 0u; j < g.rays; ++j) {
                        for (uint i = 0u; i < g.rays; ++i) {
                            vec2 uv = sub_ray(centre, i, j);
                            vec3 o = view_ray_origin(w, uv.x, uv.y);
                            for (int s = s_range.x; s <= s_range.y; ++s) {
                                weight += basis_weight(view_sample_coords(w, o, uint(s)), self);
                            }
                        }
                    }
                    if (weight > 0.0) {
#ifdef SENSITIVITY
                        acc += weight;
#else
                        acc += weight * imageLoad(ratio, ivec3(a, b, int(k))).x;
#endif
                    }
                }
            }
        }
#endif
    } else {
        // Detector rows do not depend on the angle.
        // Sub-rays reach up to half a pixel from the pixel centre.
        ivec2 rows = row_range(x.z, x.z);
        int b_lo = rows.x;
        int b_hi = rows.y;
        for (uint k = pc.angle_begin; k < pc.angle_end; ++k) {
            vec4 e = angle_table[k];
#ifdef MODEL_CHORD
            ChordEntry ce = chord_table[k];
            float uj = point_u(e, x);
#else
            ChordEntry ce = 0;
            float uj = x.x * e.x + x.y * e.y;
#endif
            float tj = x.y * e.x - x.x * e.y;
            ivec4 f = footprint(e, uj, uj, tj, tj);
            int a_lo = f.x, a_hi = f.y, s_lo = f.z, s_hi = f.w;
            // The forward pass weighs this point by its transmission in view k.
            float tk = transmission(self, k);
#ifndef SENSITIVITY
            float upper = 0.0;
            int plane = 0;
            if (COLLIMATOR) {
                plane = int(k * collimator_planes() + plane_of(self, e, upper));
            }
#endif
            for (int b = b_lo; b <= b_hi; ++b) {
                for (int a = a_lo; a <= a_hi; ++a) {
                    vec2 centre = pixel_uv(uint(a), uint(b));
                    float weight = 0.0;
                    for (uint j = 0u; j < g.rays; ++j) {
                        for (uint i = 0u; i < g.rays; ++i) {
                            vec2 uv = sub_ray(centre, i, j);
                            add_sub_ray_weight(e, ce, x, uj, tj, ivec2(s_lo, s_hi), uv, self, weight);
                        }
                    }
                    if (weight > 0.0) {
#ifdef SENSITIVITY
                        float c = 1.0;
#else
                        float c;
                        if (COLLIMATOR) {
                            c = (1.0 - upper) * imageLoad(plane_ratios, ivec3(a, b, plane)).x;
                            if (upper > 0.0) c += upper * imageLoad(plane_ratios, ivec3(a, b, plane + 1)).x;
                        } else {
                            c = imageLoad(ratio, ivec3(a, b, int(k))).x;
                        }
#endif
                        acc += weight * c * tk;
                    }
                }
            }
        }
    }
    // Each sub-ray carries 1 / r^2 of its pixel, as in forward.comp.
#ifdef MODEL_CHORD
    float share = 1.0 / float(g.rays * g.rays);
#else
    float share = g.dt / float(g.rays * g.rays);
#endif
#ifdef SENSITIVITY
    // Opposite pairs' firsts (partner_offset > 0) stand for their partners
    // too, whose weights are theirs mirrored: each counts twice (exact).
    if (pc.partner_offset != 0u) share *= 2.0;
#endif
    float value = share * acc;
    // Later angle chunks add to the earlier ones (the recording orders them).
    if (pc.accumulate != 0u) value += imageLoad(gathered, self).x;
    imageStore(gathered, self, vec4(value));
}
