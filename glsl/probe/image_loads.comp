#version 450
// The rate of r32f storage-image loads, the access every projector pass
// makes per sample, cell or bin: each invocation sums one column (x, y)
// of the image along z (neighbouring invocations read neighbouring
// texels, as a gather's columns do) and writes one float.
layout(local_size_x = 8, local_size_y = 8) in;
layout(set = 0, binding = 0, r32f) uniform readonly image3D volume;
layout(std430, set = 0, binding = 1) writeonly buffer Sink {
    float sink[];
};

void main() {
    ivec3 size = imageSize(volume);
    ivec2 xy = ivec2(gl_GlobalInvocationID.xy);
    if (xy.x >= size.x || xy.y >= size.y) return;
    float sum = 0.0;
    for (int z = 0; z < size.z; ++z) {
        sum += imageLoad(volume, ivec3(xy, z)).x;
    }
    sink[xy.y * size.x + xy.x] = sum;
}
