#version 450
// The BCC nearest-neighbour back-projection b = A^T c by lattice column:
// one invocation per storage column (i, j) and block of SLICE_BLOCK
// storage slices (both sub-lattices: even slices hold the points
// (i, j, k/2), odd ones (i + 1/2, j + 1/2, (k - 1)/2 + 1/2), in index units).
// On BCC the nearest-neighbour decision is not separable, but its parts
// are: a sample's (x, y) depends only on (u, t, angle) and its height only
// on the row. So each sample's (x, y), its two candidate columns and their
// squared distances in x and y are computed once for the whole block, and
// each row then adds its z parts and decides, with the operations of
// nearest_texel in the same order, which point holds the sample. The
// matrix is the per-point gather's (backproject.comp), entry for entry.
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
                        float q2 = 2.0 * (v - g.origin_z) * g.inv_spacing;
                        int kz_lo = max(live.x, int(clamp(ceil(q2 - 1.001), -1.0, float(g.nz))));
                        int kz_hi = min(live.y, int(clamp(floor(q2 + 1.001), -1.0, float(g.nz))));
                        for (int kz = kz_lo; kz <= kz_hi; ++kz) {
                            precise float dv = v - texel_position(ivec3(id.xy, kz)).z;
                            float w = chord_bcc_at((kz & 1) == 1 ? po : pe, ce, dv);
                            acc[kz - k0] += w * c * transmission(ivec3(id.xy, kz), k);
                        }
                    }
                }
#else
                for (int s = s_lo; s <= s_hi; ++s) {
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
                    for (int b = b_lo; b <= b_hi; ++b) {
                        vec2 centre = pixel_uv(uint(a), uint(b));
                        for (uint j = 0u; j < g.rays; ++j) {
                            vec2 uv = sub_ray(centre, i, j);
                            // sample_coords' height and nearest_texel's z parts.
                            precise float qz = (uv.y - g.origin_z) * g.inv_spacing;
                            precise float ez = floor(qz + 0.5);
                            precise float oz = floor(qz);
                            precise float dez = qz - ez;
                            precise float ddz = (qz - oz) - 0.5;
                            precise float d2e = d2e_xy + dez * dez;
                            precise float d2o = d2o_xy + ddz * ddz;
                            int slice;
                            if (d2e <= d2o) {
                                if (!even_here) continue;
                                slice = 2 * int(ez);
                            } else {
                                if (!odd_here) continue;
                                slice = 2 * int(oz) + 1;
                            }
                            if (slice < live.x || slice > live.y) continue;
                            int kk = slice - k0;
#ifdef SENSITIVITY
                            float c = 1.0;
#else
                            float c = imageLoad(ratio, ivec3(a, b, int(k))).x;
#endif
                            acc[kk] += c * transmission(ivec3(id.xy, slice), k);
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
