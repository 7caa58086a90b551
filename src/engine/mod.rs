//! The safe engine of passes on top of [`crate::vk`]: the GPU resources of
//! one problem (a [`Sampling`]), the pipelines of its lattice, and the
//! operations that run on them.
//!
//! Every pass binds the same descriptor set; bindings 0..14 are listed once in
//! `BINDINGS` and in `glsl/include/bindings.glsl`.

pub mod recording;

use crate::geometry::Sampling;
use crate::kernel::{BackProjector, Kernel, Prefilter};
use crate::lattice::LatticeKind;
use crate::mlem::{CorrectionPolicy, IterationRecord, SafetyCounts};
use crate::shaders;
use crate::vk::{
    BindingKind, Bound, Buffer, Commands, ComputePipeline, DescriptorSet, Device, Image3d,
    PipelineLayout, Timestamps,
};
use anyhow::{bail, ensure, Context as _, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;
use recording::{
    mlem_ops, plan_barriers, Dispatches, Op, Pass, PassConstants, PrefilterDispatch, Resource,
};
use std::sync::Arc;
use std::time::Instant;

/// The shared descriptor set: binding i has kind BINDINGS[i].
const BINDINGS: [BindingKind; 17] = [
    BindingKind::Uniform,      // 0 sampling constants
    BindingKind::Storage,      // 1 angle table
    BindingKind::StorageImage, // 2 volume
    BindingKind::StorageImage, // 3 back-projection
    BindingKind::StorageImage, // 4 sensitivity
    BindingKind::StorageImage, // 5 measured (Nu x Nv x M)
    BindingKind::StorageImage, // 6 model
    BindingKind::StorageImage, // 7 ratio
    BindingKind::Storage,      // 8 log-likelihood partials
    BindingKind::Storage,      // 9 counters
    BindingKind::StorageImage, // 10 ground truth
    BindingKind::StorageImage, // 11 homogeneous region
    BindingKind::Storage,      // 12 figure-of-merit partials
    BindingKind::StorageImage, // 13 prefilter coefficients
    BindingKind::Storage,      // 14 prefilter factors (Thomas) or weights (Chebyshev)
    BindingKind::StorageImage, // 15 Chebyshev prefilter iterate A
    BindingKind::StorageImage, // 16 Chebyshev prefilter iterate B
];

/// Workgroup sizes, as declared in the shaders.
const RAY_GROUP: [u32; 2] = [8, 8];
const LATTICE_GROUP: u32 = 4;
const CORRECTION_GROUP: u32 = 256;
/// Upper bound on correction workgroups (each strides over the data).
const MAX_CORRECTION_GROUPS: u32 = 1024;
/// Counters per statistics slot (`COUNTERS_PER_SLOT`).
const COUNTERS_PER_SLOT: u32 = 5;

/// MLEM run settings.
#[derive(Clone, Copy, Debug)]
pub struct MlemSettings {
    pub iterations: u32,
    /// Value of the positive start estimate.
    pub initial: f32,
    /// Iterations recorded into one command buffer and submitted together.
    pub iterations_per_submit: u32,
    pub policy: CorrectionPolicy,
}

impl Default for MlemSettings {
    fn default() -> Self {
        MlemSettings {
            iterations: 10,
            initial: 1.0,
            iterations_per_submit: 8,
            policy: CorrectionPolicy::default(),
        }
    }
}

/// The SPIR-V of the forward and back-projection passes of a problem.
fn shader_pair(
    lattice: LatticeKind,
    kernel: Kernel,
    back: BackProjector,
) -> (shaders::ShaderVariant, shaders::ShaderVariant) {
    use shaders::*;
    let forward = match (lattice, kernel) {
        (LatticeKind::Cc, Kernel::Nearest) => FORWARD_CC,
        (LatticeKind::Bcc, Kernel::Nearest) => FORWARD_BCC,
        (LatticeKind::Cc, Kernel::Trilinear) => FORWARD_CC_TRILINEAR,
        (LatticeKind::Cc, Kernel::CubicBspline) => FORWARD_CC_CUBIC,
        (LatticeKind::Cc, Kernel::CubicPrefiltered) => FORWARD_CC_CUBIC_PREFILTERED,
        (LatticeKind::Bcc, Kernel::LinearBox) => FORWARD_BCC_LINEAR_BOX,
        (LatticeKind::Bcc, Kernel::QuinticBox) => FORWARD_BCC_QUINTIC_BOX,
        (LatticeKind::Bcc, Kernel::QuinticBoxPrefiltered) => FORWARD_BCC_QUINTIC_BOX_PREFILTERED,
        _ => unreachable!("Sampling admits only the lattice's kernels"),
    };
    let backward = match (back, lattice, kernel) {
        (BackProjector::VoxelDriven, LatticeKind::Cc, _) => BACKPROJECT_VOXEL_CC,
        (BackProjector::VoxelDriven, LatticeKind::Bcc, _) => BACKPROJECT_VOXEL_BCC,
        (BackProjector::Matched, LatticeKind::Cc, Kernel::Nearest) => BACKPROJECT_CC,
        (BackProjector::Matched, LatticeKind::Bcc, Kernel::Nearest) => BACKPROJECT_BCC,
        (BackProjector::Matched, LatticeKind::Cc, Kernel::Trilinear) => BACKPROJECT_CC_TRILINEAR,
        // The prefilter is applied after the cubic gather (recording.rs).
        (
            BackProjector::Matched,
            LatticeKind::Cc,
            Kernel::CubicBspline | Kernel::CubicPrefiltered,
        ) => BACKPROJECT_CC_CUBIC,
        (BackProjector::Matched, LatticeKind::Bcc, Kernel::LinearBox) => BACKPROJECT_BCC_LINEAR_BOX,
        // The prefilter is applied after the quintic gather (recording.rs).
        (
            BackProjector::Matched,
            LatticeKind::Bcc,
            Kernel::QuinticBox | Kernel::QuinticBoxPrefiltered,
        ) => BACKPROJECT_BCC_QUINTIC_BOX,
        _ => unreachable!("Sampling admits only the lattice's kernels"),
    };
    (forward, backward)
}

/// How to build an [`Engine`].
#[derive(Clone, Copy, Debug)]
pub struct EngineOptions {
    /// The back-projector paired with the sampling's forward kernel.
    pub back_projector: BackProjector,
    /// Most iterations recorded into one submit.
    pub iterations_per_submit: u32,
    /// Allocate a ground truth and a region and track RMSE, PSNR and the
    /// region's variance every iteration (see [`Engine::set_truth`]).
    pub figures_of_merit: bool,
}

impl Default for EngineOptions {
    fn default() -> Self {
        EngineOptions {
            back_projector: BackProjector::Matched,
            iterations_per_submit: MlemSettings::default().iterations_per_submit,
            figures_of_merit: false,
        }
    }
}

/// The ground truth's figures of merit for one estimate.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Figures {
    pub rmse: f64,
    pub psnr_db: f64,
    /// Sample variance of the estimate in the region (its truth is constant there).
    pub region_variance: Option<f64>,
    /// RMSE over the region only (away from the edges that dominate `rmse`).
    pub region_rmse: Option<f64>,
}

/// What a reconstruction returns.
pub struct MlemResult {
    pub volume: Vec<f32>,
    /// Log-likelihood of the start estimate.
    pub initial_log_likelihood: f64,
    pub records: Vec<IterationRecord>,
}

struct Pipelines {
    forward: ComputePipeline,
    backproject: ComputePipeline,
    sensitivity: ComputePipeline,
    correction: ComputePipeline,
    update: ComputePipeline,
    metrics: ComputePipeline,
    /// Separable prefilter passes by (target, axis), `3 target + axis`, or
    /// Chebyshev steps by (target, role), `5 target + role`; empty without a
    /// prefilter.
    prefilter: Vec<ComputePipeline>,
}

impl Pipelines {
    fn get(&self, pass: Pass) -> &ComputePipeline {
        match pass {
            Pass::Forward => &self.forward,
            Pass::Backproject => &self.backproject,
            Pass::Sensitivity => &self.sensitivity,
            Pass::Correction => &self.correction,
            Pass::Update => &self.update,
            Pass::Metrics => &self.metrics,
            Pass::Prefilter(target, axis) => &self.prefilter[3 * target as usize + axis as usize],
            Pass::Chebyshev(target, role) => &self.prefilter[5 * target as usize + role as usize],
        }
    }
}

/// The GPU state of one problem.
pub struct Engine {
    sampling: Sampling,
    dispatches: Dispatches,
    slots: u32,
    sensitivity_ready: bool,
    commands: Commands,
    timestamps: Option<Timestamps>,
    set: DescriptorSet,
    pipelines: Pipelines,
    layout: PipelineLayout,
    _constants: Buffer,
    _angles: Buffer,
    volume: Image3d,
    backprojection: Image3d,
    sensitivity: Image3d,
    measured: Image3d,
    model: Image3d,
    ratio: Image3d,
    loglik: Buffer,
    counters: Buffer,
    truth: Image3d,
    region: Image3d,
    metrics: Buffer,
    coefficients: Image3d,
    iterate_a: Image3d,
    iterate_b: Image3d,
    _prefilter_factors: Buffer,
    /// The power of two the measured data are divided by during
    /// [`Engine::reconstruct`] (1 otherwise).
    data_scale: f32,
    /// Set by [`Engine::set_truth`]: (largest truth value, region size).
    truth_info: Option<(f64, u64)>,
    figures_of_merit: bool,
    device: Arc<Device>,
}

fn ceil_div(a: u32, b: u32) -> u32 {
    a.div_ceil(b)
}

/// RMSE, PSNR and region variance from the sums the metrics pass computes:
/// sum of squared errors over `n` points, largest truth value, region size,
/// and the sum and sum of squares of the error over the region.
fn figures_from_sums(sq: f64, n: f64, max: f64, inside: u64, rsum: f64, rsq: f64) -> Figures {
    let rmse = (sq / n).sqrt();
    let region_variance = (inside >= 2).then(|| {
        let m = inside as f64;
        ((rsq - rsum * rsum / m) / (m - 1.0)).max(0.0)
    });
    Figures {
        rmse,
        psnr_db: 20.0 * (max / rmse).log10(),
        region_variance,
        region_rmse: (inside >= 1).then(|| (rsq / inside as f64).sqrt()),
    }
}

/// The figures of merit computed on the host (f64): the oracle of the
/// metrics pass and the figures of the start estimate.
pub fn host_figures(volume: &[f32], truth: &[f32], region: Option<&[f32]>) -> Figures {
    let mut sums = [0.0f64; 3];
    let mut inside = 0u64;
    for (i, (&l, &t)) in volume.iter().zip(truth).enumerate() {
        let d = f64::from(l) - f64::from(t);
        sums[0] += d * d;
        if region.is_some_and(|r| r[i] > 0.0) {
            inside += 1;
            sums[1] += d;
            sums[2] += d * d;
        }
    }
    let max = truth.iter().fold(0.0f32, |m, &v| m.max(v));
    figures_from_sums(
        sums[0],
        volume.len() as f64,
        f64::from(max),
        inside,
        sums[1],
        sums[2],
    )
}

/// The power of two nearest the mean of the positive values (1 when there
/// are none): dividing by it is exact in f32.
pub fn data_scale(measured: &[f32]) -> f32 {
    let (sum, n) = measured
        .iter()
        .filter(|&&v| v > 0.0)
        .fold((0.0f64, 0u64), |(s, n), &v| (s + f64::from(v), n + 1));
    if n == 0 {
        return 1.0;
    }
    let exponent = (sum / n as f64).log2().round().clamp(-120.0, 120.0);
    2f32.powi(exponent as i32)
}

/// Loop iterations one shader invocation may run: lavapipe (llvmpipe) ends
/// every loop of an invocation once their iterations together reach 65535
/// (LP_MAX_TGSI_LOOP_ITERATIONS), silently; GPUs have no such limit, but
/// bounded invocations also stay clear of their watchdogs.
pub const LOOP_BUDGET: u64 = 60_000;

/// Upper bound on the loop iterations of one gather invocation per angle.
fn gather_iterations_per_angle(sampling: &Sampling) -> u64 {
    let c = &sampling.constants;
    let rays = u64::from(c.rays);
    let reach = |half: f32, margin: f32, pitch: f32| -> u64 {
        (2.0 * (half + margin) / pitch).floor() as u64 + 2
    };
    let sub_u = if c.rays > 1 { 0.5 * c.du } else { 0.0 };
    let sub_v = if c.rays > 1 { 0.5 * c.dv } else { 0.0 };
    let rows = reach(c.cell_half_v, c.margin + sub_v, c.dv);
    let widest = |f: fn(&crate::geometry::AngleEntry) -> f32| {
        sampling.angle_table.iter().map(f).fold(0.0f32, f32::max)
    };
    let pixels = reach(widest(|e| e.cell_half_u), c.margin + sub_u, c.du);
    let samples = reach(widest(|e| e.cell_half_t), c.margin, c.dt);
    1 + rows * (1 + pixels * (1 + rays * (1 + rays * (1 + samples))))
}

/// Angles per gather dispatch: as many as keep one invocation within
/// [`LOOP_BUDGET`] (the voxel-driven back-projector runs one iteration per angle).
fn angles_per_gather(sampling: &Sampling, back: BackProjector) -> u32 {
    let per_angle = match back {
        BackProjector::Matched => gather_iterations_per_angle(sampling),
        BackProjector::VoxelDriven => 1,
    };
    ((LOOP_BUDGET / per_angle.max(1)) as u32).clamp(1, sampling.constants.n_angles)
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
    rays * (1 + u64::from(c.n_samples) * (1 + per_sample)) + u64::from(c.rays)
}

/// Checks a problem against the device's limits before anything is allocated.
pub fn check_limits(
    device: &Device,
    sampling: &Sampling,
    slots: u32,
    figures_of_merit: bool,
) -> Result<()> {
    let l = &device.info.limits;
    let dims = sampling.lattice.dims;
    let max3d = l.max_image_dimension3_d;
    for (axis, n) in ["x", "y", "z"].iter().zip(dims) {
        ensure!(
            n <= max3d,
            "lattice storage {dims:?}: {n} texels along {axis} exceeds the device's \
             maxImageDimension3D = {max3d}"
        );
    }
    let data_bytes = sampling.geometry.len() as u64 * 4;
    let g = &sampling.geometry;
    for (what, n) in [
        ("Nu", g.nu),
        ("Nv", g.nv),
        ("angles", g.angles.len() as u32),
    ] {
        ensure!(
            n <= max3d,
            "the projection set is stored as a 3D image of Nu x Nv x angles = {} x {} x {}: \
             {what} = {n} exceeds the device's maxImageDimension3D = {max3d}",
            g.nu,
            g.nv,
            g.angles.len()
        );
    }
    ensure!(
        sampling.geometry.len() < u32::MAX as usize,
        "projection set of {} values exceeds 2^32 - 1",
        sampling.geometry.len()
    );
    let counts = l.max_compute_work_group_count;
    let m = sampling.geometry.angles.len() as u32;
    ensure!(
        m <= counts[2],
        "{m} angles exceed the device's maxComputeWorkGroupCount[2] = {}",
        counts[2]
    );
    // A single gather angle or forward ray beyond lavapipe's loop limit
    // would come out silently short: refuse it there.
    if device.info.name.contains("llvmpipe") {
        let gather = gather_iterations_per_angle(sampling);
        let forward = forward_iterations(sampling);
        ensure!(
            gather <= 65_535 && forward <= 65_535,
            "on lavapipe one shader invocation stops after 65535 loop iterations, and this \
             problem needs up to {} (a basis function's footprint of one angle: {gather}; one \
             pixel's rays: {forward}); use a larger step, fewer rays per pixel or a coarser \
             detector, or a GPU",
            gather.max(forward)
        );
    }
    let volume_bytes = sampling.lattice.len() as u64 * 4;
    let prefilter_volumes = match sampling.kernel.prefilter() {
        None => 0,
        Some(Prefilter::CubicSpline) => 1,
        // The coefficients and the two Chebyshev iterates.
        Some(Prefilter::QuinticBox) => 3,
    };
    let volumes = 3 + if figures_of_merit { 2 } else { 0 } + prefilter_volumes;
    let total = volumes * volume_bytes
        + 3 * data_bytes
        + u64::from(slots) * u64::from(MAX_CORRECTION_GROUPS + COUNTERS_PER_SLOT) * 4;
    let heap = device.info.heap_bytes;
    ensure!(
        total <= heap,
        "the problem needs {total} bytes of device memory ({volumes} volumes of {volume_bytes}, \
         3 projection sets of {data_bytes}) but the device's largest heap has {heap}"
    );
    Ok(())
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
        let slots = options.iterations_per_submit.max(1) + 1;
        check_limits(device, &sampling, slots, options.figures_of_merit)?;
        let c = &sampling.constants;
        let n_data = sampling.geometry.len() as u32;
        let correction_groups = ceil_div(n_data, CORRECTION_GROUP).clamp(1, MAX_CORRECTION_GROUPS);
        let dispatches = Dispatches {
            forward: [
                ceil_div(c.nu, RAY_GROUP[0]),
                ceil_div(c.nv, RAY_GROUP[1]),
                c.n_angles,
            ],
            lattice: [c.nx, c.ny, c.nz].map(|n| ceil_div(n, LATTICE_GROUP)),
            correction: [correction_groups, 1, 1],
            metrics: [
                ceil_div(c.nx, LATTICE_GROUP),
                ceil_div(c.ny, LATTICE_GROUP),
                1,
            ],
            prefilter: sampling.kernel.prefilter().map(|p| match p {
                Prefilter::CubicSpline => {
                    let g =
                        |a: u32, b: u32| [ceil_div(a, RAY_GROUP[0]), ceil_div(b, RAY_GROUP[1]), 1];
                    PrefilterDispatch::Lines([g(c.ny, c.nz), g(c.nx, c.nz), g(c.nx, c.ny)])
                }
                Prefilter::QuinticBox => PrefilterDispatch::Chebyshev {
                    steps: crate::kernel::QUINTIC_PREFILTER_STEPS,
                },
            }),
            prefilter_back: sampling.kernel.prefiltered()
                && options.back_projector == BackProjector::Matched,
            angles: c.n_angles,
            angles_per_gather: angles_per_gather(&sampling, options.back_projector),
            n_data,
        };
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER
            | vk::BufferUsageFlags::TRANSFER_SRC
            | vk::BufferUsageFlags::TRANSFER_DST;
        let gpu = MemoryLocation::GpuOnly;
        let constants = Buffer::with_data(
            device,
            "sampling constants",
            bytemuck::bytes_of(&sampling.constants),
            vk::BufferUsageFlags::UNIFORM_BUFFER,
        )?;
        let angles = Buffer::with_data(
            device,
            "angle table",
            bytemuck::cast_slice(&sampling.angle_table),
            vk::BufferUsageFlags::STORAGE_BUFFER,
        )?;
        let dims = sampling.lattice.dims;
        let volume = Image3d::new(device, "volume", dims)?;
        let backprojection = Image3d::new(device, "back-projection", dims)?;
        let sensitivity = Image3d::new(device, "sensitivity", dims)?;
        // Projection sets are images, so that no storage-buffer range limits them.
        let stack = [c.nu, c.nv, c.n_angles];
        let measured = Image3d::new(device, "measured projections", stack)?;
        let model = Image3d::new(device, "model projections", stack)?;
        let ratio = Image3d::new(device, "correction ratios", stack)?;
        let loglik = Buffer::new(
            device,
            "log-likelihood partials",
            u64::from(slots * correction_groups) * 4,
            storage,
            gpu,
        )?;
        let counters = Buffer::new(
            device,
            "safety counters",
            u64::from(slots * COUNTERS_PER_SLOT) * 4,
            storage,
            gpu,
        )?;
        // Without figures of merit the truth and region are 1-texel stand-ins
        // that keep the descriptor set complete; the metrics pass never runs.
        let fom_dims = if options.figures_of_merit {
            dims
        } else {
            [1, 1, 1]
        };
        let truth = Image3d::new(device, "ground truth", fom_dims)?;
        let region = Image3d::new(device, "homogeneous region", fom_dims)?;
        let metric_groups = if options.figures_of_merit {
            u64::from(dispatches.metrics[0] * dispatches.metrics[1])
        } else {
            1
        };
        let prefiltered = sampling.kernel.prefiltered();
        let coefficients = Image3d::new(
            device,
            "prefilter coefficients",
            if prefiltered { dims } else { [1, 1, 1] },
        )?;
        let chebyshev = sampling.kernel.prefilter() == Some(Prefilter::QuinticBox);
        let iterate_dims = if chebyshev { dims } else { [1, 1, 1] };
        let iterate_a = Image3d::new(device, "prefilter iterate A", iterate_dims)?;
        let iterate_b = Image3d::new(device, "prefilter iterate B", iterate_dims)?;
        let factors: Vec<[f32; 2]> = match sampling.kernel.prefilter() {
            Some(Prefilter::CubicSpline) => dims
                .iter()
                .flat_map(|&n| crate::kernel::prefilter_factors(n))
                .collect(),
            Some(Prefilter::QuinticBox) => {
                let (gamma, omega) = crate::kernel::quintic_prefilter_weights();
                omega.iter().map(|&w| [gamma as f32, w as f32]).collect()
            }
            None => vec![[0.0; 2]],
        };
        let prefilter_factors = Buffer::with_data(
            device,
            "prefilter factors",
            bytemuck::cast_slice(&factors),
            vk::BufferUsageFlags::STORAGE_BUFFER,
        )?;
        let metrics = Buffer::new(
            device,
            "figure-of-merit partials",
            u64::from(slots) * metric_groups * 16,
            storage,
            gpu,
        )?;

        let layout = PipelineLayout::new(
            device,
            &BINDINGS,
            std::mem::size_of::<PassConstants>() as u32,
        )?;
        let set = DescriptorSet::new(
            device,
            &layout,
            &[
                Bound::Buffer(&constants),
                Bound::Buffer(&angles),
                Bound::Image(&volume),
                Bound::Image(&backprojection),
                Bound::Image(&sensitivity),
                Bound::Image(&measured),
                Bound::Image(&model),
                Bound::Image(&ratio),
                Bound::Buffer(&loglik),
                Bound::Buffer(&counters),
                Bound::Image(&truth),
                Bound::Image(&region),
                Bound::Buffer(&metrics),
                Bound::Image(&coefficients),
                Bound::Buffer(&prefilter_factors),
                Bound::Image(&iterate_a),
                Bound::Image(&iterate_b),
            ],
        )?;
        let (fwd, back) = shader_pair(
            sampling.lattice.kind,
            sampling.kernel,
            options.back_projector,
        );
        let yes = 1u32.to_le_bytes();
        let policy = CorrectionPolicy::default();
        let pipelines = Pipelines {
            forward: ComputePipeline::new(device, &layout, fwd.name, fwd.spirv, &[])?,
            backproject: ComputePipeline::new(device, &layout, back.name, back.spirv, &[])?,
            sensitivity: ComputePipeline::new(device, &layout, back.name, back.spirv, &[(0, yes)])?,
            correction: ComputePipeline::new(
                device,
                &layout,
                shaders::CORRECTION.name,
                shaders::CORRECTION.spirv,
                &[
                    (0, policy.model_floor.to_le_bytes()),
                    (1, policy.ratio_cap.to_le_bytes()),
                ],
            )?,
            update: ComputePipeline::new(
                device,
                &layout,
                shaders::UPDATE.name,
                shaders::UPDATE.spirv,
                &[],
            )?,
            metrics: ComputePipeline::new(
                device,
                &layout,
                shaders::METRICS.name,
                shaders::METRICS.spirv,
                &[],
            )?,
            prefilter: {
                // (shader, stages per target). Both shaders take the stage
                // (the axis, or the Chebyshev step's role) as specialisation
                // constant 0 and the target as 1.
                let (shader, per_target) = match sampling.kernel.prefilter() {
                    Some(Prefilter::CubicSpline) => (shaders::PREFILTER, 3u32),
                    Some(Prefilter::QuinticBox) => (shaders::PREFILTER_BCC, 5u32),
                    None => (shaders::PREFILTER, 0u32),
                };
                let mut v = Vec::with_capacity(3 * per_target as usize);
                for target in 0u32..3 {
                    for stage in 0..per_target {
                        v.push(ComputePipeline::new(
                            device,
                            &layout,
                            shader.name,
                            shader.spirv,
                            &[(0, stage.to_le_bytes()), (1, target.to_le_bytes())],
                        )?);
                    }
                }
                v
            },
        };
        let timestamps = match device.timestamp_period_ns {
            Some(_) => Some(Timestamps::new(device, slots)?),
            None => None,
        };
        let mut engine = Engine {
            sampling,
            dispatches,
            slots,
            sensitivity_ready: false,
            commands: Commands::new(device)?,
            timestamps,
            set,
            pipelines,
            layout,
            _constants: constants,
            _angles: angles,
            volume,
            backprojection,
            sensitivity,
            measured,
            model,
            ratio,
            loglik,
            counters,
            truth,
            region,
            metrics,
            coefficients,
            iterate_a,
            iterate_b,
            _prefilter_factors: prefilter_factors,
            data_scale: 1.0,
            truth_info: None,
            figures_of_merit: options.figures_of_merit,
            device: device.clone(),
        };
        engine.initialise_images()?;
        Ok(engine)
    }

    /// The problem this engine solves.
    pub fn sampling(&self) -> &Sampling {
        &self.sampling
    }

    /// The device.
    pub fn device(&self) -> &Arc<Device> {
        &self.device
    }

    /// Moves the images to GENERAL layout once; they stay there.
    fn initialise_images(&mut self) -> Result<()> {
        let cmd = self.commands.begin()?;
        let barriers: Vec<_> = [
            &self.volume,
            &self.backprojection,
            &self.sensitivity,
            &self.truth,
            &self.region,
            &self.coefficients,
            &self.iterate_a,
            &self.iterate_b,
            &self.measured,
            &self.model,
            &self.ratio,
        ]
        .iter()
        .map(|img| {
            vk::ImageMemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::empty())
                .dst_access_mask(vk::AccessFlags::MEMORY_READ | vk::AccessFlags::MEMORY_WRITE)
                .old_layout(vk::ImageLayout::UNDEFINED)
                .new_layout(vk::ImageLayout::GENERAL)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .image(img.raw)
                .subresource_range(Image3d::range())
        })
        .collect();
        // SAFETY: `cmd` is recording; the images are live and unused.
        unsafe {
            self.device.raw.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::TOP_OF_PIPE,
                vk::PipelineStageFlags::ALL_COMMANDS,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &barriers,
            );
        }
        self.commands.submit_and_wait("image initialisation")
    }

    fn image(&self, r: Resource) -> Option<&Image3d> {
        match r {
            Resource::Volume => Some(&self.volume),
            Resource::Backprojection => Some(&self.backprojection),
            Resource::Sensitivity => Some(&self.sensitivity),
            Resource::Truth => Some(&self.truth),
            Resource::Region => Some(&self.region),
            Resource::Coefficients => Some(&self.coefficients),
            Resource::IterateA => Some(&self.iterate_a),
            Resource::IterateB => Some(&self.iterate_b),
            Resource::Measured => Some(&self.measured),
            Resource::Model => Some(&self.model),
            Resource::Ratio => Some(&self.ratio),
            _ => None,
        }
    }

    fn buffer(&self, r: Resource) -> Option<&Buffer> {
        match r {
            Resource::LogLikelihood => Some(&self.loglik),
            Resource::Counters => Some(&self.counters),
            Resource::Metrics => Some(&self.metrics),
            _ => None,
        }
    }

    /// A full barrier between transfers and compute work in a helper submit.
    fn full_barrier(&self, cmd: vk::CommandBuffer) {
        let b = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::MEMORY_WRITE)
            .dst_access_mask(vk::AccessFlags::MEMORY_READ | vk::AccessFlags::MEMORY_WRITE)];
        // SAFETY: `cmd` is recording.
        unsafe {
            self.device.raw.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::ALL_COMMANDS,
                vk::PipelineStageFlags::ALL_COMMANDS,
                vk::DependencyFlags::empty(),
                &b,
                &[],
                &[],
            )
        };
    }

    /// Uploads f32 values into an image or buffer resource.
    pub fn upload(&mut self, r: Resource, values: &[f32]) -> Result<()> {
        let expected = self.resource_len(r);
        ensure!(
            values.len() == expected,
            "{r:?}: {} values given, {expected} expected",
            values.len()
        );
        let staging = Buffer::with_data(
            &self.device,
            "upload staging",
            bytemuck::cast_slice(values),
            vk::BufferUsageFlags::TRANSFER_SRC,
        )?;
        let cmd = self.commands.begin()?;
        self.full_barrier(cmd);
        // SAFETY: `cmd` is recording; source and destination are live and
        // large enough; images are in GENERAL layout.
        unsafe {
            if let Some(img) = self.image(r) {
                self.device.raw.cmd_copy_buffer_to_image(
                    cmd,
                    staging.raw,
                    img.raw,
                    vk::ImageLayout::GENERAL,
                    &[img.copy_region()],
                );
            } else if let Some(buf) = self.buffer(r) {
                let region = vk::BufferCopy {
                    src_offset: 0,
                    dst_offset: 0,
                    size: (values.len() * 4) as u64,
                };
                self.device
                    .raw
                    .cmd_copy_buffer(cmd, staging.raw, buf.raw, &[region]);
            }
        }
        self.full_barrier(cmd);
        self.commands.submit_and_wait("upload")?;
        if r == Resource::Sensitivity {
            self.sensitivity_ready = true;
        }
        Ok(())
    }

    /// Downloads an image or buffer resource as f32 values.
    pub fn download(&mut self, r: Resource) -> Result<Vec<f32>> {
        self.download_as(r)
    }

    /// Downloads a resource as 4-byte values of type `T`.
    fn download_as<T: bytemuck::Pod>(&mut self, r: Resource) -> Result<Vec<T>> {
        let n = self.resource_len(r);
        let staging = Buffer::new(
            &self.device,
            "download staging",
            (n * 4) as u64,
            vk::BufferUsageFlags::TRANSFER_DST,
            MemoryLocation::GpuToCpu,
        )?;
        let cmd = self.commands.begin()?;
        self.full_barrier(cmd);
        // SAFETY: as in `upload`, in the other direction.
        unsafe {
            if let Some(img) = self.image(r) {
                self.device.raw.cmd_copy_image_to_buffer(
                    cmd,
                    img.raw,
                    vk::ImageLayout::GENERAL,
                    staging.raw,
                    &[img.copy_region()],
                );
            } else if let Some(buf) = self.buffer(r) {
                let region = vk::BufferCopy {
                    src_offset: 0,
                    dst_offset: 0,
                    size: (n * 4) as u64,
                };
                self.device
                    .raw
                    .cmd_copy_buffer(cmd, buf.raw, staging.raw, &[region]);
            }
        }
        self.full_barrier(cmd);
        self.commands.submit_and_wait("download")?;
        let bytes = staging.read()?;
        Ok(bytemuck::pod_collect_to_vec(&bytes[..n * 4]))
    }

    fn resource_len(&self, r: Resource) -> usize {
        match r {
            Resource::Volume | Resource::Backprojection | Resource::Sensitivity => {
                self.sampling.lattice.len()
            }
            Resource::Measured | Resource::Model | Resource::Ratio => self.sampling.geometry.len(),
            Resource::LogLikelihood => (self.slots * self.dispatches.correction[0]) as usize,
            Resource::Counters => (self.slots * COUNTERS_PER_SLOT) as usize,
            Resource::Truth | Resource::Region => self.truth.texel_count(),
            Resource::Coefficients => self.coefficients.texel_count(),
            Resource::IterateA | Resource::IterateB => self.iterate_a.texel_count(),
            Resource::Metrics => (self.metrics.size / 4) as usize,
        }
    }

    /// The dispatch of `pass` on this problem, writing statistics slot `slot`
    /// (for hosts that record vkem's passes themselves).
    pub fn op(&self, pass: Pass, slot: u32) -> Op {
        self.dispatches.op(pass, slot)
    }

    /// Records `ops` into `cmd`, with the barriers [`plan_barriers`] derives.
    /// `cmd` may belong to the caller (append model): it must be recording,
    /// on this engine's device, and the caller orders its own work around it.
    pub fn record(&self, cmd: vk::CommandBuffer, ops: &[Op]) {
        let d = &self.device.raw;
        let plan = plan_barriers(ops);
        // SAFETY: `cmd` is in the recording state (caller's contract); every
        // handle used below belongs to this engine and outlives the submission
        // because the engine waits for it (or the caller does, in the append model).
        unsafe {
            d.cmd_bind_descriptor_sets(
                cmd,
                vk::PipelineBindPoint::COMPUTE,
                self.layout.raw,
                0,
                &[self.set.raw],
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
                            self.layout.raw,
                            vk::ShaderStageFlags::COMPUTE,
                            0,
                            bytemuck::bytes_of(&constants),
                        );
                        d.cmd_dispatch(cmd, groups[0], groups[1], groups[2]);
                    }
                    Op::Clear(r) => {
                        let buf = self.buffer(r).expect("only buffers are cleared");
                        d.cmd_fill_buffer(cmd, buf.raw, 0, vk::WHOLE_SIZE, 0);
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
        self.record(cmd, ops);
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

    /// The constant start whose forward projection has the data's total
    /// counts: `sum(y) / sum(A 1)` (one extra forward projection).
    pub fn count_matched_start(&mut self, measured: &[f32]) -> Result<f32> {
        let ones = vec![1.0f32; self.sampling.lattice.len()];
        let model: f64 = self.forward(&ones)?.iter().map(|&v| f64::from(v)).sum();
        let counts: f64 = measured.iter().map(|&v| f64::from(v)).sum();
        ensure!(
            model > 0.0,
            "no ray meets the lattice: the geometry sees nothing to reconstruct"
        );
        ensure!(
            counts > 0.0,
            "the measured projections are all zero: no count-matched start exists"
        );
        Ok((counts / model) as f32)
    }

    /// `p = A l` for a volume given in storage order.
    pub fn forward(&mut self, volume: &[f32]) -> Result<Vec<f32>> {
        self.upload(Resource::Volume, volume)?;
        let ops = self.dispatches.forward_ops(0);
        self.run(&ops, "forward projection")?;
        self.download(Resource::Model)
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

    /// `s = A^T 1`, downloaded.
    pub fn sensitivity(&mut self) -> Result<Vec<f32>> {
        self.compute_sensitivity()?;
        self.download(Resource::Sensitivity)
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
        ensure!(
            truth.len() == n,
            "ground truth has {} values, the lattice {n}",
            truth.len()
        );
        if let Some((i, v)) = truth.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            bail!("ground truth: value {v} at index {i} is not finite");
        }
        let inside = match region {
            Some(r) => {
                ensure!(
                    r.len() == n,
                    "region has {} values, the lattice {n}",
                    r.len()
                );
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

    /// MLEM from the constant start `settings.initial`; `progress(done,
    /// total)` is called after every submit.
    pub fn reconstruct(
        &mut self,
        measured: &[f32],
        settings: &MlemSettings,
        progress: impl FnMut(u32, u32),
    ) -> Result<MlemResult> {
        ensure!(
            settings.initial.is_finite() && settings.initial > 0.0,
            "the start value must be positive and finite, got {}",
            settings.initial
        );
        let start = vec![settings.initial; self.sampling.lattice.len()];
        self.reconstruct_from(measured, &start, settings, progress)
    }

    /// MLEM from a start volume in storage order (`settings.initial` is not
    /// used). The start must be finite and non-negative and not all zero;
    /// its zeros stay zero (the update is multiplicative), which is how a
    /// start can carry a support or continue an earlier reconstruction.
    pub fn reconstruct_from(
        &mut self,
        measured: &[f32],
        start: &[f32],
        settings: &MlemSettings,
        mut progress: impl FnMut(u32, u32),
    ) -> Result<MlemResult> {
        ensure!(settings.iterations > 0, "iterations must be at least 1");
        let lattice = &self.sampling.lattice;
        ensure!(
            start.len() == lattice.len(),
            "the start volume has {} values but the lattice {:?} has {}",
            start.len(),
            lattice.dims,
            lattice.len()
        );
        if let Some(i) = start.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            let n = start
                .iter()
                .filter(|v| !(v.is_finite() && **v >= 0.0))
                .count();
            bail!(
                "the start volume has {n} negative or non-finite values; the first is {} at \
                 texel {:?} (index {i})",
                start[i],
                lattice.texel(i)
            );
        }
        let largest = start.iter().fold(0.0f32, |m, &v| m.max(v));
        ensure!(
            largest > 0.0,
            "the start volume is zero everywhere, and MLEM's multiplicative update keeps it zero"
        );
        ensure!(
            settings.policy == CorrectionPolicy::default(),
            "the correction policy is built into the pipelines; only the default is supported"
        );
        if let Some((i, v)) = measured
            .iter()
            .enumerate()
            .find(|(_, v)| !v.is_finite() || **v < 0.0)
        {
            bail!("measured projections: value {v} at index {i} is negative or not finite");
        }
        let per_submit = settings.iterations_per_submit.clamp(1, self.slots - 1);
        // The data and the estimate are held divided by a power of two near
        // the data's mean: every f32 operation commutes with it exactly, so
        // the iterates are those of the data as given, but the model floor
        // and the f32 range are relative to the data's own scale.
        let scale = data_scale(measured);
        let ratio = largest / scale;
        ensure!(
            (2f32.powi(-60)..=2f32.powi(60)).contains(&ratio),
            "the start's largest value {largest} is {ratio:.1e} times the mean of the data \
             ({scale:.3e}), beyond the range 2^-60 to 2^60 that keeps f32 safe; MLEM's iterates \
             do not depend on the start's scale, so choose one near the data's (or the \
             count-matched start, `--initial matched`)"
        );
        let scaled: Vec<f32> = measured.iter().map(|&v| v / scale).collect();
        self.upload(Resource::Measured, &scaled)?;
        let start: Vec<f32> = start.iter().map(|&v| v / scale).collect();
        self.upload(Resource::Volume, &start)?;
        self.compute_sensitivity()?;
        self.data_scale = scale;
        let result = self.iterate(settings, per_submit, &mut progress);
        self.data_scale = 1.0;
        let (initial_log_likelihood, records) = result?;
        let volume = self
            .download(Resource::Volume)?
            .iter()
            .map(|&v| v * scale)
            .collect();
        Ok(MlemResult {
            volume,
            initial_log_likelihood,
            records,
        })
    }

    /// The submits of [`Engine::reconstruct`]: the start's log-likelihood
    /// and one record per iteration, in the data's units.
    fn iterate(
        &mut self,
        settings: &MlemSettings,
        per_submit: u32,
        progress: &mut impl FnMut(u32, u32),
    ) -> Result<(f64, Vec<IterationRecord>)> {
        let mut records = Vec::with_capacity(settings.iterations as usize);
        let mut initial_log_likelihood = f64::NAN;
        let mut done = 0;
        while done < settings.iterations {
            ensure!(
                !crate::interrupt::requested(),
                "interrupted (Ctrl-C) after iteration {done} of {}; nothing was written",
                settings.iterations
            );
            let n = per_submit.min(settings.iterations - done);
            let ops = mlem_ops(
                n,
                &self.dispatches,
                self.timestamps.is_some(),
                self.truth_info.is_some(),
            );
            let started = Instant::now();
            self.run(&ops, "MLEM iterations")?;
            let wall = started.elapsed().as_secs_f64();
            let seconds = self.iteration_seconds(n, wall)?;
            let (ll, counts) = self.read_statistics(n + 1)?;
            let figures = self.read_figures(n)?;
            if done == 0 {
                initial_log_likelihood = ll[0];
            }
            // Slot i holds the correction and update of iteration i + 1.
            for i in 0..n as usize {
                records.push(IterationRecord {
                    iteration: done + i as u32 + 1,
                    seconds: seconds[i],
                    log_likelihood: ll[i + 1],
                    counts: counts[i],
                    figures: figures.get(i).copied(),
                });
            }
            done += n;
            progress(done, settings.iterations);
        }
        Ok((initial_log_likelihood, records))
    }

    /// Seconds of each of the `n` iterations of the last submit: from
    /// timestamps when the queue has them, else the wall time shared evenly.
    fn iteration_seconds(&self, n: u32, wall: f64) -> Result<Vec<f64>> {
        match (&self.timestamps, self.device.timestamp_period_ns) {
            (Some(ts), Some(period)) => {
                let ticks = ts.read(n + 1)?;
                Ok(ticks
                    .windows(2)
                    .map(|w| w[1].wrapping_sub(w[0]) as f64 * period * 1e-9)
                    .collect())
            }
            _ => Ok(vec![wall / f64::from(n); n as usize]),
        }
    }

    /// Figures of merit of the first `slots` slots (empty without a truth).
    fn read_figures(&mut self, slots: u32) -> Result<Vec<Figures>> {
        let Some((max, inside)) = self.truth_info else {
            return Ok(Vec::new());
        };
        let partials: Vec<[f32; 4]> = self
            .download_as::<f32>(Resource::Metrics)?
            .chunks_exact(4)
            .map(|c| [c[0], c[1], c[2], c[3]])
            .collect();
        let g = (self.dispatches.metrics[0] * self.dispatches.metrics[1]) as usize;
        let n = self.sampling.lattice.len() as f64;
        // The pass sums errors in the data-scaled units.
        let scale = f64::from(self.data_scale);
        Ok((0..slots as usize)
            .map(|s| {
                let mut sum = [0.0f64; 4];
                for p in &partials[s * g..(s + 1) * g] {
                    for k in 0..4 {
                        sum[k] += f64::from(p[k]);
                    }
                }
                let (sq, rsum, rsq) = (
                    sum[0] * scale * scale,
                    sum[2] * scale,
                    sum[3] * scale * scale,
                );
                figures_from_sums(sq, n, max, inside, rsum, rsq)
            })
            .collect())
    }

    /// Log-likelihood and safety counts of the first `slots` slots.
    fn read_statistics(&mut self, slots: u32) -> Result<(Vec<f64>, Vec<SafetyCounts>)> {
        let partials = self.download(Resource::LogLikelihood)?;
        let counters: Vec<u32> = self.download_as(Resource::Counters)?;
        let g = self.dispatches.correction[0] as usize;
        // The partials are the log-likelihood divided by the data scale.
        let scale = f64::from(self.data_scale);
        let ll = (0..slots as usize)
            .map(|s| {
                scale
                    * partials[s * g..(s + 1) * g]
                        .iter()
                        .map(|&v| f64::from(v))
                        .sum::<f64>()
            })
            .collect();
        let counts = (0..slots as usize)
            .map(|s| {
                let c = &counters[s * COUNTERS_PER_SLOT as usize..];
                SafetyCounts {
                    empty_rays: u64::from(c[0]),
                    unexplained_rays: u64::from(c[1]),
                    capped_ratios: u64::from(c[2]),
                    unseen_lattice_points: u64::from(c[3]),
                    negative_updates: u64::from(c[4]),
                }
            })
            .collect();
        Ok((ll, counts))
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_by_hand() {
        // Errors (1, -1, 2, 0): MSE 6/4, RMSE sqrt(1.5); max truth 4.
        let truth = [1.0, 2.0, 3.0, 4.0];
        let volume = [2.0, 1.0, 5.0, 4.0];
        let region = [0.0, 1.0, 1.0, 1.0];
        let f = host_figures(&volume, &truth, Some(&region));
        assert!((f.rmse - 1.5f64.sqrt()).abs() < 1e-15);
        assert!((f.psnr_db - 20.0 * (4.0 / 1.5f64.sqrt()).log10()).abs() < 1e-12);
        // Region errors (-1, 2, 0): mean 1/3, sample variance ((16 + 25 + 1) / 9) / 2 = 7/3.
        assert!((f.region_variance.unwrap() - 7.0 / 3.0).abs() < 1e-12);
        assert!((f.region_rmse.unwrap() - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert_eq!(host_figures(&volume, &truth, None).region_variance, None);
        // One point is no variance.
        let one = [0.0, 0.0, 1.0, 0.0];
        assert_eq!(
            host_figures(&volume, &truth, Some(&one)).region_variance,
            None
        );
    }
}
