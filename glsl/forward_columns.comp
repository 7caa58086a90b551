#version 450
// CC nearest-neighbour forward projection p = A l in column form: one
// invocation per pixel column a, angle and block of ROW_BLOCK detector rows
// (table.rs). On CC a sample's lattice column (i, j) depends only on
// (u, t, angle) and its slice only on the row's height v, so the samples of
// one pixel column are placed and rounded once for all the rows of the
// block, and each row adds its slice's value. The placement, the clip and the
// rounding are forward.comp's (sample_coords, ray_sample_range,
// nearest_texel), so the matrix is the same, entry for entry; only the f32
// summation order differs.
// With MODEL_CHORD the in-plane pattern is the cells the pixel column's ray
// crosses in a slice, each weighed by its chord (chord.glsl, as
// forward.comp's), and a row's slice is cc_slice's.
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "lattice.glsl"
#include "occupancy.glsl"
#ifdef MODEL_CHORD
#include "chord.glsl"
#define ROW_SLICE cc_slice
#else
#define ROW_SLICE slice_of
#endif

#include "projected.glsl"
layout(set = 0, binding = BINDING_MODEL, r32f) uniform writeonly image3D model;
layout(set = 0, binding = BINDING_MEASURED, r32f) uniform readonly image3D measured;
#include "zero_rays.glsl"
#include "transmission.glsl"

float acc[ROW_BLOCK];
// With one ray per pixel, the slice of each row of the block (-1: none).
int slice_of_row[ROW_BLOCK];

// The slice of the sub-ray of height v, as sample_coords and
// nearest_texel decide it, and ray_sample_range's test of the height
// (-1 when the sub-ray is clipped or its slice is not stored).
int slice_of(float v) {
    if (v < g.box_lo_z - g.margin || v > g.box_hi_z + g.margin) return -1;
    precise float qz = (v - g.origin_z) * g.inv_spacing;
    precise float r = floor(qz + 0.5);
    int k = int(r) - int(g.slice_offset);
    return (k >= 0 && k < int(g.nz)) ? k : -1;
}

// The value of lattice point t, weighed by its transmission in view angle.
float attenuated(ivec3 t, uint angle) {
    return projected_value(t) * transmission(t, angle);
}

// Adds lattice column `cell`, weighed by w (1 per sample; a chord), to
// every row of the block in view `angle`.
void add_column(ivec2 cell, uint a, int b0, float w, uint angle) {
    if (g.rays == 1u) {
        for (int rr = 0; rr < ROW_BLOCK; ++rr) {
            int k = slice_of_row[rr];
            if (k >= 0) acc[rr] += w * attenuated(ivec3(cell, k), angle);
        }
        return;
    }
    for (int rr = 0; rr < ROW_BLOCK; ++rr) {
        if (b0 + rr >= int(g.nv)) break;
        vec2 centre = pixel_uv(a, uint(b0 + rr));
        for (uint j = 0u; j < g.rays; ++j) {
            int k = ROW_SLICE(sub_ray(centre, 0u, j).y);
            if (k >= 0 && !empty_slices(k, k)) acc[rr] += w * attenuated(ivec3(cell, k), angle);
        }
    }
}

void main() {
    uint a = gl_GlobalInvocationID.x;
    int b0 = int(gl_GlobalInvocationID.y) * ROW_BLOCK;
    // The dispatch covers the angles [angle_begin, angle_end).
    uint k = pc.angle_begin + gl_GlobalInvocationID.z;
    if (a >= g.nu || b0 >= int(g.nv) || k >= pc.angle_end) return;
    int rows = min(ROW_BLOCK, int(g.nv) - b0);
    vec4 e = angle_table[k];
    for (int rr = 0; rr < ROW_BLOCK; ++rr) {
        acc[rr] = 0.0;
        slice_of_row[rr] = rr < rows ? ROW_SLICE(sub_ray(pixel_uv(a, uint(b0 + rr)), 0u, 0u).y) : -1;
        // A row whose slice holds only zeros adds nothing.
        if (slice_of_row[rr] >= 0 && empty_slices(slice_of_row[rr], slice_of_row[rr])) {
            slice_of_row[rr] = -1;
        }
    }
    // The slices the block's sub-rays can meet, and the rectangle that
    // holds their non-zero points: the walk stays inside it, and a block
    // whose slices are all empty projects to 0 (in the model image; rows
    // skipped for their 0 measurement hold 0 too, as forward.comp's).
    vec2 first = sub_ray(pixel_uv(a, uint(b0)), 0u, 0u);
    vec2 last = sub_ray(pixel_uv(a, uint(b0 + rows - 1)), 0u, g.rays - 1u);
    int k_first = int(floor((first.y - g.origin_z) * g.inv_spacing + 0.5)) - int(g.slice_offset);
    int k_last = int(floor((last.y - g.origin_z) * g.inv_spacing + 0.5)) - int(g.slice_offset);
    // Rows that measured 0 need no projection: a block of them is skipped.
    bool measured_row = false;
    for (int rr = 0; rr < rows; ++rr) measured_row = measured_row || !measured_zero(a, uint(b0 + rr), k);
    ivec4 occupied;
    bool any_row = measured_row && slice_bounds(min(k_first, k_last) - 1, max(k_first, k_last) + 1, occupied);
    if (g.rays == 1u) {
        bool row = false;
        for (int rr = 0; rr < ROW_BLOCK; ++rr) row = row || slice_of_row[rr] >= 0;
        any_row = any_row && row;
    }
    if (!any_row) {
        for (int rr = 0; rr < rows; ++rr) imageStore(model, ivec3(a, b0 + rr, k), vec4(0.0));
        return;
    }
    vec2 centre = pixel_uv(a, 0u);
    for (uint i = 0u; i < g.rays; ++i) {
        float u = sub_ray(centre, i, 0u).x;
#ifdef MODEL_CHORD
        ChordEntry ce = chord_table[k];
        bool y_major = chord_y_major(e);
        int n_minor = int(y_major ? g.nx : g.ny);
        vec3 line = chord_line(e, u, 0.0);
        ivec4 walk = chord_walk_bounds(line, y_major, occupied);
        for (int m = walk.x; m <= walk.y; ++m) {
            ivec2 range = chord_minor_range(line, m, n_minor);
            for (int n = max(range.x, walk.z); n <= min(range.y, walk.w); ++n) {
                ivec2 cell = y_major ? ivec2(n, m) : ivec2(m, n);
                precise float du = u - point_u(e, texel_position(ivec3(cell, 0)));
                float w = chord_cc(e, ce, du);
                if (w > 0.0) add_column(cell, a, b0, w, k);
            }
        }
#else
        uint lo, hi;
        // The clip in t depends on u only; a height inside the box passes
        // its z test, which slice_of makes per row.
        if (!ray_sample_range(e, u, g.box_lo_z, lo, hi)) continue;
        // Samples outside the block's occupied rectangle add 0.
        if (!clip_samples_to(e, u, occupied, lo, hi)) continue;
        for (uint s = lo; s <= hi; ++s) {
            vec3 q = sample_coords(e, u, 0.0, s);
            precise vec2 r = floor(q.xy + 0.5);
            ivec2 cell = ivec2(r);
            if (all(greaterThanEqual(cell, ivec2(0))) && all(lessThan(cell, ivec2(g.nx, g.ny)))) {
                add_column(cell, a, b0, 1.0, k);
            }
        }
#endif
    }
    // The datum is the mean of its r x r rays.
#ifdef MODEL_CHORD
    float scale = 1.0;
#else
    float scale = g.dt;
#endif
    for (int rr = 0; rr < rows; ++rr) {
        imageStore(model, ivec3(a, b0 + rr, k), vec4(scale * acc[rr] / float(g.rays * g.rays)));
    }
}
