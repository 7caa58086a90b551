#version 450
// Unmatched, voxel-driven back-projection (Chidlow and Moeller 2003; the
// paper's "smearing"): for every lattice point and angle, the correction
// image is interpolated bilinearly at the point's projection (u_j, v_j)
// (zero outside the detector) and weighted by the cell's mean path length
// per pixel, cell volume / (du dv). It is not the transpose of any forward
// kernel; the dot-product mismatch of such pairs is measured, not assumed.
// With SENSITIVITY the image is 1 everywhere.
#extension GL_GOOGLE_include_directive : require


#include "bindings.glsl"
#include "lattice.glsl"
#include "skip.glsl"
#include "transmission.glsl"

// The gathered image: the sensitivity, or the back-projection of the ratios.
#ifdef SENSITIVITY
layout(set = 0, binding = BINDING_SENSITIVITY, r32f) uniform image3D gathered;
#else
layout(set = 0, binding = BINDING_RATIO, r32f) uniform readonly image3D ratio;
layout(set = 0, binding = BINDING_BACKPROJECTION, r32f) uniform image3D gathered;
#endif

float pixel(uint k, int a, int b) {
    if (a < 0 || b < 0 || a >= int(g.nu) || b >= int(g.nv)) return 0.0;
#ifdef SENSITIVITY
    return 1.0;
#else
    return imageLoad(ratio, ivec3(a, b, int(k))).x;
#endif
}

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
#ifdef LATTICE_CC
    float cell = g.spacing * g.spacing * g.spacing;
#else
    float cell = 0.5 * g.spacing * g.spacing * g.spacing;
#endif
    float weight = cell * g.inv_du * g.inv_dv;
    float fb = (x.z - g.v0) * g.inv_dv;
    int b_global = int(floor(fb));
    float wb = fb - float(b_global);
    // The slab's storage row.
    int b0 = b_global - int(g.row_offset);
    float acc = 0.0;
    if (VIEW_FRAMES) {
        // A per-view geometry: the point's (u, v) in each view's frame, and
        // the path length per pixel of a detector seen at a slant.
        for (uint k = pc.angle_begin; k < pc.angle_end; ++k) {
            ViewEntry w = view_table[k];
            vec3 r = x - w.origin.xyz;
            float fu = (dot(r, w.u_dual.xyz) - g.u0) * g.inv_du;
            float fv = (dot(r, w.v_dual.xyz) - g.v0) * g.inv_dv;
            int a0 = int(floor(fu));
            int bv = int(floor(fv));
            float wa = fu - float(a0);
            float wv = fv - float(bv);
            int b = bv - int(g.row_offset);
            acc += ((1.0 - wv) * ((1.0 - wa) * pixel(k, a0, b) + wa * pixel(k, a0 + 1, b))
                 + wv * ((1.0 - wa) * pixel(k, a0, b + 1) + wa * pixel(k, a0 + 1, b + 1)))
                 * w.ray.w;
        }
    } else {
        for (uint k = pc.angle_begin; k < pc.angle_end; ++k) {
            vec4 e = angle_table[k];
            float fa = (x.x * e.x + x.y * e.y - g.u0) * g.inv_du;
            int a0 = int(floor(fa));
            float wa = fa - float(a0);
            // Attenuation weighs the point in view k as the forward passes do.
            acc += ((1.0 - wb) * ((1.0 - wa) * pixel(k, a0, b0) + wa * pixel(k, a0 + 1, b0))
                 + wb * ((1.0 - wa) * pixel(k, a0, b0 + 1) + wa * pixel(k, a0 + 1, b0 + 1)))
                 * transmission(self, k);
        }
    }
    float value = weight * acc;
    // Later angle chunks add to the earlier ones (the recording orders them).
    if (pc.accumulate != 0u) value += imageLoad(gathered, self).x;
    imageStore(gathered, self, vec4(value));
}
