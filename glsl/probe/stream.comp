#version 450
// The machine's memory bandwidth through storage buffers: dst = 2 src + 1
// over `count` vec4s (16 bytes read and 16 written each), grid-striding.
layout(local_size_x = 64) in;
layout(push_constant) uniform Push {
    uint count;
} pc;
layout(std430, set = 0, binding = 0) readonly buffer Src {
    vec4 src[];
};
layout(std430, set = 0, binding = 1) writeonly buffer Dst {
    vec4 dst[];
};

void main() {
    uint stride = gl_NumWorkGroups.x * gl_WorkGroupSize.x;
    for (uint i = gl_GlobalInvocationID.x; i < pc.count; i += stride) {
        dst[i] = src[i] * 2.0 + 1.0;
    }
}
