// Ray-sample placement shared by every pass (DESIGN section 3).
// Mirrors src/model/geometry.rs (Sampling): the same f32 operations in the same
// order, all `precise`, so that the forward and back-projection (and the CPU
// reference) place every sample at the same bits.
#ifndef VKEM_SAMPLING_GLSL
#define VKEM_SAMPLING_GLSL

#include "bindings.glsl"

layout(std140, set = 0, binding = BINDING_SAMPLING_CONSTANTS) uniform SamplingConstants {
    uint nu, nv, n_angles, n_samples;
    uint nx, ny, nz, rays;
    float du, dv, u0, v0;
    float dt, t0, inv_du, inv_dv;
    float inv_dt, margin, cell_half_v, spacing;
    float origin_x, origin_y, origin_z, inv_spacing;
    float box_lo_x, box_lo_y, box_lo_z, sub_du;
    float box_hi_x, box_hi_y, box_hi_z, sub_dv;
    // A slab's place in the whole problem (0 for the whole problem): every
    // position comes from global indices, every storage index is the
    // slab's own (src/model/geometry.rs, SamplingConstants).
    uint row_offset, slice_offset, owned_row_lo, owned_row_hi;
    uint owned_slice_lo, owned_slice_hi, slab_pad0, slab_pad1;
} g;

// Whether the slab's own rows hold detector row b, and its own slices
// storage slice k (storage indices): only theirs count in the sums.
bool owned_row(int b) {
    return b >= int(g.owned_row_lo) && b < int(g.owned_row_hi);
}
bool owned_slice(int k) {
    return k >= int(g.owned_slice_lo) && k < int(g.owned_slice_hi);
}

// Per angle: (cos, sin, cell half-extent along e_u, along e_d).
layout(std430, set = 0, binding = BINDING_ANGLE_TABLE) readonly buffer AngleTable {
    vec4 angle_table[];
};

// The samples [lo, hi] of the global grid that cover [t_in, t_out],
// conservatively; false when none does (Sampling::samples_between).
bool samples_between(float t_in, float t_out, out uint lo, out uint hi) {
    lo = 1u;
    hi = 0u;
    if (t_in > t_out) return false;
    float flo = max(floor((t_in - g.t0) * g.inv_dt), 0.0);
    float fhi = min(ceil((t_out - g.t0) * g.inv_dt), float(g.n_samples) - 1.0);
    if (flo > fhi) return false;
    lo = uint(flo);
    hi = uint(fhi);
    return true;
}

// Per view of a per-view geometry (VIEW_FRAMES; src/model/angles.rs,
// ViewEntry): sample s of the ray through (u, v) sits at origin + u u_axis +
// v v_axis + t_s ray, the axes across the ray; the duals give a point's
// (u, v); the w components are the basis function's reach along u, v and
// t and the pixels per unit area across the rays.
struct ViewEntry {
    vec4 origin;   // w: reach along u
    vec4 u_axis;   // w: reach along v
    vec4 v_axis;   // w: reach along t
    vec4 ray;      // w: 1 / |u_axis x v_axis|
    vec4 u_dual;
    vec4 v_dual;
};

layout(std430, set = 0, binding = BINDING_VIEW_TABLE) readonly buffer ViewTable {
    ViewEntry view_table[];
};

// The point at t = 0 of the ray through (u, v) of view w: every sample of
// the ray is o + t ray (view_ray_origin in src/model/geometry.rs).
vec3 view_ray_origin(ViewEntry w, float u, float v) {
    precise vec3 o = w.origin.xyz + u * w.u_axis.xyz + v * w.v_axis.xyz;
    return o;
}

// Lattice index coordinates of sample s of the ray of view w whose point
// at t = 0 is o (Sampling::sample_coords with views).
vec3 view_sample_coords(ViewEntry w, vec3 o, uint s) {
    precise float t = float(s) * g.dt + g.t0;
    precise vec3 x = o + t * w.ray.xyz;
    precise vec3 q = (x - vec3(g.origin_x, g.origin_y, g.origin_z)) * g.inv_spacing;
    return q;
}

// ray_sample_range for the ray of view w whose point at t = 0 is o:
// clipped to the support box on all three axes (Sampling::view_sample_range).
bool view_sample_range(ViewEntry w, vec3 o, out uint lo, out uint hi) {
    lo = 1u;
    hi = 0u;
    float m = g.margin;
    vec3 box_lo = vec3(g.box_lo_x, g.box_lo_y, g.box_lo_z) - m;
    vec3 box_hi = vec3(g.box_hi_x, g.box_hi_y, g.box_hi_z) + m;
    float t_in = -3.0e38;
    float t_out = 3.0e38;
    for (int i = 0; i < 3; ++i) {
        float d = w.ray[i];
        if (abs(d) > 1e-6) {
            float t1 = (box_lo[i] - o[i]) / d;
            float t2 = (box_hi[i] - o[i]) / d;
            t_in = max(t_in, min(t1, t2));
            t_out = min(t_out, max(t1, t2));
        } else if (o[i] < box_lo[i] || o[i] > box_hi[i]) {
            return false;
        }
    }
    return samples_between(t_in, t_out, lo, hi);
}

// The pixel columns [x, y] and detector rows [z, w] (storage indices)
// whose sub-rays can meet the support of the basis function at detector
// coordinates (pu, pv) of view w; sub-rays reach half a pixel from the
// pixel centre.
ivec4 view_pixels(ViewEntry w, float pu, float pv) {
    float ru = w.origin.w + (g.rays > 1u ? 0.5 * g.du : 0.0);
    float rv = w.u_axis.w + (g.rays > 1u ? 0.5 * g.dv : 0.0);
    int offset = int(g.row_offset);
    return ivec4(max(0, int(ceil((pu - ru - g.u0) * g.inv_du))),
                 min(int(g.nu) - 1, int(floor((pu + ru - g.u0) * g.inv_du))),
                 max(0, int(ceil((pv - rv - g.v0) * g.inv_dv)) - offset),
                 min(int(g.nv) - 1, int(floor((pv + rv - g.v0) * g.inv_dv)) - offset));
}

// The ray samples [x, y] that can meet the support of the basis function
// at position pt along the rays of view w.
ivec2 view_samples(ViewEntry w, float pt) {
    float rt = w.v_axis.w;
    return ivec2(max(0, int(ceil((pt - rt - g.t0) * g.inv_dt))),
                 min(int(g.n_samples) - 1, int(floor((pt + rt - g.t0) * g.inv_dt))));
}

// Detector coordinates of pixel (a, b).
vec2 pixel_uv(uint a, uint b) {
    precise float u = float(a) * g.du + g.u0;
    precise float v = float(b + g.row_offset) * g.dv + g.v0;
    return vec2(u, v);
}

// Centre of sub-ray (i, j) of the pixel centred at uv (r x r sub-rays;
// r = 1 gives uv itself, exactly). Mirrors Sampling::sub_rays.
vec2 sub_ray(vec2 uv, uint i, uint j) {
    precise float ou = (float(i) + 0.5) * g.sub_du - 0.5 * g.du;
    precise float ov = (float(j) + 0.5) * g.sub_dv - 0.5 * g.dv;
    precise float u = uv.x + ou;
    precise float v = uv.y + ov;
    return vec2(u, v);
}

// Lattice index coordinates of sample s on the ray through (u, v) at the
// angle whose table entry is e.
vec3 sample_coords(vec4 e, float u, float v, uint s) {
    precise float t = float(s) * g.dt + g.t0;
    precise float x = u * e.x - t * e.y;
    precise float y = u * e.y + t * e.x;
    precise float qx = (x - g.origin_x) * g.inv_spacing;
    precise float qy = (y - g.origin_y) * g.inv_spacing;
    precise float qz = (v - g.origin_z) * g.inv_spacing;
    return vec3(qx, qy, qz);
}

// Conservative range [lo, hi] of the samples of ray (e, u, v) that can lie
// in the lattice's support box; false when the ray misses it.
bool ray_sample_range(vec4 e, float u, float v, out uint lo, out uint hi) {
    lo = 1u;
    hi = 0u;
    float m = g.margin;
    if (v < g.box_lo_z - m || v > g.box_hi_z + m) return false;
    float t_in = -3.0e38;
    float t_out = 3.0e38;
    float px = u * e.x;
    if (abs(e.y) > 1e-6) {
        float t1 = (px - (g.box_hi_x + m)) / e.y;
        float t2 = (px - (g.box_lo_x - m)) / e.y;
        t_in = max(t_in, min(t1, t2));
        t_out = min(t_out, max(t1, t2));
    } else if (px < g.box_lo_x - m || px > g.box_hi_x + m) {
        return false;
    }
    float py = u * e.y;
    if (abs(e.x) > 1e-6) {
        float t1 = (g.box_lo_y - m - py) / e.x;
        float t2 = (g.box_hi_y + m - py) / e.x;
        t_in = max(t_in, min(t1, t2));
        t_out = min(t_out, max(t1, t2));
    } else if (py < g.box_lo_y - m || py > g.box_hi_y + m) {
        return false;
    }
    return samples_between(t_in, t_out, lo, hi);
}

// The detector rows [x, y] (storage indices) whose sub-rays can meet a
// cell (half-extent cell_half_v along z, grown by the margin) centred at a
// height in [z_lo, z_hi]; sub-rays reach half a pixel from the pixel centre.
ivec2 row_range(float z_lo, float z_hi) {
    float reach = g.cell_half_v + g.margin + (g.rays > 1u ? 0.5 * g.dv : 0.0);
    int offset = int(g.row_offset);
    return ivec2(max(0, int(ceil((z_lo - reach - g.v0) * g.inv_dv)) - offset),
                 min(int(g.nv) - 1, int(floor((z_hi + reach - g.v0) * g.inv_dv)) - offset));
}

// The pixel columns [x, y] and ray samples [z, w] that can meet a cell
// centred at u in [u_lo, u_hi] along e_u and t in [t_lo, t_hi] along e_d,
// at the angle whose table entry is e (half-extents e.z and e.w, grown by
// the margin; sub-rays reach half a pixel from the pixel centre).
ivec4 footprint(vec4 e, float u_lo, float u_hi, float t_lo, float t_hi) {
    float reach = g.margin + (g.rays > 1u ? 0.5 * g.du : 0.0);
    return ivec4(max(0, int(ceil((u_lo - e.z - reach - g.u0) * g.inv_du))),
                 min(int(g.nu) - 1, int(floor((u_hi + e.z + reach - g.u0) * g.inv_du))),
                 max(0, int(ceil((t_lo - e.w - g.margin - g.t0) * g.inv_dt))),
                 min(int(g.n_samples) - 1, int(floor((t_hi + e.w + g.margin - g.t0) * g.inv_dt))));
}

#endif
