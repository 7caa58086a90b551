#version 450
// Opposite angles (mirror_model.comp): the gather of a pair's two angles is
// one gather of the first angle over the sum of the two corrections, the
// partner's mirrored; this folds them, c[f][b][a] += c[f + P][b][Nu-1-a]
// for the P firsts f in [angle_begin, angle_end). One invocation per pixel
// of the firsts.
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "sampling.glsl"

layout(set = 0, binding = BINDING_RATIO, r32f) uniform image3D ratio;

void main() {
    uvec3 id = gl_GlobalInvocationID;
    // The pairs' firsts are [angle_begin, angle_end), their partners follow.
    uint pairs = pc.angle_end - pc.angle_begin;
    if (id.x >= g.nu || id.y >= g.nv || id.z >= pairs) return;
    ivec3 first = ivec3(id.x, id.y, pc.angle_begin + id.z);
    float c = imageLoad(ratio, first).x + imageLoad(ratio, ivec3(g.nu - 1u - id.x, id.y, pc.angle_end + id.z)).x;
    imageStore(ratio, first, vec4(c));
}
