#version 450
// Opposite angles (mirror_model.comp): the gather of a pair's two angles is
// one gather of the first angle over the sum of the two corrections, the
// partner's mirrored; this folds them, c[p][b][a] += c[P + p][b][Nu-1-a]
// for p < P (P = angle_end). One invocation per pixel of the firsts.
#extension GL_GOOGLE_include_directive : require

#include "bindings.glsl"
#include "sampling.glsl"

layout(set = 0, binding = BINDING_RATIO, r32f) uniform image3D ratio;

void main() {
    uvec3 id = gl_GlobalInvocationID;
    uint pairs = pc.angle_end;
    if (id.x >= g.nu || id.y >= g.nv || id.z >= pairs) return;
    ivec3 first = ivec3(id);
    float c = imageLoad(ratio, first).x + imageLoad(ratio, ivec3(g.nu - 1u - id.x, id.y, pairs + id.z)).x;
    imageStore(ratio, first, vec4(c));
}
