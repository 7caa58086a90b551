#version 450
// The BCC nearest-neighbour back-projection b = A^T c by lattice column:
// one invocation per storage column (i, j) and block of SLICE_BLOCK
// storage slices (both sub-lattices: even slices hold the points
// (i, j, k/2), odd ones (i + 1/2, j + 1/2, (k - 1)/2 + 1/2), in index units).
// On BCC the nearest-neighbour decision is not separable, but its parts
// are: a sample's (x, y) depends only on (u, t, angle) and its height only
// on the row, and every ray lies in a plane z = v, so each sub-lattice's
// z offset is the row's alone along the whole ray. So per sub-ray the
// samples whose (x, y) fall in the column's even or odd square are found
// once, with their squared distances in x and y (held, HERE_CHUNK at a
// time), and each row of the block then computes its z parts once, adds
// them and decides, with the operations of nearest_texel in the same
// order, which point holds each held sample: the row gives the count to
// the even slice and the odd slice its height meets, one ratio load per
// row. The matrix is the per-point gather's (backproject.comp), entry for
// entry.
// With MODEL_CHORD the parts are the chord's: each sub-ray's interval in
// the x and y slabs and the diagonal slabs' in-plane terms, for the even
// and the odd point, once for the block (chord_plane_bcc); each row then
// clips by the z and diagonal slabs of the slices its height meets
// (chord_bcc_at), the same operations as the forward pass's chord_bcc.
// The ratio of a pixel is read once for all the slices of the block.
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "lattice.glsl"
#include "skip.glsl"
#include "transmission.glsl"
#ifdef MODEL_CHORD
#include "chord.glsl"
#endif

// The gathered image: the sensitivity (the ratio 1 everywhere), or the
// back-projection of the ratios.
#ifdef SENSITIVITY
layout(set = 0, binding = BINDING_SENSITIVITY, r32f) uniform image3D gathered;
#else
layout(set = 0, binding = BINDING_RATIO, r32f) uniform readonly image3D ratio;
layout(set = 0, binding = BINDING_BACKPROJECTION, r32f) uniform image3D gathered;
#endif

float acc[SLICE_BLOCK];
#ifndef MODEL_CHORD
// The held samples (sampled model): their squared in-plane distances to
// the column's even and odd point, and which of the two squares they fall
// in (bit 0: the even point's, bit 1: the odd point's).
float here_even_d2[HERE_CHUNK];
float here_odd_d2[HERE_CHUNK];
int here_where[HERE_CHUNK];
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
    int slices = min(SLICE_BLOCK, int(g.nz) - k0);
    // The even and the odd point of the column (their heights do not matter).
    vec3 xe = texel_position(ivec3(id.xy, 0));
    vec3 xo = texel_position(ivec3(id.xy, 1));
    // Rows that can reach the block's live slices.
    ivec2 rows = row_range(texel_position(ivec3(id.xy, live.x)).z,
                           texel_position(ivec3(id.xy, live.y)).z);
    int b_lo = rows.x;
    int b_hi = rows.y;

    for (int kk = 0; kk < SLICE_BLOCK; ++kk) acc[kk] = 0.0;
    for (uint k = pc.angle_begin; k < pc.angle_end; ++k) {
        vec4 e = angle_table[k];
        // The union of the two points' footprints.
#ifdef MODEL_CHORD
        ChordEntry ce = chord_table[k];
        float ue = point_u(e, xe);
        float uo = point_u(e, xo);
#else
        float ue = xe.x * e.x + xe.y * e.y;
        float uo = xo.x * e.x + xo.y * e.y;
#endif
        float te = xe.y * e.x - xe.x * e.y;
        float to = xo.y * e.x - xo.x * e.y;
        ivec4 f = footprint(e, min(ue, uo), max(ue, uo), min(te, to), max(te, to));
        int a_lo = f.x, a_hi = f.y, s_lo = f.z, s_hi = f.w;
        for (int a = a_lo; a <= a_hi; ++a) {
            vec2 column = pixel_uv(uint(a), 0u);
            for (uint i = 0u; i < g.rays; ++i) {
                float u = sub_ray(column, i, 0u).x;
#ifdef MODEL_CHORD
                precise float due = u - ue;
                precise float duo = u - uo;
                ChordPlane pe = chord_plane_bcc(e, ce, due);
                ChordPlane po = chord_plane_bcc(e, ce, duo);
                if (!(pe.hit && pe.t.x < pe.t.y) && !(po.hit && po.t.x < po.t.y)) continue;
                for (int b = b_lo; b <= b_hi; ++b) {
#ifdef SENSITIVITY
                    float c = 1.0;
#else
                    float c = imageLoad(ratio, ivec3(a, b, int(k))).x;
#endif
                    vec2 centre = pixel_uv(uint(a), uint(b));
                    for (uint j = 0u; j < g.rays; ++j) {
                        float v = sub_ray(centre, i, j).y;
                        // The block's slices within a/2 of the height.
                        // (q2 is the whole problem's; kz the slab's.)
                        float q2 = 2.0 * (v - g.origin_z) * g.inv_spacing;
                        float offset = float(g.slice_offset);
                        int kz_lo = max(live.x, int(clamp(ceil(q2 - 1.001) - offset, -1.0, float(g.nz))));
                        int kz_hi = min(live.y, int(clamp(floor(q2 + 1.001) - offset, -1.0, float(g.nz))));
                        for (int kz = kz_lo; kz <= kz_hi; ++kz) {
                            precise float dv = v - texel_position(ivec3(id.xy, kz)).z;
                            float w = chord_bcc_at((kz & 1) == 1 ? po : pe, ce, dv);
                            acc[kz - k0] += w * c * transmission(ivec3(id.xy, kz), k);
                        }
                    }
                }
#else
                // The sub-ray's samples whose (x, y) fall in the column's
                // even or odd square, HERE_CHUNK at a time: their in-plane
                // squared distances, then, per row of the block, which of
                // the two points the height makes nearest (the z parts are
                // the row's alone, the same along the whole ray).
                int s = s_lo;
                while (s <= s_hi) {
                    int held = 0;
                    for (; s <= s_hi && held < HERE_CHUNK; ++s) {
                        // nearest_texel's x and y parts.
                        vec3 q = sample_coords(e, u, 0.0, uint(s));
                        precise vec2 ev = floor(q.xy + 0.5);
                        precise vec2 ov = floor(q.xy);
                        bool even_here = ivec2(ev) == id.xy;
                        bool odd_here = ivec2(ov) == id.xy;
                        if (!even_here && !odd_here) continue;
                        precise vec2 de = q.xy - ev;
                        precise vec2 dd = (q.xy - ov) - 0.5;
                        precise float d2e_xy = de.x * de.x + de.y * de.y;
                        precise float d2o_xy = dd.x * dd.x + dd.y * dd.y;
                        // Stored by constant index (the loop unrolls), so that
                        // the held samples stay in registers.
                        int where = (even_here ? 1 : 0) | (odd_here ? 2 : 0);
                        for (int h = 0; h < HERE_CHUNK; ++h) {
                            if (h == held) {
                                here_even_d2[h] = d2e_xy;
                                here_odd_d2[h] = d2o_xy;
                                here_where[h] = where;
                            }
                        }
                        ++held;
                    }
                    if (held == 0) continue;
                    for (int b = b_lo; b <= b_hi; ++b) {
#ifdef SENSITIVITY
                        float c = 1.0;
#else
                        float c = imageLoad(ratio, ivec3(a, b, int(k))).x;
#endif
                        vec2 centre = pixel_uv(uint(a), uint(b));
                        for (uint j = 0u; j < g.rays; ++j) {
                            vec2 uv = sub_ray(centre, i, j);
                            // sample_coords' height and nearest_texel's z parts.
                            precise float qz = (uv.y - g.origin_z) * g.inv_spacing;
                            BccHeight height = bcc_height(qz);
                            int even_slice = height.even_slice;
                            int odd_slice = height.odd_slice;
                            bool even_live = even_slice >= live.x && even_slice <= live.y;
                            bool odd_live = odd_slice >= live.x && odd_slice <= live.y;
                            if (!even_live && !odd_live) continue;
                            // How many of the held samples this row gives
                            // to the even point, and how many to the odd.
                            int n_even = 0;
                            int n_odd = 0;
                            for (int h = 0; h < HERE_CHUNK; ++h) {
                                if (h >= held) break;
                                precise float d2e = here_even_d2[h] + height.even_z2;
                                precise float d2o = here_odd_d2[h] + height.odd_z2;
                                if (d2e <= d2o) {
                                    n_even += here_where[h] & 1;
                                } else {
                                    n_odd += here_where[h] >> 1;
                                }
                            }
                            float to_even = (n_even > 0 && even_live)
                                ? float(n_even) * (c * transmission(ivec3(id.xy, even_slice), k)) : 0.0;
                            float to_odd = (n_odd > 0 && odd_live)
                                ? float(n_odd) * (c * transmission(ivec3(id.xy, odd_slice), k)) : 0.0;
                            // By constant index, so that acc stays in registers.
                            for (int kk = 0; kk < SLICE_BLOCK; ++kk) {
                                if (kk == even_slice - k0) acc[kk] += to_even;
                                if (kk == odd_slice - k0) acc[kk] += to_odd;
                            }
                        }
                    }
                }
#endif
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
