#version 450
// The CC nearest-neighbour back-projection b = A^T c over slice-binned
// corrections (bin_rows.comp): one invocation per lattice column (i, j) and
// block of SLICE_BLOCK slices (table.rs). Per angle it counts, for each pixel column
// a of the column's footprint, the samples n_a whose (x, y) round to (i, j)
// (sample_coords and the rounding of nearest_texel, so the forward pass's
// own decisions), once for the whole block, then adds n_a binned[k][a] to
// every slice k of the block. The matrix is the per-point gather's
// (backproject.comp) entry for entry: a_ij = dt / r^2 n_a m(b, k).
// With MODEL_CHORD, dt n_a is instead the sum of the chords of pixel column
// a's sub-rays through the column's in-plane square (chord.glsl, as the
// forward pass's): a_ij = 1 / r^2 chords_a m(b, k).
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "lattice.glsl"
#include "skip.glsl"
#include "transmission.glsl"
#ifdef MODEL_CHORD
#include "chord.glsl"
#endif

layout(set = 0, binding = BINDING_BINNED_RATIO, r32f) uniform readonly image3D binned;
// The gathered image: the sensitivity (from binned ones), or the
// back-projection of the ratios.
#ifdef SENSITIVITY
layout(set = 0, binding = BINDING_SENSITIVITY, r32f) uniform image3D gathered;
#else
layout(set = 0, binding = BINDING_BACKPROJECTION, r32f) uniform image3D gathered;
#endif

void main() {
    ivec3 id = ivec3(gl_GlobalInvocationID);
    int k0 = id.z * SLICE_BLOCK;
    if (id.x >= int(g.nx) || id.y >= int(g.ny) || k0 >= int(g.nz)) return;
#ifndef SENSITIVITY
    // Only the block's slices from its first to its last non-zero point
    // need a back-projection (the others get 0); a column of zeros none.
    ivec2 live = live_slices(id.xy, k0, min(SLICE_BLOCK, int(g.nz) - k0));
    if (live.x > live.y) {
        if (pc.accumulate == 0u) {
            for (int kk = k0; kk < min(k0 + SLICE_BLOCK, int(g.nz)); ++kk) {
                imageStore(gathered, ivec3(id.xy, kk), vec4(0.0));
            }
        }
        return;
    }
#else
    ivec2 live = ivec2(k0, min(k0 + SLICE_BLOCK, int(g.nz)) - 1);
#endif
    vec3 x = texel_position(ivec3(id.xy, 0));
    int slices = min(SLICE_BLOCK, int(g.nz) - k0);

    float acc[SLICE_BLOCK];
    for (int kk = 0; kk < SLICE_BLOCK; ++kk) acc[kk] = 0.0;
    for (uint k = pc.angle_begin; k < pc.angle_end; ++k) {
        vec4 e = angle_table[k];
#ifdef MODEL_CHORD
        ChordEntry ce = chord_table[k];
        float uj = point_u(e, x);
#else
        float uj = x.x * e.x + x.y * e.y;
#endif
        float tj = x.y * e.x - x.x * e.y;
        ivec4 f = footprint(e, uj, uj, tj, tj);
        int a_lo = f.x, a_hi = f.y, s_lo = f.z, s_hi = f.w;
        for (int a = a_lo; a <= a_hi; ++a) {
            // A pixel column's u does not depend on the row.
            vec2 centre = pixel_uv(uint(a), 0u);
            float n = 0.0;
            for (uint i = 0u; i < g.rays; ++i) {
                vec2 uv = sub_ray(centre, i, 0u);
#ifdef MODEL_CHORD
                precise float du = uv.x - uj;
                n += chord_cc(e, ce, du);
#else
                for (int s = s_lo; s <= s_hi; ++s) {
                    vec3 q = sample_coords(e, uv.x, uv.y, uint(s));
                    precise vec2 r = floor(q.xy + 0.5);
                    if (ivec2(r) == id.xy) n += 1.0;
                }
#endif
            }
            if (n > 0.0) {
                for (int kk = 0; kk < SLICE_BLOCK; ++kk) {
                    if (k0 + kk >= live.x && k0 + kk <= live.y) {
                        acc[kk] += n * imageLoad(binned, ivec3(a, k0 + kk, int(k))).x
                                 * transmission(ivec3(id.xy, k0 + kk), k);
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
    for (int kk = 0; kk < slices; ++kk) {
        ivec3 self = ivec3(id.xy, k0 + kk);
        float value = share * acc[kk];
        // Later angle chunks add to the earlier ones (the recording orders them).
        if (pc.accumulate != 0u) value += imageLoad(gathered, self).x;
        imageStore(gathered, self, vec4(value));
    }
}
