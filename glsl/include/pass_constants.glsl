// The push constants every pass shares (PassConstants in
// src/engine/recording.rs) and the safety counters' order; included by the
// generated bindings.glsl (build.rs), which holds the binding numbers.
#ifndef VKEM_PASS_CONSTANTS_GLSL
#define VKEM_PASS_CONSTANTS_GLSL

// Safety-rule counters of one slot (src/mlem/mod.rs, SafetyCounts).
#define COUNTER_EMPTY_RAYS 0
#define COUNTER_UNEXPLAINED_RAYS 1
#define COUNTER_CAPPED_RATIOS 2
#define COUNTER_UNSEEN_POINTS 3
#define COUNTER_NEGATIVE_UPDATES 4
// Not a safety rule: points whose value the update left at 0 (the next
// gather skips them).
#define COUNTER_ZERO_POINTS 5
// Not a safety rule: rays that measured 0, whose correction (and, with
// their opposite partner's 0, projection) was skipped.
#define COUNTER_SKIPPED_RAYS 6
// Not a safety rule: points whose one-step-late denominator s + beta grad R
// was not positive, which kept their value (MAP, glsl/update.comp).
#define COUNTER_PRIOR_GUARDED 7

// Per-dispatch values.
layout(push_constant) uniform PassConstants {
    // Which slot of the log-likelihood and counter buffers this pass writes.
    uint slot;
    // Correction and metrics: data element count; partial sums per slot.
    uint n_data;
    uint partials_per_slot;
    // Chebyshev prefilter: the step's index into its weights.
    uint step;
    // Forward projection, correction and gather: the angles
    // [angle_begin, angle_end) of this dispatch (ordered subsets: those of
    // the subset, which the engine stores contiguously).
    uint angle_begin;
    uint angle_end;
    // MLEM: the power of two the measured data were divided by, and its
    // natural logarithm (the log-likelihood is reported in the data's units).
    float data_scale;
    float log_data_scale;
    // Gather: 1 when this dispatch adds to what an earlier one of the same
    // gather stored (a gather split over angles), 0 when it overwrites.
    uint accumulate;
    // Update (ordered subsets): 1 when a point this subset does not see
    // keeps its value (it is not unseen by the whole acquisition).
    uint keep_unseen;
    // Gather of the back-projection: 1 when points whose value is 0 are
    // skipped (glsl/include/skip.glsl).
    uint skip_zero;
    // Forward projection and correction of MLEM: 1 when rays that measured
    // 0 are skipped (their correction is 0 whatever they project; the
    // log-likelihood takes the sum of every projection from the slot's
    // projection total instead). Update: 1 when it stores the projection
    // total of what it leaves into slot + 1 (the recording's account; the
    // update's pipeline is specialised for it, glsl/update.comp).
    uint skip_zero_rays;
    // Forward projection of opposite pairs' firsts: how many angles after
    // each its partner is stored (0: no partner). Gather of ones: non-zero
    // when the dispatch's angles are pairs' firsts, which count twice.
    uint partner_offset;
    // Correction: 1 when it reads the per-ray factors n, and when it reads
    // the additive background b, of ybar = n p + b (DESIGN section 12).
    uint ray_factors;
    uint background;
    // Update: 1 when it marks each slice's rectangle of non-zero points
    // (the recording cleared them first), 0 when it keeps the last ones.
    uint track_occupancy;
    // Update of BSREM: this sub-iteration's relaxation alpha_k.
    float relaxation;
} pc;

// The scene's terms, fixed per engine when its pipelines are built
// (specialisation constants, src/engine/pipelines.rs' SceneTerms): a
// pipeline without a term compiles without its code, which as a push
// constant's branch cost the plain pair 2.5 times its time on lavapipe.
// Forward projections and gathers: each lattice point's basis function is
// weighed, in each view, by its transmission to the detector
// (glsl/include/transmission.glsl).
layout(constant_id = 8) const bool ATTENUATION = false;
// Forward projections: they sample the PSF-blurred volume C l, which
// glsl/psf.comp left in the coefficients' image.
layout(constant_id = 9) const bool PSF = false;
// Forward projection and per-point gather: they go through the collimator
// response's depth planes (glsl/include/planes.glsl).
layout(constant_id = 10) const bool COLLIMATOR = false;
// Forward projection and gathers: every view has its own detector frame
// (glsl/include/sampling.glsl, ViewTable), which places the samples instead
// of the angle table's circular orbit.
layout(constant_id = 12) const bool VIEW_FRAMES = false;
// The prior's gradient (glsl/prior.comp; src/model/prior.rs): 1 quadratic,
// 2 relative difference with its gamma and epsilon.
layout(constant_id = 13) const uint PRIOR = 0u;
layout(constant_id = 14) const float PRIOR_GAMMA = 0.0;
layout(constant_id = 15) const float PRIOR_EPSILON = 0.0;
// The update's weight of the prior's gradient: beta over the subsets per
// iteration (each sub-iteration's sensitivity is about 1/S of the whole).
layout(constant_id = 16) const float PRIOR_BETA = 0.0;
// The update is BSREM's relaxed additive step (glsl/update.comp) instead of
// the multiplicative one.
layout(constant_id = 17) const bool BSREM = false;

#endif
