// The chord model (DESIGN section 11): the length of a ray's chord through a
// Voronoi cell, the cell an intersection of slabs (CC: 3; BCC: 7). Mirrors
// src/model/chord.rs: the same f32 operations in the same order, all
// `precise`, on the same per-angle constants, so that the forward pass, the
// gather and the CPU reference weigh every (ray, cell) pair alike.
#ifndef VKEM_CHORD_GLSL
#define VKEM_CHORD_GLSL

#include "lattice.glsl"

// Per angle (chord::ChordEntry): x (inv_x, inv_y, along_u_a, along_u_b),
// y (inv_a, inv_b, -, -); a reciprocal of 0 marks a slab the rays run
// parallel to.
struct ChordEntry {
    vec4 x;
    vec4 y;
};
layout(std430, set = 0, binding = BINDING_CHORD_TABLE) readonly buffer ChordTable {
    ChordEntry chord_table[];
};

// A point's coordinate along e_u.
float point_u(vec4 e, vec3 x) {
    precise float u = x.x * e.x + x.y * e.y;
    return u;
}

// The slice of a CC ray at height v (nearest-neighbour rounding), -1 when
// it is not stored.
int cc_slice(float v) {
    precise float q = (v - g.origin_z) * g.inv_spacing;
    precise float r = floor(q + 0.5);
    int k = int(r) - int(g.slice_offset);
    return (k >= 0 && k < int(g.nz)) ? k : -1;
}

// Narrows [t.x, t.y] to where -w <= p + r t < w (inv_r = 1 / r; 0: the
// ray is parallel to the slab); false when a parallel slab excludes it.
bool clip_slab(float p, float inv_r, float w, inout vec2 t) {
    if (inv_r == 0.0) return p >= -w && p < w;
    precise float t1 = (-w - p) * inv_r;
    precise float t2 = (w - p) * inv_r;
    t.x = max(t.x, min(t1, t2));
    t.y = min(t.y, max(t1, t2));
    return true;
}

// The chord through the in-plane square of a CC cell, du = the ray's u
// minus the cell centre's, at the angle of table entries e and ce.
float chord_cc(vec4 e, ChordEntry ce, float du) {
    precise float half_side = 0.5 * g.spacing;
    vec4 c = ce.x;
    vec2 t = vec2(-3.0e38, 3.0e38);
    precise float px = du * e.x;
    precise float py = du * e.y;
    // Every slab is applied (no short circuit: fewer branches, the same
    // interval, since min and max are exact).
    bool in_x = clip_slab(px, c.x, half_side, t);
    bool in_y = clip_slab(py, c.y, half_side, t);
    if (!(in_x && in_y)) return 0.0;
    precise float len = max(t.y - t.x, 0.0);
    return len;
}

// The in-plane part of a BCC chord: the ray's interval t in the x and y
// slabs, and the diagonal slabs' in-plane terms (du times their normals'
// components along e_u), for the offset du along e_u; hit is false when a
// parallel slab already excludes the ray. With chord_bcc_at it is
// chord_bcc: the interval only narrows by min and max, which are exact,
// so splitting the slabs changes no bit.
struct ChordPlane {
    vec2 t;
    float pa;
    float pb;
    bool hit;
};

ChordPlane chord_plane_bcc(vec4 e, ChordEntry ce, float du) {
    precise float half_side = 0.5 * g.spacing;
    ChordPlane p;
    p.t = vec2(-3.0e38, 3.0e38);
    precise float px = du * e.x;
    precise float py = du * e.y;
    precise float pa = du * ce.x.z;
    precise float pb = du * ce.x.w;
    p.pa = pa;
    p.pb = pb;
    bool in_x = clip_slab(px, ce.x.x, half_side, p.t);
    bool in_y = clip_slab(py, ce.x.y, half_side, p.t);
    p.hit = in_x && in_y;
    return p;
}

// The chord of a BCC cell from its in-plane part, for the height offset dv
// of the ray above the cell's point: the z slab and the four diagonal ones.
float chord_bcc_at(ChordPlane p, ChordEntry ce, float dv) {
    precise float half_side = 0.5 * g.spacing;
    precise float diagonal = 0.75 * g.spacing;
    bool in_z = dv >= -half_side && dv < half_side;
    vec2 t = p.t;
    precise float pa_plus = p.pa + dv;
    precise float pa_minus = p.pa - dv;
    precise float pb_plus = p.pb + dv;
    precise float pb_minus = p.pb - dv;
    bool in_a = clip_slab(pa_plus, ce.y.x, diagonal, t);
    in_a = clip_slab(pa_minus, ce.y.x, diagonal, t) && in_a;
    bool in_b = clip_slab(pb_plus, ce.y.y, diagonal, t);
    in_b = clip_slab(pb_minus, ce.y.y, diagonal, t) && in_b;
    precise float len = max(t.y - t.x, 0.0);
    return (p.hit && in_z && in_a && in_b) ? len : 0.0;
}

// The chord through a BCC cell (truncated octahedron) offset (du, dv) from
// the ray on the detector.
float chord_bcc(vec4 e, ChordEntry ce, float du, float dv) {
    return chord_bcc_at(chord_plane_bcc(e, ce, du), ce, dv);
}

// The chord of the sub-ray (u, v) through the cell of the point at x
// (stored in slice `slice`, coordinate u_x along e_u) at the angle of
// table entries e and ce (chord_table[k], loaded once per angle).
float cell_chord(vec4 e, ChordEntry ce, vec3 x, float u_x, int slice, float u, float v) {
    precise float du = u - u_x;
#ifdef LATTICE_CC
    return cc_slice(v) == slice ? chord_cc(e, ce, du) : 0.0;
#else
    precise float dv = v - x.z;
    return chord_bcc(e, ce, du, dv);
#endif
}

// The cell traversal of a ray in one storage slice whose points sit at
// integer index coordinates + shift in x and y: the ray runs mostly along
// its major axis (y when |cos| >= |sin|), and for each major index m the
// minor indices it can cross. The line is minor = x + (major - y) * z.
bool chord_y_major(vec4 e) {
    return abs(e.x) >= abs(e.y);
}

vec3 chord_line(vec4 e, float u, float shift) {
    float qx = (u * e.x - g.origin_x) * g.inv_spacing - shift;
    float qy = (u * e.y - g.origin_y) * g.inv_spacing - shift;
    // Direction (-sin, cos).
    return chord_y_major(e) ? vec3(qx, qy, -e.y / e.x) : vec3(qy, qx, -e.x / e.y);
}

// The minor indices [x, y] (clamped to [0, n_minor - 1]) whose cells the
// line can cross while its major coordinate is in [m - 1/2, m + 1/2]; the
// slack covers the f32 rounding of the line (its cells outside get a zero
// chord).
ivec2 chord_minor_range(vec3 line, int m, int n_minor) {
    float a = line.x + (float(m) - 0.5 - line.y) * line.z;
    float b = line.x + (float(m) + 0.5 - line.y) * line.z;
    const float slack = 4e-3;
    // Clamped as floats first: a line far outside must not overflow int().
    float lo = clamp(floor(min(a, b) + 0.5 - slack), 0.0, float(n_minor));
    float hi = clamp(floor(max(a, b) + 0.5 + slack), -1.0, float(n_minor - 1));
    return ivec2(int(lo), int(hi));
}

// The walk of the line clipped to the storage-index rectangle r (x_lo,
// x_hi, y_lo, y_hi) outside which every cell holds 0 (occupancy.glsl):
// the major indices [x, y] whose cells within r it can cross (empty when
// x > y), and r's minor range [z, w]. Two cells of slack along the minor
// axis (the slope is at most 1) keep the cut conservative; cell_chord
// decides the candidates.
ivec4 chord_walk_bounds(vec3 line, bool y_major, ivec4 r) {
    ivec2 major = y_major ? r.zw : r.xy;
    ivec2 minor = y_major ? r.xy : r.zw;
    float lo_minor = float(minor.x) - 2.0;
    float hi_minor = float(minor.y) + 2.0;
    if (abs(line.z) > 1e-6) {
        float a = line.y + (lo_minor - line.x) / line.z;
        float b = line.y + (hi_minor - line.x) / line.z;
        float lo = clamp(floor(min(a, b)), float(major.x), float(major.y) + 1.0);
        float hi = clamp(ceil(max(a, b)), float(major.x) - 1.0, float(major.y));
        major = ivec2(int(lo), int(hi));
    } else if (line.x < lo_minor || line.x > hi_minor) {
        major = ivec2(0, -1);
    }
    return ivec4(major, minor);
}

#endif
