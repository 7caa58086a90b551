#version 450
// Forward projection p = A l: one invocation per ray (a, b, k), marching the
// ray's clipped sample range and summing the basis functions' values there:
// the nearest texel's value (KERNEL_NN) or the kernel-weighted neighbours.
// With MODEL_CHORD (nearest neighbour) it walks the cells the ray crosses
// instead and sums each value times the ray's chord through the cell.
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "lattice.glsl"
#include "kernel.glsl"
#if KERNEL_RADIUS == 0
#include "occupancy.glsl"
#endif
#ifdef MODEL_CHORD
#include "chord.glsl"
#endif

#include "projected.glsl"
layout(set = 0, binding = BINDING_MODEL, r32f) uniform writeonly image3D model;
layout(set = 0, binding = BINDING_MEASURED, r32f) uniform readonly image3D measured;
#include "zero_rays.glsl"
#include "transmission.glsl"
#include "planes.glsl"

// The collimator response (COLLIMATOR): the ray's sum goes to the depth
// planes of the points it meets, each shared between its two planes
// (glsl/include/planes.glsl), into the plane projections; the detector
// chain (glsl/detector_response.comp) then blurs and sums them into the
// model. The planes of this ray not yet stored: plane_current and the one
// after it.
layout(set = 0, binding = BINDING_PLANE_PROJECTIONS, r32f) uniform image3D plane_projections;
float plane_sum0 = 0.0;
float plane_sum1 = 0.0;
int plane_current = -1;
vec4 plane_e;
ivec3 plane_ray;
float plane_scale;

void flush_planes() {
    if (plane_current < 0) return;
    ivec3 c = ivec3(plane_ray.xy, plane_ray.z + plane_current);
    imageStore(plane_projections, c, vec4(imageLoad(plane_projections, c).x + plane_scale * plane_sum0));
    if (collimator_planes() > 1u) {
        c.z += 1;
        imageStore(plane_projections, c,
                   vec4(imageLoad(plane_projections, c).x + plane_scale * plane_sum1));
    }
    plane_sum0 = 0.0;
    plane_sum1 = 0.0;
}

// Point t's contribution to the ray's sum: with the collimator it goes to
// its planes and 0 is returned, else it is returned (x + 0 is x, so the
// plain pair is unchanged to the bit).
// (Conditions on a specialisation constant stay bare: the build's SPIR-V
// reflection does not evaluate operations on them.)
float routed(float value, ivec3 t) {
    if (COLLIMATOR) {
        // Zeros go nowhere, so that cells a skip leaves out (which add 0)
        // change neither the planes' sums nor when they are stored.
        if (value == 0.0) return 0.0;
        float upper;
        int b = int(plane_of(t, plane_e, upper));
        if (b != plane_current) {
            flush_planes();
            plane_current = b;
        }
        plane_sum0 += value * (1.0 - upper);
        plane_sum1 += value * upper;
        return 0.0;
    }
    return value;
}

// Value of sum_j l_j T_k(j) phi(q - t_j) at index coordinates q in view k
// (T = 1 without attenuation).
float interpolate(vec3 q, uint k) {
#if KERNEL_RADIUS == 0
    ivec3 t;
    return nearest_texel(q, t) ? routed(projected_value(t) * transmission(t, k), t) : 0.0;
#else
    ivec3 dims = ivec3(g.nx, g.ny, g.nz);
    float acc = 0.0;
#ifdef LATTICE_CC
    const int sublattices = 1;
#else
    const int sublattices = 2;
#endif
    for (int odd = 0; odd < sublattices; ++odd) {
        // The odd BCC sub-lattice sits at +1/2 and lives in the odd slices.
        float shift = 0.5 * float(odd);
        ivec3 base = ivec3(floor(q - shift)) - (KERNEL_RADIUS - 1);
        for (int z = 0; z < 2 * KERNEL_RADIUS; ++z) {
            for (int y = 0; y < 2 * KERNEL_RADIUS; ++y) {
#ifdef KERNEL_QUINTIC_BOX
                // The support is the rhombic dodecahedron |d_i| + |d_j| < 2:
                // only part of this row of 4 can be inside. The margin keeps
                // the cut conservative against rounding (weights outside are
                // exactly 0 anyway), so the gather, which tests every
                // candidate, still sees the same non-zero weights.
                float dy = abs(q.y - (float(base.y + y) + shift));
                float dz = abs(q.z - (float(base.z + z) + shift));
                float reach = 2.0 + 1e-3 - max(dy, dz);
                if (dy + dz >= 2.0 + 1e-3) continue;
                float cx = q.x - shift;
                int x_lo = max(0, int(ceil(cx - reach)) - base.x);
                int x_hi = min(2 * KERNEL_RADIUS - 1, int(floor(cx + reach)) - base.x);
                for (int x = x_lo; x <= x_hi; ++x) {
#else
                for (int x = 0; x < 2 * KERNEL_RADIUS; ++x) {
#endif
                    ivec3 c = base + ivec3(x, y, z);
                    precise vec3 p = vec3(c) + shift;
                    precise vec3 d = q - p;
                    // Its storage texel (the slab's slice; c is global).
#ifdef LATTICE_CC
                    ivec3 t = c - ivec3(0, 0, int(g.slice_offset));
#else
                    ivec3 t = ivec3(c.x, c.y, 2 * c.z + odd - int(g.slice_offset));
#endif
                    if (all(greaterThanEqual(t, ivec3(0))) && all(lessThan(t, dims))) {
                        acc += routed(kernel_weight(d) * (projected_value(t) * transmission(t, k)), t);
                    }
                }
            }
        }
    }
    return acc;
#endif
}

#ifdef MODEL_CHORD
// Sum of l_j |ray ∩ cell_j| over the cells the sub-ray (u, v) crosses: per
// storage slice its height can meet, the cells along the ray's major axis
// and, for each, the 1 to 3 minor neighbours it can cross; cell_chord
// decides (0 for a candidate the ray misses). Only the cells within the
// slice's occupancy bound are visited: the others hold 0.
float ray_chord_sum(vec4 e, ChordEntry ce, float u, float v, uint k) {
#ifdef LATTICE_CC
    int k_lo = cc_slice(v);
    if (k_lo < 0) return 0.0;
    int k_hi = k_lo;
#else
    // Slices kz a/2 apart; a cell reaches a/2 from its point along z.
    // (q2 is the whole problem's; the slices are the slab's.)
    float q2 = 2.0 * (v - g.origin_z) * g.inv_spacing;
    float offset = float(g.slice_offset);
    int k_lo = int(clamp(ceil(q2 - 1.001) - offset, 0.0, float(g.nz)));
    int k_hi = int(clamp(floor(q2 + 1.001) - offset, -1.0, float(g.nz) - 1.0));
#endif
    bool y_major = chord_y_major(e);
    int n_minor = int(y_major ? g.nx : g.ny);
    float sum = 0.0;
    for (int kz = k_lo; kz <= k_hi; ++kz) {
        ivec4 occupied;
        if (!slice_bounds(kz, kz, occupied)) continue;
#ifdef LATTICE_CC
        float shift = 0.0;
#else
        float shift = 0.5 * float(kz & 1);
#endif
        vec3 line = chord_line(e, u, shift);
        ivec4 walk = chord_walk_bounds(line, y_major, occupied);
        for (int m = walk.x; m <= walk.y; ++m) {
            ivec2 range = chord_minor_range(line, m, n_minor);
            for (int n = max(range.x, walk.z); n <= min(range.y, walk.w); ++n) {
                ivec3 t = y_major ? ivec3(n, m, kz) : ivec3(m, n, kz);
                vec3 x = texel_position(t);
                float w = cell_chord(e, ce, x, point_u(e, x), kz, u, v);
                if (w > 0.0) sum += routed(w * (projected_value(t) * transmission(t, k)), t);
            }
        }
    }
    return sum;
}
#endif

void main() {
    uint a = gl_GlobalInvocationID.x;
    uint b = gl_GlobalInvocationID.y;
    // The dispatch covers the angles [angle_begin, angle_end).
    uint k = pc.angle_begin + gl_GlobalInvocationID.z;
    if (a >= g.nu || b >= g.nv || k >= pc.angle_end) return;
    if (COLLIMATOR) {
        // This ray's planes start at 0 (it alone writes them); each plane's
        // sum is scaled as the datum (the mean of its r x r rays). The
        // plain datum below keeps its own expression, and its bits.
        uint n = collimator_planes();
        plane_ray = ivec3(a, b, k * n);
#ifdef MODEL_CHORD
        plane_scale = 1.0 / float(g.rays * g.rays);
#else
        plane_scale = g.dt / float(g.rays * g.rays);
#endif
        for (uint p = 0u; p < n; ++p) {
            imageStore(plane_projections, ivec3(a, b, k * n + p), vec4(0.0));
        }
    }
    if (measured_zero(a, b, k)) {
        imageStore(model, ivec3(a, b, k), vec4(0.0));
        return;
    }
    vec4 e = angle_table[k];
    plane_e = e;
#ifdef MODEL_CHORD
    ChordEntry ce = chord_table[k];
#endif
    vec2 centre = pixel_uv(a, b);
    float sum = 0.0;
#ifndef MODEL_CHORD
    if (VIEW_FRAMES) {
        // A per-view geometry: the view's frame places the samples in 3D
        // (a ray may cross every slice: no slice skip, no occupancy clip).
        ViewEntry w = view_table[k];
        for (uint j = 0u; j < g.rays; ++j) {
            for (uint i = 0u; i < g.rays; ++i) {
                vec2 uv = sub_ray(centre, i, j);
                vec3 o = view_ray_origin(w, uv.x, uv.y);
                uint lo, hi;
                if (view_sample_range(w, o, lo, hi)) {
                    for (uint s = lo; s <= hi; ++s) {
                        sum += interpolate(view_sample_coords(w, o, s), k);
                    }
                }
            }
        }
        imageStore(model, ivec3(a, b, k), vec4(g.dt * sum / float(g.rays * g.rays)));
        return;
    }
#endif
    for (uint j = 0u; j < g.rays; ++j) {
        for (uint i = 0u; i < g.rays; ++i) {
            vec2 uv = sub_ray(centre, i, j);
#if KERNEL_RADIUS == 0
            // Nothing but zeros on its way: it adds 0.
            ivec2 slices = ray_slices(uv.y);
            ivec4 occupied;
            if (!slice_bounds(slices.x, slices.y, occupied)) continue;
#endif
#ifdef MODEL_CHORD
            sum += ray_chord_sum(e, ce, uv.x, uv.y, k);
#else
            uint lo, hi;
            bool hit = ray_sample_range(e, uv.x, uv.y, lo, hi);
#if KERNEL_RADIUS == 0
            // Its samples outside the occupied rectangles add 0 too.
            hit = hit && clip_samples_to(e, uv.x, occupied, lo, hi);
#endif
            if (hit) {
#if KERNEL_RADIUS == 0 && defined(LATTICE_BCC)
                // The ray's height parts, once for all its samples (each
                // sample's lookup is then nearest_texel's, to the bit; a
                // point not stored adds nothing, as its 0 would).
                BccHeight height = bcc_height(sample_coords(e, uv.x, uv.y, lo).z);
                for (uint s = lo; s <= hi; ++s) {
                    ivec3 t = nearest_bcc_at(sample_coords(e, uv.x, uv.y, s).xy, height);
                    if (texel_stored(t)) sum += routed(projected_value(t) * transmission(t, k), t);
                }
#else
                for (uint s = lo; s <= hi; ++s) {
                    sum += interpolate(sample_coords(e, uv.x, uv.y, s), k);
                }
#endif
            }
#endif
        }
    }
    if (COLLIMATOR) {
        flush_planes();
        return;
    }
#ifdef MODEL_CHORD
    imageStore(model, ivec3(a, b, k), vec4(sum / float(g.rays * g.rays)));
#else
    imageStore(model, ivec3(a, b, k), vec4(g.dt * sum / float(g.rays * g.rays)));
#endif
}
