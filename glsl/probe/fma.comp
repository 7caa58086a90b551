#version 450
// The machine's FP32 rate: 8 independent vec4 multiply-add chains per
// invocation (32 FMAs, 64 flops per iteration), so that throughput, not
// latency, bounds the loop. The sums go to a buffer, so nothing is dead.
layout(local_size_x = 64) in;
layout(push_constant) uniform Push {
    uint iterations;
} pc;
layout(std430, set = 0, binding = 0) writeonly buffer Sink {
    float sink[];
};

void main() {
    float seed = float(gl_GlobalInvocationID.x) * 1e-9;
    vec4 a0 = vec4(seed), a1 = vec4(seed + 0.1), a2 = vec4(seed + 0.2), a3 = vec4(seed + 0.3);
    vec4 a4 = vec4(seed + 0.4), a5 = vec4(seed + 0.5), a6 = vec4(seed + 0.6), a7 = vec4(seed + 0.7);
    const vec4 m = vec4(0.9999999);
    const vec4 c = vec4(1e-7);
    for (uint i = 0u; i < pc.iterations; ++i) {
        a0 = fma(a0, m, c);
        a1 = fma(a1, m, c);
        a2 = fma(a2, m, c);
        a3 = fma(a3, m, c);
        a4 = fma(a4, m, c);
        a5 = fma(a5, m, c);
        a6 = fma(a6, m, c);
        a7 = fma(a7, m, c);
    }
    sink[gl_GlobalInvocationID.x] = dot(((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7)), vec4(1.0));
}
