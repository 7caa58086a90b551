//! The limits a problem is checked against before anything is allocated:
//! the device's image and workgroup limits, its memory, and lavapipe's loop
//! limit, with the loop budget that splits a gather over angles.

use super::table::{HERE_CHUNK, ROW_BLOCK, SLICE_BLOCK};
use crate::model::chord::Model;
use crate::model::geometry::Sampling;
use crate::model::kernel::BackProjector;
use crate::model::lattice::LatticeKind;

/// Loop iterations one shader invocation may run: lavapipe (llvmpipe) ends
/// every loop of an invocation once their iterations together reach 65535
/// (LP_MAX_TGSI_LOOP_ITERATIONS), silently; GPUs have no such limit, but
/// bounded invocations also stay clear of their watchdogs.
pub const LOOP_BUDGET: u64 = 60_000;

/// The loop budget on other devices. They have no loop limit: the budget
/// only bounds one invocation's work (watchdogs), so it is far larger and
/// the column forms and unsplit gathers apply to problems lavapipe must
/// split or hand to the per-ray and per-point forms.
pub const GPU_LOOP_BUDGET: u64 = 1 << 22;

/// The loop budget of a device: [`LOOP_BUDGET`] on lavapipe (llvmpipe),
/// [`GPU_LOOP_BUDGET`] elsewhere.
pub fn loop_budget(device_name: &str) -> u64 {
    if device_name.contains("llvmpipe") {
        LOOP_BUDGET
    } else {
        GPU_LOOP_BUDGET
    }
}

/// Upper bound on the correction's workgroups on a device: each ends with
/// a reduction whose barriers lavapipe runs as coroutine switches on a CPU
/// thread, and a subset's correction (1/S of the data) still pays them all,
/// so there 32 (of 64 invocations, enough for every core); a GPU wants
/// [`MAX_CORRECTION_GROUPS`](super::recording::MAX_CORRECTION_GROUPS).
/// At 64^3, 128 views, 8 subsets: 0.22 s of correction per iteration with
/// 1024, 0.028 s with 32.
pub fn correction_groups(device_name: &str) -> u32 {
    if device_name.contains("llvmpipe") {
        32
    } else {
        super::recording::MAX_CORRECTION_GROUPS
    }
}

/// Angles per dispatch of the transmission pass: its march from a point to
/// the support box is at most a ray's samples long per angle.
pub(crate) fn angles_per_transmission(sampling: &Sampling, budget: u64) -> u32 {
    let per_angle = u64::from(sampling.constants.n_samples) + 2;
    (budget / per_angle).clamp(1, u64::from(sampling.constants.n_angles.max(1))) as u32
}

/// Upper bounds on the detector rows, pixel columns and ray samples a
/// basis function's support meets at one angle, and the sub-rays per axis.
struct Footprint {
    rows: u64,
    pixels: u64,
    samples: u64,
    rays: u64,
}

impl Footprint {
    fn of(sampling: &Sampling) -> Footprint {
        let c = &sampling.constants;
        let reach = |half: f32, margin: f32, pitch: f32| -> u64 {
            (2.0 * (half + margin) / pitch).floor() as u64 + 2
        };
        // Sub-rays reach up to half a pixel from the pixel centre.
        let sub_u = if c.rays > 1 { 0.5 * c.du } else { 0.0 };
        let sub_v = if c.rays > 1 { 0.5 * c.dv } else { 0.0 };
        if let Some(views) = &sampling.views {
            // The reaches of a per-view geometry hold the margin already.
            let widest = |f: fn(&crate::model::geometry::ViewEntry) -> f32| {
                views.iter().map(f).fold(0.0f32, f32::max)
            };
            return Footprint {
                rows: reach(widest(|w| w.reach_v), sub_v, c.dv),
                pixels: reach(widest(|w| w.reach_u), sub_u, c.du),
                samples: reach(widest(|w| w.reach_t), 0.0, c.dt),
                rays: u64::from(c.rays),
            };
        }
        let widest = |f: fn(&crate::model::geometry::AngleEntry) -> f32| {
            sampling.angle_table.iter().map(f).fold(0.0f32, f32::max)
        };
        Footprint {
            rows: reach(c.cell_half_v, c.margin + sub_v, c.dv),
            pixels: reach(widest(|e| e.cell_half_u), c.margin + sub_u, c.du),
            samples: reach(widest(|e| e.cell_half_t), c.margin, c.dt),
            rays: u64::from(c.rays),
        }
    }
}

/// The loop iterations one sub-ray's sample loop takes at one angle in a
/// gather: the samples of the footprint, or (chord model) none beyond the
/// one chord.
fn samples_per_sub_ray(sampling: &Sampling, f: &Footprint) -> u64 {
    match sampling.model {
        Model::Sampled => f.samples,
        Model::Chord => 0,
    }
}

/// Upper bound on the loop iterations of one gather invocation per angle.
pub(crate) fn gather_iterations_per_angle(sampling: &Sampling) -> u64 {
    let f = Footprint::of(sampling);
    let samples = samples_per_sub_ray(sampling, &f);
    1 + f.rows * (1 + f.pixels * (1 + f.rays * (1 + f.rays * (1 + samples))))
}

/// Upper bound on the loop iterations of one slice-binned gather invocation
/// per angle (gather_binned.comp: pixels, sub-rays, samples, then the block's
/// slices), and of one bin_rows invocation (rows, sub-rays).
pub(crate) fn binned_iterations_per_angle(sampling: &Sampling) -> (u64, u64) {
    let f = Footprint::of(sampling);
    let samples = samples_per_sub_ray(sampling, &f);
    let gather = 1 + f.pixels * (1 + f.rays * (1 + samples) + u64::from(SLICE_BLOCK));
    (gather, f.rows * (1 + f.rays))
}

/// Upper bound on the loop iterations of one ray's walk in one slice in the
/// chord model (chord.glsl): each major index, and at most 3 minor ones.
fn chord_walk_iterations(sampling: &Sampling) -> u64 {
    let [nx, ny, _] = sampling.lattice.dims.map(u64::from);
    1 + nx.max(ny) * (1 + 3)
}

/// Upper bound on the loop iterations of one column-form forward invocation
/// (forward_columns.comp: sub-rays, then the samples or the chord walk, and
/// per new column the block's rows and their sub-rays).
fn column_forward_iterations(sampling: &Sampling) -> u64 {
    let c = &sampling.constants;
    let rays = u64::from(c.rays);
    let per_column = 1 + u64::from(ROW_BLOCK) * (1 + rays);
    let walk = match sampling.model {
        Model::Sampled => u64::from(c.n_samples) * per_column,
        Model::Chord => chord_walk_iterations(sampling) * per_column,
    };
    rays * (1 + walk) + 1
}

/// Whether one invocation of the column-form forward projection stays
/// within the loop budget (which pairs have the form at all, the pass
/// table says).
pub(crate) fn column_forward_fits(sampling: &Sampling, budget: u64) -> bool {
    column_forward_iterations(sampling) <= budget
}

/// Whether one invocation's angle of the slice-binned gather (and of its
/// binning) stays within the loop budget.
pub(crate) fn slice_binned_fits(sampling: &Sampling, budget: u64) -> bool {
    let (gather, bins) = binned_iterations_per_angle(sampling);
    gather.max(bins) <= budget
}

/// Upper bound on the loop iterations of one BCC column-gather invocation
/// per angle (gather_columns_bcc.comp: the union of the even and the odd
/// point's footprints, then the rows of the block and their sub-rays).
pub(crate) fn bcc_column_iterations_per_angle(sampling: &Sampling) -> u64 {
    let c = &sampling.constants;
    let f = Footprint::of(sampling);
    // The odd point sits (a/2, a/2) from the even one: less than a away
    // along e_u and e_d.
    let pixels = f.pixels + (c.spacing / c.du) as u64 + 1;
    let samples = f.samples + (c.spacing / c.dt) as u64 + 1;
    // The held samples come HERE_CHUNK at a time, each chunk walking the rows.
    let chunks = samples / u64::from(HERE_CHUNK) + 1;
    let span = 0.5 * c.spacing * (SLICE_BLOCK - 1) as f32;
    let rows = f.rows + (span / c.dv) as u64 + 1;
    match sampling.model {
        Model::Sampled => {
            let rows_walk = 1 + rows * (1 + f.rays * (1 + u64::from(HERE_CHUNK)));
            1 + pixels * (1 + f.rays * (1 + samples + chunks * rows_walk))
        }
        // Per row and sub-ray, the up to 3 slices its height meets.
        Model::Chord => 1 + pixels * (1 + f.rays * (1 + rows * (1 + f.rays * (1 + 3)))),
    }
}

/// Whether one invocation's angle of the BCC column gather stays within
/// the loop budget.
pub(crate) fn bcc_columns_fit(sampling: &Sampling, budget: u64) -> bool {
    bcc_column_iterations_per_angle(sampling) <= budget
}

/// Angles per BCC column-gather dispatch (as [`angles_per_gather`]).
pub(crate) fn bcc_columns_angles_per_gather(sampling: &Sampling, budget: u64) -> u32 {
    angles_within_budget(sampling, bcc_column_iterations_per_angle(sampling), budget)
}

/// Angles per slice-binned gather dispatch (as [`angles_per_gather`]).
pub(crate) fn binned_angles_per_gather(sampling: &Sampling, budget: u64) -> u32 {
    angles_within_budget(sampling, binned_iterations_per_angle(sampling).0, budget)
}

/// Angles per gather dispatch: as many as keep one invocation within
/// the loop budget (the voxel-driven back-projector runs one iteration per angle).
pub(crate) fn angles_per_gather(sampling: &Sampling, back: BackProjector, budget: u64) -> u32 {
    let per_angle = match back {
        BackProjector::Matched => gather_iterations_per_angle(sampling),
        BackProjector::VoxelDriven => 1,
    };
    angles_within_budget(sampling, per_angle, budget)
}

/// As many angles, at `per_angle` loop iterations each, as keep one
/// invocation within `budget` loop iterations: at least one, at most all.
fn angles_within_budget(sampling: &Sampling, per_angle: u64, budget: u64) -> u32 {
    ((budget / per_angle.max(1)).min(u64::from(u32::MAX)) as u32)
        .clamp(1, sampling.constants.n_angles)
}

/// Upper bound on the loop iterations of one forward invocation (one pixel).
pub fn forward_iterations(sampling: &Sampling) -> u64 {
    let c = &sampling.constants;
    let r = u64::from(sampling.kernel.radius());
    let sublattices = if sampling.lattice.kind == LatticeKind::Bcc {
        2
    } else {
        1
    };
    // Per sample: the neighbourhood loops (z, y and x) of each sub-lattice.
    let per_sample = if r == 0 {
        0
    } else {
        sublattices * (1 + 2 * r + 4 * r * r + 8 * r * r * r)
    };
    let rays = u64::from(c.rays * c.rays);
    let per_ray = match sampling.model {
        Model::Sampled => u64::from(c.n_samples) * (1 + per_sample),
        // The walks of the 1 (CC) or up to 3 (BCC) slices the ray meets.
        Model::Chord => {
            let slices = match sampling.lattice.kind {
                LatticeKind::Cc => 1,
                LatticeKind::Bcc => 3,
            };
            slices * chord_walk_iterations(sampling)
        }
    };
    rays * (1 + per_ray) + u64::from(c.rays)
}
