#version 450
// The transmission table of attenuation (DESIGN section 12): for every
// lattice point j and engine angle k of the dispatch's range,
//   T_k(j) = exp(-h sum_m mu(x_j + (m + 1/2) h e_d)),
// the midpoint rule with the ray step h = dt along the half-line from the
// point towards the detector (+e_d) to the lattice's support box, mu read
// as the nearest lattice point's value (its Voronoi cell: the map is
// piecewise constant, as the activity of the nearest-neighbour model).
// Mirrors model::attenuation::transmission_table (f32 placement, same
// order). One invocation per lattice point.
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "lattice.glsl"

layout(set = 0, binding = BINDING_ATTENUATION, r32f) uniform readonly image3D mu;
layout(std430, set = 0, binding = BINDING_TRANSMISSION) writeonly buffer TransmissionTable {
    float transmission_table[];
};

// Distance from x along d to the support box's side in the plane (the
// height is constant along e_d); 0 when x lies outside.
float exit_distance(vec3 x, vec2 d) {
    precise float s = 3.0e38;
    if (d.x > 0.0) s = min(s, (g.box_hi_x - x.x) / d.x);
    if (d.x < 0.0) s = min(s, (g.box_lo_x - x.x) / d.x);
    if (d.y > 0.0) s = min(s, (g.box_hi_y - x.y) / d.y);
    if (d.y < 0.0) s = min(s, (g.box_lo_y - x.y) / d.y);
    return max(s, 0.0);
}

void main() {
    ivec3 self = ivec3(gl_GlobalInvocationID);
    if (any(greaterThanEqual(self, ivec3(g.nx, g.ny, g.nz)))) return;
    vec3 x = texel_position(self);
    uint point = (uint(self.z) * g.ny + uint(self.y)) * g.nx + uint(self.x);
    uint points = g.nx * g.ny * g.nz;
    for (uint k = pc.angle_begin; k < pc.angle_end; ++k) {
        vec4 e = angle_table[k];
        // e_d = (-sin, cos): photons travel towards the detector along it.
        vec2 d = vec2(-e.y, e.x);
        // At most a ray's samples (the support box's diagonal): a bound
        // common to the invocations, which lavapipe's loop limit needs.
        uint steps = min(uint(ceil(exit_distance(x, d) * g.inv_dt)), g.n_samples);
        float line = 0.0;
        for (uint m = 0u; m < steps; ++m) {
            precise float s = (float(m) + 0.5) * g.dt;
            precise float px = x.x + s * d.x;
            precise float py = x.y + s * d.y;
            precise vec3 q = (vec3(px, py, x.z) - vec3(g.origin_x, g.origin_y, g.origin_z)) * g.inv_spacing;
            ivec3 t;
            if (nearest_texel(q, t)) line += imageLoad(mu, t).x;
        }
        transmission_table[k * points + point] = exp(-g.dt * line);
    }
}
