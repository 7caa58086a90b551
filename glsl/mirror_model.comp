#version 450
// Opposite angles (DESIGN section 10): the ray at (theta + pi, u, v) is the
// ray at (theta, -u, v) reversed, and with a detector symmetric about the
// axis pixel a at theta + pi is pixel Nu - 1 - a at theta. Within a subset
// (all angles for MLEM) the engine stores its P pairs' first angles at
// [angle_begin, angle_end) and their partners right after, and the chord
// model gives both rays the same chords, to the bit, so the partners'
// projections are the firsts' mirrored. One invocation per pixel of the
// partners.
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "sampling.glsl"

layout(set = 0, binding = BINDING_MODEL, r32f) uniform image3D model;

void main() {
    uvec3 id = gl_GlobalInvocationID;
    // The pairs' firsts are [angle_begin, angle_end), their partners follow.
    uint pairs = pc.angle_end - pc.angle_begin;
    if (id.x >= g.nu || id.y >= g.nv || id.z >= pairs) return;
    float p = imageLoad(model, ivec3(g.nu - 1u - id.x, id.y, pc.angle_begin + id.z)).x;
    imageStore(model, ivec3(id.x, id.y, pc.angle_end + id.z), vec4(p));
}
