#version 450
// The first half of the CC nearest-neighbour gather (gather_binned.comp):
// the correction ratios of each angle and pixel column summed over the
// detector rows whose sub-rays fall in each lattice slice,
//   binned[k][a][angle] = sum_b m(b, k) c[angle][b][a],
//   m(b, k) = #{sub-rays j of row b : round(qz) = k}.
// On CC the nearest-neighbour decision is separable: a sample's slice
// depends only on its row's height v, its column (i, j) only on (u, t, angle).
// qz is computed by the same operations as sample_coords, so the decision
// is the forward pass's own. One invocation per (pixel column a, slice k,
// angle).
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "lattice.glsl"

// With SENSITIVITY the ratio is 1 everywhere (for s = A^T 1).
#ifndef SENSITIVITY
layout(set = 0, binding = BINDING_RATIO, r32f) uniform readonly image3D ratio;
#endif
layout(set = 0, binding = BINDING_BINNED_RATIO, r32f) uniform writeonly image3D binned;

void main() {
    // The dispatch covers the angles [angle_begin, angle_end).
    ivec3 id = ivec3(gl_GlobalInvocationID) + ivec3(0, 0, int(pc.angle_begin));
    if (id.x >= int(g.nu) || id.y >= int(g.nz) || id.z >= int(pc.angle_end)) return;
    // The slice's height in the whole problem (id.y is the slab's slice).
    int slice = id.y + int(g.slice_offset);
    float z = g.origin_z + g.spacing * float(slice);
    ivec2 rows = row_range(z, z);
    int b_lo = rows.x;
    int b_hi = rows.y;
    float acc = 0.0;
    for (int b = b_lo; b <= b_hi; ++b) {
        vec2 centre = pixel_uv(uint(id.x), uint(b));
        float m = 0.0;
        for (uint j = 0u; j < g.rays; ++j) {
            // The row's height does not depend on the sub-ray's u.
            vec2 uv = sub_ray(centre, 0u, j);
            precise float qz = (uv.y - g.origin_z) * g.inv_spacing;
            precise float r = floor(qz + 0.5);
            if (int(r) == slice) m += 1.0;
        }
#ifdef SENSITIVITY
        acc += m;
#else
        if (m > 0.0) acc += m * imageLoad(ratio, ivec3(id.x, b, id.z)).x;
#endif
    }
    imageStore(binned, id, vec4(acc));
}
