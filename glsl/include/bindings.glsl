// The one descriptor set every pass uses; a pass declares what it touches.
// Binding numbers are listed once, here and in BINDINGS in src/engine/mod.rs.
#ifndef VKEM_BINDINGS_GLSL
#define VKEM_BINDINGS_GLSL

#define BINDING_VOLUME 2
#define BINDING_BACKPROJECTION 3
#define BINDING_SENSITIVITY 4
#define BINDING_MEASURED 5
#define BINDING_MODEL 6
#define BINDING_RATIO 7
#define BINDING_LOGLIK 8
#define BINDING_COUNTERS 9
#define BINDING_TRUTH 10
#define BINDING_REGION 11
#define BINDING_METRICS 12
#define BINDING_COEFFICIENTS 13
#define BINDING_PREFILTER 14
#define BINDING_ITERATE_A 15
#define BINDING_ITERATE_B 16

// Safety-rule counters of one slot (src/mlem.rs, SafetyCounts).
#define COUNTER_EMPTY_RAYS 0
#define COUNTER_UNEXPLAINED_RAYS 1
#define COUNTER_CAPPED_RATIOS 2
#define COUNTER_UNSEEN_POINTS 3
#define COUNTER_NEGATIVE_UPDATES 4
#define COUNTERS_PER_SLOT 5

// Per-dispatch values.
layout(push_constant) uniform PassConstants {
    // Which slot of the log-likelihood and counter buffers this pass writes.
    uint slot;
    // Correction and metrics: data element count; partial sums per slot.
    uint n_data;
    uint partials_per_slot;
    // Chebyshev prefilter: the step's index into its weights.
    uint step;
    // Gather: the angles [angle_begin, angle_end) of this dispatch; a
    // dispatch after the first adds to what the earlier ones stored.
    uint angle_begin;
    uint angle_end;
    // MLEM: the power of two the measured data were divided by, and its
    // natural logarithm (the log-likelihood is reported in the data's units).
    float data_scale;
    float log_data_scale;
} pc;

#endif
