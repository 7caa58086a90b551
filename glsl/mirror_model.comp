#version 450
// Opposite angles (DESIGN section 10): the ray at (theta + pi, u, v) is the
// ray at (theta, -u, v) reversed, and with a detector symmetric about the
// axis pixel a at theta + pi is pixel Nu - 1 - a at theta. The engine
// stores each pair's first angles at [0, P) and their partners at [P, 2P)
// (P = angle_end), and the chord model gives both rays the same chords, to
// the bit, so the partners' projections are the firsts' mirrored. One
// invocation per pixel of the partners.
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "sampling.glsl"

layout(set = 0, binding = BINDING_MODEL, r32f) uniform image3D model;

void main() {
    uvec3 id = gl_GlobalInvocationID;
    uint pairs = pc.angle_end;
    if (id.x >= g.nu || id.y >= g.nv || id.z >= pairs) return;
    float p = imageLoad(model, ivec3(g.nu - 1u - id.x, id.y, id.z)).x;
    imageStore(model, ivec3(id.x, id.y, pairs + id.z), vec4(p));
}
