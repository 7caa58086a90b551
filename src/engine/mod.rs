//! The safe engine of passes on top of [`crate::vk`]: the GPU resources of
//! one problem (a [`Sampling`]), the pipelines of its projector pair, and
//! the operations that run on them.
//!
//! Where things live:
//! - [`table`]: the one table of resources (and workgroup shapes), shared
//!   with build.rs, which generates [`Resource`] and `bindings.glsl` from it;
//! - [`pass_table`]: the one table of passes, beside it: each row a GLSL
//!   file, its variants, its dispatch rule and its declared access, which
//!   build.rs expands, compiles, and checks against the SPIR-V;
//! - [`resources`]: allocation, binding and sizes from the resource table,
//!   and the check of a problem against the device before allocation;
//! - [`shaders`] and [`pipelines`]: the compiled variants, which one runs
//!   each pass and what it reads and writes (reflected);
//! - [`limits`]: the loop budgets that choose a problem's forms;
//! - [`recording`]: an iteration as data and the barriers derived from it;
//! - `transfer`: uploads and downloads;
//! - `driver`: the MLEM loop, forward, correct, back-project, update.

mod driver;
pub mod exchange;
pub mod limits;
pub mod pass_table;
pub mod pipelines;
pub mod plan;
pub mod probe;
pub mod recording;
pub mod resources;
pub mod shaders;
pub mod slabs;
pub mod table;
mod transfer;

pub use driver::{
    check_start, relative_change, unmeasured_rays, LikelihoodSchedule, MlemResult, MlemSettings,
    ReconstructionWall, StopRule,
};
pub use exchange::{DirectoryExchange, SlabExchange};
pub use pipelines::PairKey;
pub use plan::MemoryPlan;
pub use recording::{Op, Pass};
pub use resources::Resource;
pub use slabs::{Held, SlabEngine, SlabSplit, SlabWindow};
pub use transfer::slice_bounds;

use crate::model::geometry::Sampling;
use crate::model::kernel::BackProjector;
use crate::vk::{Commands, Device, Timestamps};
use anyhow::{bail, ensure, Context as _, Result};
use ash::vk;
use pipelines::{EngineConstants, Pipelines};
use recording::{plan_barriers, Dispatches, PassConstants, SubsetSensitivity};
use resources::{Problem, Resources};
use std::sync::Arc;
use std::time::Instant;

/// The sensitivities of an engine's problem ([`Engine::sensitivities`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Sensitivities {
    /// `s = A^T 1` of every angle, in storage order.
    pub whole: Vec<f32>,
    /// With stored subset sensitivities, `s_q = A_q^T 1` of each subset,
    /// stacked along z in the engine's subset order.
    pub subsets: Option<Vec<f32>>,
}

/// How to build an [`Engine`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EngineOptions {
    /// The back-projector paired with the sampling's forward kernel.
    pub back_projector: BackProjector,
    /// Most iterations recorded into one submit.
    pub iterations_per_submit: u32,
    /// Allocate a ground truth and a region and track RMSE, PSNR and the
    /// region's variance every iteration (see [`Engine::set_truth`]).
    pub figures_of_merit: bool,
    /// Back-project nearest neighbour by lattice column and block of
    /// slices (CC: the slice-binned gather; BCC: the column gather), the
    /// sensitivity too, instead of one invocation per lattice point. The
    /// same matrix; only the f32 summation order differs.
    pub column_gather: bool,
    /// Forward-project CC nearest neighbour in column form (the samples of
    /// a pixel column placed once for a block of rows) instead of one
    /// invocation per ray, where one invocation stays within the loop
    /// budget. The same matrix; only the f32 summation order differs.
    pub column_forward: bool,
    /// Ordered subsets of the angles for [`Engine::reconstruct`] (OSEM,
    /// [`crate::mlem::subsets`]); 1 is MLEM. The engine stores each subset's
    /// angles contiguously; projections go in and come out in the
    /// acquisition's order.
    pub subsets: u32,
    /// With subsets, store each subset's sensitivity (S lattices of
    /// memory) where the device has room, instead of gathering it again
    /// before each update (one more gather per sub-iteration). The same
    /// numbers either way.
    pub store_subset_sensitivities: bool,
    /// Skip the back-projection of lattice points whose value is 0: they
    /// stay 0 under the multiplicative update, so the result is the same
    /// bit for bit (not with a prefiltered pair, where it is never done).
    pub skip_zero_points: bool,
    /// Nearest neighbour: skip the storage slices whose points are all 0
    /// in the forward projection, and clip each ray to the rectangle that
    /// holds a slice's non-zero points (the update keeps both up to date).
    /// The cells left out add 0, so the result is the same bit for bit.
    pub clip_rays_to_occupancy: bool,
    /// Matched pairs: neither project nor correct the rays that measured 0
    /// (their correction is 0 whatever they project); the log-likelihood
    /// takes the sum of every ray's projection from `sum_j l_j s_j`. The
    /// estimate is the same bit for bit, the log-likelihood within f32
    /// summation (1e-6). With subsets the final projection of each submit
    /// is computed whole (the sensitivity held is one subset's).
    pub skip_zero_rays: bool,
    /// Chord model, matched: project and gather each pair of opposite
    /// angles (of one subset) once ([`Sampling::opposite_angle_pairs`];
    /// none where the detector is not mirrored). The same matrix; the f32
    /// sums of a gather run in another order (within 1e-6).
    pub pair_opposite_angles: bool,
    /// Per-ray multiplicative factors n in the data model
    /// `ybar = n (A l) + b` (DESIGN section 12), set with
    /// [`Engine::set_ray_factors`] before the sensitivity (then `A^T n`)
    /// is computed.
    pub ray_factors: bool,
    /// An additive background b in the data model, set with
    /// [`Engine::set_background`] before a reconstruction.
    pub background: bool,
    /// Attenuation inside the pair (DESIGN section 12): every lattice
    /// point is weighed in each view by its transmission to the detector,
    /// from the map set with [`Engine::set_attenuation`] before the
    /// sensitivity is computed. It breaks the opposite-angle mirror, so no
    /// angles are paired.
    pub attenuation: bool,
    /// An image-space PSF in the pair (DESIGN section 12): the forward
    /// projection samples `C l` and every gather is followed by `C`, a
    /// symmetric, sum-keeping Gaussian ([`crate::model::psf`]). `C` mixes
    /// every point with its neighbours, so the zero-point skip and the
    /// occupancy clip are off with it; a prefiltered kernel is refused.
    pub psf: Option<crate::model::psf::Psf>,
    /// The collimator-detector response of parallel-hole SPECT in the pair
    /// (DESIGN section 12, [`crate::model::collimator`]): the forward
    /// projection goes through depth planes blurred on the detector, the
    /// gather through the same planes' blurred ratios. Matched pairs only;
    /// it takes the per-point gather and the per-ray forward, and turns the
    /// opposite pairs and the zero-ray skip off (the blur mixes rays, and
    /// theta and theta + pi see a point at other depths).
    /// [`Engine::with_orbit`] gives each view its own radius.
    pub collimator: Option<crate::model::collimator::CollimatorOrbit>,
    /// The most device memory the engine may take, in bytes
    /// (`--max-device-memory`); the device's largest heap without it.
    pub max_device_bytes: Option<u64>,
    /// A prior for MAP reconstruction ([`crate::model::prior`]): the
    /// engine holds its gradient pass ([`Engine::prior_gradient`]).
    pub prior: Option<crate::model::prior::Prior>,
    /// BSREM's relaxed additive update with this relaxation instead of
    /// the multiplicative one (one step late with a prior); clamped at 0.
    pub bsrem: Option<crate::model::prior::Relaxation>,
}

impl Default for EngineOptions {
    fn default() -> Self {
        EngineOptions {
            back_projector: BackProjector::Matched,
            iterations_per_submit: MlemSettings::default().iterations_per_submit,
            figures_of_merit: false,
            column_gather: true,
            column_forward: true,
            subsets: 1,
            store_subset_sensitivities: true,
            skip_zero_points: true,
            clip_rays_to_occupancy: true,
            skip_zero_rays: true,
            pair_opposite_angles: true,
            ray_factors: false,
            background: false,
            attenuation: false,
            psf: None,
            collimator: None,
            max_device_bytes: None,
            prior: None,
            bsrem: None,
        }
    }
}

/// Where each of the acquisition's angles sits in an engine: the subsets
/// contiguous in visiting order, and within each its opposite pairs' first
/// angles, their partners, then the rest.
struct AngleLayout {
    /// The acquisition's angle at each engine position; `None` when that is
    /// the acquisition's own order (MLEM without pairs).
    order: Option<Vec<usize>>,
    /// Each subset's engine positions.
    subsets: Vec<recording::Angles>,
    /// Each subset's opposite pairs.
    pairs: Vec<u32>,
}

impl AngleLayout {
    fn of(sampling: &Sampling, options: &EngineOptions) -> Result<Self> {
        let m = sampling.geometry.angles.len();
        let order = crate::mlem::subsets::ordered_subsets(m as u32, options.subsets)?;
        // Opposite angles (chord model, matched): only pairs whose two
        // angles fall in one subset are taken.
        // Attenuation weighs theta and theta + pi differently.
        let pairs = if options.pair_opposite_angles
            && !options.attenuation
            && options.collimator.is_none()
            && sampling.model == crate::model::chord::Model::Chord
            && options.back_projector == BackProjector::Matched
        {
            sampling.opposite_angle_pairs()
        } else {
            Vec::new()
        };
        let mut subset_of = vec![0; m];
        for (q, angles) in order.iter().enumerate() {
            for &k in angles {
                subset_of[k] = q;
            }
        }
        let pairs: Vec<(usize, usize)> = pairs
            .into_iter()
            .filter(|&(k, j)| subset_of[k] == subset_of[j])
            .collect();
        let mut paired = vec![false; m];
        for &(k, j) in &pairs {
            paired[k] = true;
            paired[j] = true;
        }
        let mut positions = Vec::with_capacity(m);
        let mut subsets = Vec::with_capacity(order.len());
        let mut pairs_per_subset = Vec::with_capacity(order.len());
        for (q, angles) in order.iter().enumerate() {
            let start = positions.len() as u32;
            let mine: Vec<(usize, usize)> = pairs
                .iter()
                .copied()
                .filter(|&(k, _)| subset_of[k] == q)
                .collect();
            positions.extend(mine.iter().map(|p| p.0));
            positions.extend(mine.iter().map(|p| p.1));
            positions.extend(angles.iter().copied().filter(|&k| !paired[k]));
            subsets.push(start..positions.len() as u32);
            pairs_per_subset.push(mine.len() as u32);
        }
        Ok(AngleLayout {
            order: (options.subsets > 1 || !pairs.is_empty()).then_some(positions),
            subsets,
            pairs: pairs_per_subset,
        })
    }
}

/// What an engine is built from, decided before anything is allocated:
/// the angle layout, the engine's copy of the problem, the pair, the
/// dispatches, the scene's terms and their memory plan.
struct Prepared {
    slots: u32,
    layout: AngleLayout,
    device_sampling: Sampling,
    pair: PairKey,
    dispatches: Dispatches,
    psf: Option<crate::model::psf::PsfWeights>,
    response: Option<crate::model::collimator::DetectorResponse>,
    /// The memory plan of the resources these dispatches need.
    plan: MemoryPlan,
}

impl Prepared {
    fn new(
        device: &Arc<Device>,
        sampling: &Sampling,
        options: &EngineOptions,
        radii: Option<&[f64]>,
    ) -> Result<Prepared> {
        let slots = options.iterations_per_submit.max(1) + 1;
        let layout = AngleLayout::of(sampling, options)?;
        // The engine's own copy of the problem, its angles in its order.
        let mut device_sampling = sampling.clone();
        if let Some(order) = &layout.order {
            device_sampling.geometry.angles =
                order.iter().map(|&k| sampling.geometry.angles[k]).collect();
            device_sampling.angle_table = order.iter().map(|&k| sampling.angle_table[k]).collect();
            device_sampling.chord_table = order.iter().map(|&k| sampling.chord_table[k]).collect();
            if let Some(views) = &sampling.views {
                device_sampling.views = Some(order.iter().map(|&k| views[k]).collect());
            }
        }
        if sampling.views.is_some() {
            // Attenuation's march and the collimator's depth planes are
            // written for the circular orbit's views.
            ensure!(
                !options.attenuation && options.collimator.is_none(),
                "a per-view geometry runs without {}: its transmission march and depth planes \
                 are written for a circular orbit about z",
                if options.attenuation {
                    "attenuation"
                } else {
                    "the collimator response"
                }
            );
        }
        let pair = PairKey {
            lattice: sampling.lattice.kind,
            kernel: sampling.kernel,
            back: options.back_projector,
            model: sampling.model,
        };
        let mut dispatches = Dispatches::new(
            &device_sampling,
            options.back_projector,
            &pair.passes(),
            options.column_gather && options.collimator.is_none(),
            options.column_forward && options.collimator.is_none(),
            limits::loop_budget(&device.info.name),
        );
        dispatches.correction_groups_most = limits::correction_groups(&device.info.name);
        ensure!(
            device.info.subgroup_reductions,
            "{}: vkem needs subgroup arithmetic and ballot operations in compute shaders \
             (Vulkan 1.1 subgroupSupportedOperations), which this device lacks",
            device.info.name
        );
        let psf = match options.psf {
            Some(psf) => Some(psf.weights_for(sampling)?),
            None => None,
        };
        // The PSF mixes each point into its neighbours: a point at 0 still
        // takes a blurred gather, and the blurred volume's occupancy is not
        // the estimate's.
        dispatches.skip_zero_points =
            options.skip_zero_points && !sampling.kernel.prefiltered() && psf.is_none();
        // A per-view geometry's rays may cross every slice (no slice
        // rectangle to clip them to).
        dispatches.clip_rays =
            options.clip_rays_to_occupancy && psf.is_none() && sampling.views.is_none();
        dispatches.psf_steps = match psf {
            Some(_) => pass_table::psf_steps(match sampling.lattice.kind {
                crate::model::lattice::LatticeKind::Cc => "Cc",
                crate::model::lattice::LatticeKind::Bcc => "Bcc",
            }),
            None => 0,
        };
        // The collimator response mixes neighbouring rays: a ray that
        // measured 0 still adds its planes to theirs.
        dispatches.skip_zero_rays = options.skip_zero_rays
            && options.back_projector == BackProjector::Matched
            && options.collimator.is_none();
        let response = match options.collimator {
            Some(orbit) => {
                ensure!(
                    options.back_projector == BackProjector::Matched,
                    "the collimator response needs the matched back-projector, not the {} one",
                    options.back_projector.name()
                );
                let radii: Vec<f64> = match (radii, &layout.order) {
                    (Some(r), Some(order)) if r.len() > 1 => {
                        ensure!(
                            r.len() == order.len(),
                            "{} radii for {} angles (give one, or one per angle)",
                            r.len(),
                            order.len()
                        );
                        order.iter().map(|&k| r[k]).collect()
                    }
                    (Some(r), _) => r.to_vec(),
                    (None, _) => vec![orbit.radius],
                };
                let r = crate::model::collimator::DetectorResponse::new(
                    &device_sampling,
                    orbit.collimator,
                    &radii,
                )?;
                dispatches.collimator_planes = r.planes;
                Some(r)
            }
            None => None,
        };
        dispatches.ray_factors = options.ray_factors;
        dispatches.background = options.background;
        dispatches.attenuation = options.attenuation;
        dispatches.prior = options.prior.is_some();
        dispatches.relaxation = options.bsrem;

        let plan_of = |d: &Dispatches| {
            let problem = Prepared::problem_of(
                &device_sampling,
                d,
                slots,
                options,
                psf.as_ref(),
                response.as_ref(),
            );
            MemoryPlan::on_device(device, &problem, options.max_device_bytes)
        };
        // Each subset's sensitivity is stored where the stack fits the
        // device's image depth and memory, else gathered before each update.
        let (mut dispatches, plan) = if options.subsets > 1 {
            let stored = dispatches
                .clone()
                .with_subsets(layout.subsets.clone(), SubsetSensitivity::Stored);
            // The stack's depth first: an image past the limit is not
            // asked for its memory.
            let stored_plan = if options.store_subset_sensitivities
                && u64::from(sampling.lattice.dims[2]) * u64::from(options.subsets)
                    <= u64::from(device.info.limits.max_image_dimension3_d)
            {
                Some(plan_of(&stored)?)
            } else {
                None
            };
            match stored_plan {
                Some(plan) if plan.fits() => (stored, plan),
                _ => {
                    let recomputed = dispatches
                        .with_subsets(layout.subsets.clone(), SubsetSensitivity::Recomputed);
                    let plan = plan_of(&recomputed)?;
                    (recomputed, plan)
                }
            }
        } else {
            let plan = plan_of(&dispatches)?;
            (dispatches, plan)
        };
        // The opposite pairs enter no resource's extent: the plan stands.
        dispatches.pairs = layout.pairs.clone();
        Ok(Prepared {
            slots,
            layout,
            device_sampling,
            pair,
            dispatches,
            psf,
            response,
            plan,
        })
    }

    /// The problem whose resources the table sizes.
    fn problem_of<'a>(
        sampling: &'a Sampling,
        dispatches: &'a Dispatches,
        slots: u32,
        options: &EngineOptions,
        psf: Option<&'a crate::model::psf::PsfWeights>,
        response: Option<&'a crate::model::collimator::DetectorResponse>,
    ) -> Problem<'a> {
        Problem {
            sampling,
            dispatches,
            slots,
            figures_of_merit: options.figures_of_merit,
            ray_factors: options.ray_factors,
            background: options.background,
            attenuation: options.attenuation,
            psf,
            response,
        }
    }
}

/// Checks a ground truth and its region for a lattice of `n` points.
fn check_truth(truth: &[f32], region: Option<&[f32]>, n: usize) -> Result<()> {
    ensure!(
        truth.len() == n,
        "ground truth has {} values, the lattice {n}",
        truth.len()
    );
    if let Some((i, v)) = truth.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        bail!("ground truth: value {v} at index {i} is not finite");
    }
    if let Some(r) = region {
        ensure!(
            r.len() == n,
            "region has {} values, the lattice {n}",
            r.len()
        );
    }
    Ok(())
}

/// The GPU state of one problem.
pub struct Engine {
    sampling: Sampling,
    /// With ordered subsets, the acquisition's angle held at each of the
    /// engine's angle positions (subsets contiguous, in visiting order).
    angle_order: Option<Vec<usize>>,
    pair: PairKey,
    dispatches: Dispatches,
    slots: u32,
    /// The sensitivity image holds every angle's `s = A^T 1`.
    sensitivity_ready: bool,
    /// With subsets: the stack holds every subset's sensitivity (it does
    /// not change between reconstructions), and the host keeps the whole
    /// one (which the start needs, and the image no longer holds).
    subset_stack_ready: bool,
    whole_sensitivity: Option<Vec<f32>>,
    // Dropped in this order: the commands and pipelines before the
    // resources and their layout, all before the device.
    commands: Commands,
    timestamps: Option<Timestamps>,
    pipelines: Pipelines,
    resources: Resources,
    /// The power of two the measured data are divided by during
    /// [`Engine::reconstruct`] (1 otherwise).
    data_scale: f32,
    /// Set by [`Engine::set_truth`]: (largest truth value, region size).
    truth_info: Option<(f64, u64)>,
    /// Set by [`Engine::set_ray_factors`] and [`Engine::set_background`]
    /// (acquisition order, the data's units): the host's copies, for the
    /// count-matched start and the data scale.
    ray_factors: Option<Vec<f32>>,
    background: Option<Vec<f32>>,
    figures_of_merit: bool,
    /// MAP reconstruction's prior ([`EngineOptions::prior`]).
    prior: Option<crate::model::prior::Prior>,
    /// Its memory plan's total ([`MemoryPlan::total_bytes`]).
    planned_bytes: u64,
    device: Arc<Device>,
}

impl Engine {
    /// Allocates every resource of the problem and builds the pipelines of
    /// its lattice.
    pub fn new(device: &Arc<Device>, sampling: Sampling) -> Result<Engine> {
        Self::with_options(device, sampling, EngineOptions::default())
    }

    /// As [`Engine::new`], with room for `iterations_per_submit` iterations per submit.
    pub fn with_slots(device: &Arc<Device>, sampling: Sampling, slots: u32) -> Result<Engine> {
        let options = EngineOptions {
            iterations_per_submit: slots.max(2) - 1,
            ..Default::default()
        };
        Self::with_options(device, sampling, options)
    }

    /// As [`Engine::new`], with the given options.
    pub fn with_options(
        device: &Arc<Device>,
        sampling: Sampling,
        options: EngineOptions,
    ) -> Result<Engine> {
        // SAFETY: no host image.
        unsafe { Self::build(device, sampling, options, None, None) }
    }

    /// As [`Engine::with_options`], with the host application's own image
    /// as the volume: vkem reads and writes the estimate in it, so the host
    /// uses the result where it is, with nothing copied (the append model:
    /// [`Engine::prepare_reconstruction`], [`Engine::iteration_ops`],
    /// [`Engine::record`]). The projections stay in vkem's images: the
    /// engine stores the angles in its own order (subsets, opposite pairs),
    /// so a host's projection image could not be used as it is.
    ///
    /// # Safety
    /// `volume` is a live image of `device` (the one the host lent with
    /// [`Device::from_raw`]) that outlives the engine: `VK_IMAGE_TYPE_3D`,
    /// `VK_FORMAT_R32_SFLOAT`, extent the lattice's storage dimensions
    /// (`sampling.lattice.dims`), one mip level, one array layer, one
    /// sample, optimal tiling, usage including `STORAGE`, `TRANSFER_SRC`
    /// and `TRANSFER_DST`, exclusive sharing on the device's queue family,
    /// bound to device memory, and in layout `VK_IMAGE_LAYOUT_GENERAL`
    /// before the engine is built and whenever vkem's work on it runs
    /// (vkem never transitions it). The host orders its own accesses to it
    /// against vkem's with barriers (vkem's cover only its own work), and
    /// Vulkan gives no way to check these properties of a handle: a wrong
    /// one is undefined behaviour (the validation layer reports most).
    pub unsafe fn with_host_volume(
        device: &Arc<Device>,
        sampling: Sampling,
        options: EngineOptions,
        volume: vk::Image,
    ) -> Result<Engine> {
        // SAFETY: the caller's contract above.
        unsafe { Self::build(device, sampling, options, Some(volume), None) }
    }

    /// As [`Engine::with_options`] with a collimator response
    /// ([`EngineOptions::collimator`]) whose detector face is at
    /// `radii[k]` from the rotation axis in the acquisition's view k (a
    /// non-circular orbit; one radius for all is the orbit's own).
    pub fn with_orbit(
        device: &Arc<Device>,
        sampling: Sampling,
        options: EngineOptions,
        radii: &[f64],
    ) -> Result<Engine> {
        ensure!(
            options.collimator.is_some(),
            "per-view radii without a collimator response (EngineOptions::collimator)"
        );
        // SAFETY: no host image.
        unsafe { Self::build(device, sampling, options, None, Some(radii)) }
    }

    /// The memory plan of the engine [`Engine::with_options`] (or, with
    /// `radii`, [`Engine::with_orbit`]) would build: every resource's
    /// extent and bytes against the device's limits, computed without
    /// allocating anything (`vkem reconstruct --plan`).
    pub fn plan(
        device: &Arc<Device>,
        sampling: &Sampling,
        options: &EngineOptions,
        radii: Option<&[f64]>,
    ) -> Result<MemoryPlan> {
        Ok(Prepared::new(device, sampling, options, radii)?.plan)
    }

    /// # Safety
    /// `host_volume`: [`Engine::with_host_volume`]'s contract.
    unsafe fn build(
        device: &Arc<Device>,
        sampling: Sampling,
        options: EngineOptions,
        host_volume: Option<vk::Image>,
        radii: Option<&[f64]>,
    ) -> Result<Engine> {
        let Prepared {
            slots,
            layout,
            device_sampling,
            pair,
            dispatches,
            psf,
            response,
            plan,
        } = Prepared::new(device, &sampling, &options, radii)?;
        let problem = Prepared::problem_of(
            &device_sampling,
            &dispatches,
            slots,
            &options,
            psf.as_ref(),
            response.as_ref(),
        );
        resources::check_limits(device, &problem)?;
        plan.check()?;
        let resources = Resources::new(
            device,
            &problem,
            std::mem::size_of::<PassConstants>() as u32,
            host_volume,
        )?;
        // The prior's kind and the relative difference's parameters.
        let (prior, prior_gamma, prior_epsilon) = match options.prior.map(|p| p.kind) {
            None => (0, 0.0, 0.0),
            Some(crate::model::prior::PriorKind::Quadratic) => (1, 0.0, 0.0),
            Some(crate::model::prior::PriorKind::RelativeDifference { gamma, epsilon }) => {
                (2, gamma as f32, epsilon as f32)
            }
        };
        let scene = EngineConstants {
            attenuation: dispatches.attenuation,
            psf: dispatches.psf_steps > 0,
            collimator: dispatches.collimator_planes > 0,
            update_projection_total: dispatches.update_projection_total(),
            view_frames: sampling.views.is_some(),
            prior,
            prior_gamma,
            prior_epsilon,
            prior_beta: options
                .prior
                .map_or(0.0, |p| (p.beta / f64::from(options.subsets.max(1))) as f32),
            bsrem: options.bsrem.is_some(),
        };
        let pipelines = Pipelines::new(device, &resources.layout, pair, scene, |pass| {
            dispatches.dispatches(pass)
        })?;
        // One before the first iteration of a submit and one after every
        // phase of each (recording::Phase); time_pass needs fewer.
        let stamps = 1 + (slots - 1) * recording::Phase::ALL.len() as u32;
        let timestamps = match device.timestamp_period_ns {
            Some(_) => Some(Timestamps::new(device, stamps)?),
            None => None,
        };
        let mut commands = Commands::new(device)?;
        resources.initialise_images(device, &mut commands)?;
        let mut engine = Engine {
            sampling,
            angle_order: layout.order,
            pair,
            dispatches,
            slots,
            sensitivity_ready: false,
            subset_stack_ready: false,
            whole_sensitivity: None,
            commands,
            timestamps,
            pipelines,
            resources,
            data_scale: 1.0,
            truth_info: None,
            ray_factors: None,
            background: None,
            figures_of_merit: options.figures_of_merit,
            prior: options.prior,
            planned_bytes: plan.total_bytes(),
            device: device.clone(),
        };
        // Until a volume is uploaded, every slice counts as occupied (so
        // that a forward projection of the images' contents skips nothing).
        let dims = engine.sampling.lattice.dims;
        engine.write_words(
            Resource::SliceOccupancy,
            &transfer::every_slice_occupied(dims),
        )?;
        Ok(engine)
    }

    /// The device memory its resources take by its memory plan (checked
    /// before they were allocated).
    pub fn planned_device_bytes(&self) -> u64 {
        self.planned_bytes
    }

    /// The problem this engine solves.
    pub fn sampling(&self) -> &Sampling {
        &self.sampling
    }

    /// The projector pair whose pipelines it runs.
    pub fn pair(&self) -> PairKey {
        self.pair
    }

    /// The device.
    pub fn device(&self) -> &Arc<Device> {
        &self.device
    }

    /// The workgroup counts of its passes and the forms its forward
    /// projection and gathers take.
    pub fn dispatches(&self) -> &Dispatches {
        &self.dispatches
    }

    /// The dispatch of `pass` on this problem, writing statistics slot `slot`
    /// (for hosts that record vkem's passes themselves).
    pub fn op(&self, pass: Pass, slot: u32) -> Op {
        self.dispatches.op(pass, slot)
    }

    /// Records `ops` into `cmd`, with the barriers [`plan_barriers`] derives.
    /// `cmd` may belong to the caller (append model).
    ///
    /// # Safety
    ///
    /// - `cmd` is a primary command buffer in the recording state, allocated
    ///   on this engine's device from a pool of the queue family the device
    ///   was lent with ([`Device::from_raw`]);
    /// - **entry**: vkem's first operation waits for nothing recorded before
    ///   it. Where the host wrote a resource vkem reads (its own volume
    ///   image, [`Engine::with_host_volume`]), it records a barrier from
    ///   that write to `COMPUTE_SHADER | TRANSFER` with `SHADER_READ |
    ///   SHADER_WRITE | TRANSFER_READ | TRANSFER_WRITE` first;
    /// - **exit**: nothing after the recorded work waits for it. Before the
    ///   host reads or writes a resource vkem wrote, it records a barrier
    ///   from `COMPUTE_SHADER | TRANSFER` with `SHADER_WRITE |
    ///   TRANSFER_WRITE` to its own use (vkem clears and copies with
    ///   transfer commands, so both stages);
    /// - **layouts**: every vkem image, and a host volume image, is in
    ///   `GENERAL` and stays there; the host changes no layout of them;
    /// - the caller does not submit `cmd` while another submission of this
    ///   engine runs, and does not call the engine's own submitting
    ///   methods (`reconstruct`, `upload`, ...) until it has completed;
    /// - **lifetime**: the engine (its images, buffers, pipelines and set)
    ///   outlives every execution of `cmd`: wait for it (a fence) before
    ///   dropping the engine; drop the engine before the lent device's
    ///   handles are destroyed.
    pub unsafe fn record(&self, cmd: vk::CommandBuffer, ops: &[Op]) {
        let d = &self.device.raw;
        let plan = plan_barriers(ops, |pass| {
            self.pair
                .access(pass)
                .expect("an engine's pipelines cover the passes it records")
        });
        // SAFETY: the caller's contract above; every handle used below
        // belongs to this engine.
        unsafe {
            d.cmd_bind_descriptor_sets(
                cmd,
                vk::PipelineBindPoint::COMPUTE,
                self.resources.layout.raw,
                0,
                &[self.resources.set.raw],
                &[],
            );
            for (op, barrier) in ops.iter().zip(plan) {
                if let Some(b) = barrier {
                    let mb = [vk::MemoryBarrier::default()
                        .src_access_mask(b.src_access)
                        .dst_access_mask(b.dst_access)];
                    d.cmd_pipeline_barrier(
                        cmd,
                        b.src_stage,
                        b.dst_stage,
                        vk::DependencyFlags::empty(),
                        &mb,
                        &[],
                        &[],
                    );
                }
                match *op {
                    Op::Dispatch {
                        pass,
                        groups,
                        constants,
                    } => {
                        let constants = PassConstants {
                            data_scale: self.data_scale,
                            log_data_scale: self.data_scale.ln(),
                            ..constants
                        };
                        d.cmd_bind_pipeline(
                            cmd,
                            vk::PipelineBindPoint::COMPUTE,
                            self.pipelines.get(pass).raw,
                        );
                        d.cmd_push_constants(
                            cmd,
                            self.resources.layout.raw,
                            vk::ShaderStageFlags::COMPUTE,
                            0,
                            bytemuck::bytes_of(&constants),
                        );
                        d.cmd_dispatch(cmd, groups[0], groups[1], groups[2]);
                    }
                    Op::Clear(r) => {
                        let buf = self.resources.buffer(r).expect("only buffers are cleared");
                        d.cmd_fill_buffer(cmd, buf.raw, 0, vk::WHOLE_SIZE, 0);
                    }
                    Op::Copy {
                        src,
                        src_z,
                        dst,
                        dst_z,
                        depth,
                    } => {
                        let image =
                            |r: Resource| self.resources.image(r).expect("copies are of images");
                        let [nx, ny, _] = image(src).extent;
                        let layers = vk::ImageSubresourceLayers {
                            aspect_mask: vk::ImageAspectFlags::COLOR,
                            mip_level: 0,
                            base_array_layer: 0,
                            layer_count: 1,
                        };
                        let region = vk::ImageCopy {
                            src_subresource: layers,
                            src_offset: vk::Offset3D {
                                x: 0,
                                y: 0,
                                z: src_z as i32,
                            },
                            dst_subresource: layers,
                            dst_offset: vk::Offset3D {
                                x: 0,
                                y: 0,
                                z: dst_z as i32,
                            },
                            extent: vk::Extent3D {
                                width: nx,
                                height: ny,
                                depth,
                            },
                        };
                        d.cmd_copy_image(
                            cmd,
                            image(src).raw,
                            vk::ImageLayout::GENERAL,
                            image(dst).raw,
                            vk::ImageLayout::GENERAL,
                            &[region],
                        );
                    }
                    Op::Timestamp(n) => {
                        if let Some(ts) = &self.timestamps {
                            d.cmd_write_timestamp(
                                cmd,
                                vk::PipelineStageFlags::BOTTOM_OF_PIPE,
                                ts.pool,
                                n,
                            );
                        }
                    }
                }
            }
        }
    }

    fn run(&mut self, ops: &[Op], what: &str) -> Result<()> {
        let cmd = self.commands.begin()?;
        if let Some(ts) = &self.timestamps {
            // SAFETY: `cmd` is recording; the pool is live and idle.
            unsafe {
                self.device
                    .raw
                    .cmd_reset_query_pool(cmd, ts.pool, 0, ts.count)
            };
        }
        // SAFETY: `cmd` is this engine's own command buffer, recording, and
        // submitted and waited for before anything else runs.
        unsafe { self.record(cmd, ops) };
        self.commands.submit_and_wait(what)
    }

    /// Seconds per run of `pass` (with the prefilter and angle splitting
    /// the recording adds), recorded `repeats` times into one submit on the
    /// current contents (device timestamps when available).
    pub fn time_pass(&mut self, pass: Pass, repeats: u32) -> Result<f64> {
        ensure!(
            repeats >= 1 && repeats < self.slots,
            "repeats must be in 1..{}",
            self.slots
        );
        let stamps = self.timestamps.is_some();
        let mut ops = Vec::new();
        if stamps {
            ops.push(Op::Timestamp(0));
        }
        for n in 0..repeats {
            // Gathers run as the recording splits them (loop budget).
            match pass {
                Pass::Forward => ops.extend(self.dispatches.forward_ops(0)),
                Pass::Backproject => ops.extend(self.dispatches.back_ops(0)),
                Pass::Sensitivity => ops.extend(self.dispatches.sensitivity_ops()),
                _ => ops.push(self.dispatches.op(pass, 0)),
            }
            if stamps {
                ops.push(Op::Timestamp(n + 1));
            }
        }
        let started = Instant::now();
        self.run(&ops, "benchmark")?;
        let wall = started.elapsed().as_secs_f64();
        let per = self.iteration_seconds(repeats, wall)?;
        Ok(per.iter().sum::<f64>() / f64::from(repeats))
    }

    /// `p = A l` for a volume given in storage order.
    pub fn forward(&mut self, volume: &[f32]) -> Result<Vec<f32>> {
        self.upload(Resource::Volume, volume)?;
        let ops = self.dispatches.forward_ops(0);
        self.run(&ops, "forward projection")?;
        self.download(Resource::Model)
    }

    /// The prior's value `R(l)` and gradient `grad R(l)` (storage order,
    /// unscaled by beta) at `volume`, on the device.
    pub fn prior_gradient(&mut self, volume: &[f32]) -> Result<(f64, Vec<f32>)> {
        ensure!(
            self.dispatches.prior,
            "this engine was built without a prior (EngineOptions::prior)"
        );
        self.upload(Resource::Volume, volume)?;
        let mut ops = self.dispatches.prior_ops(0);
        ops.extend(self.dispatches.prior_value_ops(0));
        self.run(&ops, "prior gradient")?;
        let groups = self.dispatches.point_groups() as usize;
        let partials: Vec<f32> = self.download_as(Resource::PriorValues)?;
        let value = partials[..groups].iter().map(|&v| f64::from(v)).sum();
        Ok((value, self.download(Resource::PriorGradient)?))
    }

    /// `b = A^T c` for projections given as `[M][Nv][Nu]`.
    pub fn back(&mut self, projections: &[f32]) -> Result<Vec<f32>> {
        self.upload(Resource::Ratio, projections)?;
        let ops = self.dispatches.back_ops(0);
        self.run(&ops, "back-projection")?;
        self.download(Resource::Backprojection)
    }

    /// Computes `s = A^T 1` on the device (once per geometry).
    pub fn compute_sensitivity(&mut self) -> Result<()> {
        if !self.sensitivity_ready {
            let ops = self.dispatches.sensitivity_ops();
            self.run(&ops, "sensitivity")?;
            self.sensitivity_ready = true;
        }
        Ok(())
    }

    /// Computes every sensitivity a reconstruction uses where it is not
    /// yet, as [`Engine::sensitivities`] but without downloading the
    /// subsets' stack (the whole one is kept on the host with subsets, as
    /// a reconstruction keeps it).
    pub fn prepare_sensitivities(&mut self) -> Result<()> {
        if self.dispatches.subsets.len() > 1 {
            self.sensitivity()?;
            self.prepare_subset_stack()
        } else {
            self.compute_sensitivity()
        }
    }

    /// `s = A^T 1`, downloaded. With a stack of subset sensitivities it is
    /// their sum (in f64, rounded once), which costs no gather of its own.
    /// With subsets it is kept on the host: each sub-iteration overwrites
    /// the image with its subset's.
    pub fn sensitivity(&mut self) -> Result<Vec<f32>> {
        if let Some(whole) = &self.whole_sensitivity {
            return Ok(whole.clone());
        }
        if self.dispatches.subset_sensitivity == SubsetSensitivity::Stored {
            let stack = self.subset_stack()?;
            return Ok(self.whole_of_stack(&stack));
        }
        self.compute_sensitivity()?;
        let whole = self.download(Resource::Sensitivity)?;
        if self.dispatches.subsets.len() > 1 {
            self.whole_sensitivity = Some(whole.clone());
        }
        Ok(whole)
    }

    /// Every sensitivity a reconstruction of this engine uses, computed
    /// where it is not yet: the whole acquisition's and, with stored
    /// subset sensitivities, the stack of the subsets' (in the engine's
    /// subset order). For a cache: [`Engine::set_sensitivities`] gives
    /// them back to an engine of the same problem and options.
    pub fn sensitivities(&mut self) -> Result<Sensitivities> {
        if self.dispatches.subset_sensitivity != SubsetSensitivity::Stored {
            let whole = self.sensitivity()?;
            return Ok(Sensitivities {
                whole,
                subsets: None,
            });
        }
        let stack = self.subset_stack()?;
        let whole = match &self.whole_sensitivity {
            Some(whole) => whole.clone(),
            None => self.whole_of_stack(&stack),
        };
        Ok(Sensitivities {
            whole,
            subsets: Some(stack),
        })
    }

    /// The stack of subset sensitivities, filled where it is not yet,
    /// downloaded.
    fn subset_stack(&mut self) -> Result<Vec<f32>> {
        self.prepare_subset_stack()?;
        self.download(Resource::SubsetSensitivities)
    }

    /// The whole sensitivity as the sum of the subsets' in `stack`, kept
    /// on the host.
    fn whole_of_stack(&mut self, stack: &[f32]) -> Vec<f32> {
        let n = self.sampling.lattice.len();
        let mut sum = vec![0.0f64; n];
        for subset in stack.chunks_exact(n) {
            for (s, &v) in sum.iter_mut().zip(subset) {
                *s += f64::from(v);
            }
        }
        let whole: Vec<f32> = sum.iter().map(|&s| s as f32).collect();
        self.whole_sensitivity = Some(whole.clone());
        whole
    }

    /// Takes the sensitivities [`Engine::sensitivities`] gave for the same
    /// problem and options (checked by size only: the caller keys them).
    pub fn set_sensitivities(&mut self, s: &Sensitivities) -> Result<()> {
        self.upload_sensitivities(s)?;
        if self.dispatches.subsets.len() > 1 {
            self.whole_sensitivity = Some(s.whole.clone());
        }
        Ok(())
    }

    /// Uploads sensitivities into their images, without the host's copy
    /// of the whole one that a reconstruction's start needs (a slab's
    /// window, whose start the slab engine makes, uploads its own every
    /// sub-iteration).
    fn upload_sensitivities(&mut self, s: &Sensitivities) -> Result<()> {
        let stored = self.dispatches.subset_sensitivity == SubsetSensitivity::Stored;
        ensure!(
            s.subsets.is_some() == stored,
            "sensitivities {} a subset stack, this engine {} one",
            if s.subsets.is_some() {
                "with"
            } else {
                "without"
            },
            if stored { "stores" } else { "does not store" }
        );
        self.upload(Resource::Sensitivity, &s.whole)?;
        if let Some(stack) = &s.subsets {
            self.upload(Resource::SubsetSensitivities, stack)?;
            self.subset_stack_ready = true;
        }
        Ok(())
    }

    /// Fills the stack of subset sensitivities (once per engine).
    fn prepare_subset_stack(&mut self) -> Result<()> {
        if !self.subset_stack_ready {
            let ops = self.dispatches.subset_sensitivity_ops();
            if !ops.is_empty() {
                self.run(&ops, "subset sensitivities")?;
            }
            self.subset_stack_ready = true;
            // The image now holds the last subset's.
            self.sensitivity_ready = false;
        }
        Ok(())
    }

    /// Sets the ground truth (storage order, on this engine's lattice) and
    /// optionally the homogeneous region (non-zero inside) for the figures
    /// of merit of every following reconstruction.
    pub fn set_truth(&mut self, truth: &[f32], region: Option<&[f32]>) -> Result<()> {
        ensure!(
            self.figures_of_merit,
            "this engine was built without figures of merit (EngineOptions::figures_of_merit)"
        );
        let n = self.sampling.lattice.len();
        check_truth(truth, region, n)?;
        let inside = match region {
            Some(r) => {
                let mask: Vec<f32> = r.iter().map(|&v| if v > 0.0 { 1.0 } else { 0.0 }).collect();
                self.upload(Resource::Region, &mask)?;
                mask.iter().filter(|&&v| v > 0.0).count() as u64
            }
            None => {
                self.upload(Resource::Region, &vec![0.0; n])?;
                0
            }
        };
        self.upload(Resource::Truth, truth)?;
        let max = truth.iter().fold(0.0f32, |m, &v| m.max(v));
        self.truth_info = Some((f64::from(max), inside));
        Ok(())
    }
}

impl Drop for Engine {
    fn drop(&mut self) {
        // Resources may still be in use by a submission that failed midway.
        let _ = self
            .device
            .wait_idle()
            .context("device wait before teardown");
    }
}
