// Where the current estimate is non-zero, per storage slice: the bounding
// rectangle of the slice's non-zero points (the update keeps it, the host
// for an uploaded volume). A forward ray adds 0 from every cell outside
// it, so the forward passes skip the slices that hold only zeros and clip
// their walks and sample ranges to the rectangles, when pc.skip_zero is
// set (DESIGN section 10: the occupancy bound of the current estimate).
#ifndef VKEM_OCCUPANCY_GLSL
#define VKEM_OCCUPANCY_GLSL

#include "bindings.glsl"

// Slice k's words 4k .. 4k + 3: nx - x_min, x_max + 1, ny - y_min,
// y_max + 1 of its non-zero points' storage indices, all 0 when it has
// none; so each is kept by atomicMax from a cleared buffer
// (src/engine/transfer.rs, slice_bounds, on the host).
layout(std430, set = 0, binding = BINDING_SLICE_OCCUPANCY) readonly buffer SliceOccupancy {
    uint bounds[];
};

// The storage-index rectangle (x_lo, x_hi, y_lo, y_hi) that holds every
// non-zero point of the storage slices [lo, hi] (clamped to the lattice);
// false when they hold none. With the skip off: the whole slice, true.
bool slice_bounds(int lo, int hi, out ivec4 r) {
    if (pc.skip_zero == 0u) {
        r = ivec4(0, int(g.nx) - 1, 0, int(g.ny) - 1);
        return true;
    }
    r = ivec4(int(g.nx), -1, int(g.ny), -1);
    for (int k = max(lo, 0); k <= min(hi, int(g.nz) - 1); ++k) {
        uint x_hi = bounds[4 * k + 1];
        if (x_hi == 0u) continue;
        r.x = min(r.x, int(g.nx) - int(bounds[4 * k]));
        r.y = max(r.y, int(x_hi) - 1);
        r.z = min(r.z, int(g.ny) - int(bounds[4 * k + 2]));
        r.w = max(r.w, int(bounds[4 * k + 3]) - 1);
    }
    return r.y >= 0;
}

// True when the skip is on and the storage slices [lo, hi] (clamped to the
// lattice) hold only zeros.
bool empty_slices(int lo, int hi) {
    ivec4 r;
    return !slice_bounds(lo, hi, r);
}

// The storage slices a nearest-neighbour sub-ray at height v can meet: on
// CC the one its height rounds to, on BCC those within a/2 of it (storage
// slices a/2 apart), each grown by one slice against rounding.
ivec2 ray_slices(float v) {
    float q = (v - g.origin_z) * g.inv_spacing;
    int offset = int(g.slice_offset);
#ifdef LATTICE_CC
    int k = int(floor(q + 0.5)) - offset;
    return ivec2(k - 1, k + 1);
#else
    return ivec2(int(floor(2.0 * q - 2.0)) - offset, int(ceil(2.0 * q + 2.0)) - offset);
#endif
}

// Narrows the sample range [lo, hi] of the ray (e, u) to the samples whose
// nearest point can lie in the storage-index rectangle r: those within
// 1.5 spacings of it in x and y (a point's cell reaches half a spacing, an
// odd BCC point sits half a spacing off its index), one sample more at
// each end against rounding. False when none is left.
bool clip_samples_to(vec4 e, float u, ivec4 r, inout uint lo, inout uint hi) {
    float reach = 1.5 * g.spacing;
    vec2 box_lo = vec2(g.origin_x, g.origin_y) + g.spacing * vec2(r.xz) - reach;
    vec2 box_hi = vec2(g.origin_x, g.origin_y) + g.spacing * vec2(r.yw) + reach;
    // The ray is (u cos - t sin, u sin + t cos) with e = (cos, sin, ...).
    float t_in = -3.0e38;
    float t_out = 3.0e38;
    float px = u * e.x;
    if (abs(e.y) > 1e-6) {
        float t1 = (px - box_hi.x) / e.y;
        float t2 = (px - box_lo.x) / e.y;
        t_in = max(t_in, min(t1, t2));
        t_out = min(t_out, max(t1, t2));
    } else if (px < box_lo.x || px > box_hi.x) {
        return false;
    }
    float py = u * e.y;
    if (abs(e.x) > 1e-6) {
        float t1 = (box_lo.y - py) / e.x;
        float t2 = (box_hi.y - py) / e.x;
        t_in = max(t_in, min(t1, t2));
        t_out = min(t_out, max(t1, t2));
    } else if (py < box_lo.y || py > box_hi.y) {
        return false;
    }
    if (t_in > t_out) return false;
    float flo = floor((t_in - g.t0) * g.inv_dt) - 1.0;
    float fhi = ceil((t_out - g.t0) * g.inv_dt) + 1.0;
    if (flo > float(lo)) lo = uint(flo);
    if (fhi < float(hi)) {
        if (fhi < 0.0) return false;
        hi = uint(fhi);
    }
    return lo <= hi;
}

#endif
