//! The one table of the engine's GPU resources and the workgroup shapes of
//! its passes.
//!
//! This file is shared with `build.rs` (through `#[path]`, as vello's
//! vello_shaders shares its types), so it holds plain data and depends on
//! nothing. From [`RESOURCES`] the build generates:
//! - the Rust enum [`Resource`](super::Resource), one variant per row, its
//!   binding being the row's index;
//! - `bindings.glsl`, the `BINDING_*` numbers every shader includes;
//! - each variant's workgroup shape (`WORKGROUP_X`, `_Y`, `_Z`, from the
//!   `*_GROUP` constants below, which the dispatch counts also use);
//! - the check that every shader variant binds each resource as the row's
//!   [`ResourceKind`] (a mismatch fails the build).
//!
//! At run time the descriptor-set layout, the allocation of every resource
//! (by its [`Size`] rule) and the descriptor writes come from the same rows,
//! so a new resource is one row here plus its use in a shader.

/// How a resource is bound.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResourceKind {
    /// A uniform buffer (std140).
    UniformBuffer,
    /// A storage buffer (std430).
    StorageBuffer,
    /// A storage image of `r32f` texels (3D).
    StorageImage,
}

/// What a resource's size follows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Size {
    /// Filled once from host data when the engine is built (its contents
    /// decide the size); no pass may write it, so it needs no barrier.
    HostData,
    /// One texel per lattice point (storage order).
    Lattice,
    /// One texel per lattice point when the problem needs it, else a single
    /// texel that keeps the descriptor set complete.
    LatticeIf(Need),
    /// Nu x Nv x M texels: one per projection value.
    Projections,
    /// One texel per projection value when the problem needs it, else a
    /// single texel that keeps the descriptor set complete.
    ProjectionsIf(Need),
    /// Nu x Nz x M texels (one per pixel column, lattice slice and angle)
    /// when the problem needs them, else a single texel.
    SliceBinsIf(Need),
    /// `words` 4-byte words per `per`, for each statistics slot.
    PerSlot { words: u32, per: Per },
    /// One lattice per ordered subset, stacked along z, when the subsets'
    /// sensitivities are stored; else a single texel.
    SubsetStack,
    /// One 4-byte word per storage slice of the lattice.
    Slices,
    /// One f32 per lattice point and angle (angle-major) when the problem
    /// needs it, else a single word.
    PointsByAnglesIf(Need),
    /// Nu x Nv x (M x planes) texels, each view's depth planes together,
    /// with a collimator response; else a single texel.
    PlaneProjections,
}

/// What makes a [`Size::LatticeIf`] resource full size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Need {
    /// Figures of merit against a ground truth.
    FiguresOfMerit,
    /// A filtered volume for the forward projection to sample: an
    /// interpolation prefilter (cubic or quintic) or an image-space PSF.
    FilteredVolume,
    /// Two scratch lattices: the quintic box spline's Chebyshev prefilter,
    /// or an image-space PSF.
    Iterates,
    /// A third scratch lattice: an image-space PSF on BCC.
    BccPsf,
    /// The collimator-detector response (DESIGN section 12).
    Collimator,
    /// The slice-binned gather of the CC nearest-neighbour pair.
    SliceBinnedGather,
    /// Per-ray multiplicative factors n (DESIGN section 12).
    RayFactors,
    /// An additive background b (DESIGN section 12).
    Background,
    /// Attenuation mu inside the projector pair (DESIGN section 12).
    Attenuation,
    /// A prior's gradient for MAP reconstruction ([`crate::model::prior`]).
    Prior,
}

/// The unit of a [`Size::PerSlot`] resource.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Per {
    /// Once per slot.
    Slot,
    /// Per workgroup of the correction pass.
    CorrectionGroup,
    /// Per workgroup of the metrics pass (one without figures of merit).
    MetricsGroup,
    /// Per workgroup of the lattice passes (the update).
    LatticeGroup,
}

/// One GPU resource of an engine.
#[derive(Clone, Copy, Debug)]
pub struct ResourceRow {
    /// The Rust variant of [`Resource`](super::Resource); in GLSL,
    /// `BINDING_` and the name in upper snake case.
    pub name: &'static str,
    pub kind: ResourceKind,
    pub size: Size,
    /// Named in allocation errors and transfer messages.
    pub label: &'static str,
    /// What it holds.
    pub doc: &'static str,
}

const fn row(
    name: &'static str,
    kind: ResourceKind,
    size: Size,
    label: &'static str,
    doc: &'static str,
) -> ResourceRow {
    ResourceRow {
        name,
        kind,
        size,
        label,
        doc,
    }
}

use ResourceKind::{StorageBuffer, StorageImage, UniformBuffer};

/// Every resource, in binding order (binding = index).
pub const RESOURCES: &[ResourceRow] = &[
    row(
        "SamplingConstants",
        UniformBuffer,
        Size::HostData,
        "sampling constants",
        "The problem's sampling constants (`geometry::SamplingConstants`).",
    ),
    row(
        "AngleTable",
        StorageBuffer,
        Size::HostData,
        "angle table",
        "Per angle: cos, sin and the cell's half-extents along e_u and e_d.",
    ),
    row(
        "ChordTable",
        StorageBuffer,
        Size::HostData,
        "chord table",
        "Per angle: the chord model's slab constants (`chord::ChordEntry`).",
    ),
    row(
        "Volume",
        StorageImage,
        Size::Lattice,
        "volume",
        "The current estimate l.",
    ),
    row(
        "Backprojection",
        StorageImage,
        Size::Lattice,
        "back-projection",
        "b = A^T c.",
    ),
    row(
        "Sensitivity",
        StorageImage,
        Size::Lattice,
        "sensitivity",
        "s = A^T n (A^T 1 without factors).",
    ),
    row(
        "SliceOccupancy",
        StorageBuffer,
        Size::Slices,
        "slice occupancy",
        "Per storage slice, the bounding rectangle of its points that hold a non-zero value (the update sets it; the forward passes skip empty slices and clip rays to the rectangles).",
    ),
    row(
        "SubsetSensitivities",
        StorageImage,
        Size::SubsetStack,
        "subset sensitivities",
        "OSEM: each subset's sensitivity s_q = A_q^T 1, stacked along z (no shader binds it; copies move a subset's into Sensitivity).",
    ),
    row(
        "Measured",
        StorageImage,
        Size::Projections,
        "measured projections",
        "The measured projections y (divided by the data scale).",
    ),
    row(
        "Model",
        StorageImage,
        Size::Projections,
        "model projections",
        "The model projections p = A l.",
    ),
    row(
        "Ratio",
        StorageImage,
        Size::Projections,
        "correction ratios",
        "The correction ratios c = n y / ybar (y / p without factors and background).",
    ),
    row(
        "RayFactors",
        StorageImage,
        Size::ProjectionsIf(Need::RayFactors),
        "ray factors",
        "The per-ray multiplicative factors n of ybar = n (A l) + b (efficiency, decay; 0 where a ray is not measured).",
    ),
    row(
        "Background",
        StorageImage,
        Size::ProjectionsIf(Need::Background),
        "background",
        "The additive background b of ybar = n (A l) + b (scatter, randoms; divided by the data scale).",
    ),
    row(
        "Attenuation",
        StorageImage,
        Size::LatticeIf(Need::Attenuation),
        "attenuation map",
        "The attenuation mu on the reconstruction's lattice (inverse world length units), which the transmission pass reads.",
    ),
    row(
        "Transmission",
        StorageBuffer,
        Size::PointsByAnglesIf(Need::Attenuation),
        "transmission table",
        "Per angle and lattice point, the transmission T = exp(-integral of mu from the point towards the detector) that weighs the point's basis function in that view, in both passes of the pair.",
    ),
    row(
        "LogLikelihood",
        StorageBuffer,
        Size::PerSlot {
            words: 1,
            per: Per::CorrectionGroup,
        },
        "log-likelihood partials",
        "Log-likelihood partial sums, one row per slot.",
    ),
    row(
        "ProjectionTotals",
        StorageBuffer,
        Size::PerSlot {
            words: 1,
            per: Per::LatticeGroup,
        },
        "projection totals",
        "Zero-ray skip: partial sums of sum_j l_j s_j (the sum of every ray's projection) of each slot's estimate, one per lattice workgroup, for its log-likelihood.",
    ),
    row(
        "Counters",
        StorageBuffer,
        Size::PerSlot {
            words: COUNTERS_PER_SLOT,
            per: Per::Slot,
        },
        "safety counters",
        "Safety-rule counters, one row per slot.",
    ),
    row(
        "Truth",
        StorageImage,
        Size::LatticeIf(Need::FiguresOfMerit),
        "ground truth",
        "The ground truth on the reconstruction's lattice.",
    ),
    row(
        "Region",
        StorageImage,
        Size::LatticeIf(Need::FiguresOfMerit),
        "homogeneous region",
        "The homogeneous region of the noise variance, 1 inside.",
    ),
    row(
        "Metrics",
        StorageBuffer,
        Size::PerSlot {
            words: 4,
            per: Per::MetricsGroup,
        },
        "figure-of-merit partials",
        "Figure-of-merit partial sums, one row per slot.",
    ),
    row(
        "Coefficients",
        StorageImage,
        Size::LatticeIf(Need::FilteredVolume),
        "filtered volume",
        "What the forward projection samples in the volume's place: the interpolation-prefilter coefficients c = P l, or the PSF-blurred volume C l.",
    ),
    row(
        "PrefilterFactors",
        StorageBuffer,
        Size::HostData,
        "prefilter factors",
        "The prefilter's factors (Thomas) or step weights (Chebyshev).",
    ),
    row(
        "IterateA",
        StorageImage,
        Size::LatticeIf(Need::Iterates),
        "scratch lattice A",
        "The first iterate the Chebyshev prefilter alternates between; the PSF's first scratch lattice.",
    ),
    row(
        "IterateB",
        StorageImage,
        Size::LatticeIf(Need::Iterates),
        "scratch lattice B",
        "The second iterate the Chebyshev prefilter alternates between; the PSF's second scratch lattice.",
    ),
    row(
        "IterateC",
        StorageImage,
        Size::LatticeIf(Need::BccPsf),
        "scratch lattice C",
        "The PSF's third scratch lattice on BCC (its second chain, over the other sub-lattice).",
    ),
    row(
        "PsfWeights",
        StorageBuffer,
        Size::HostData,
        "PSF weights",
        "The image-space PSF's radius and its Gaussian weights at whole and half offsets (src/model/psf.rs).",
    ),
    row(
        "PlaneProjections",
        StorageImage,
        Size::PlaneProjections,
        "plane projections",
        "The collimator response's depth planes of every view: the forward projection's partial sums per plane, or the ratios blurred per plane for the gather.",
    ),
    row(
        "DetectorAcc",
        StorageImage,
        Size::ProjectionsIf(Need::Collimator),
        "detector chain sum",
        "The collimator response's forward chain: the blurred sum of the farther planes.",
    ),
    row(
        "DetectorTmp",
        StorageImage,
        Size::ProjectionsIf(Need::Collimator),
        "detector chain scratch",
        "The collimator response's chain: a detector image blurred along u.",
    ),
    row(
        "CollimatorKernels",
        StorageBuffer,
        Size::HostData,
        "collimator kernels",
        "The collimator response's planes and every view's and plane's detector kernels (src/model/collimator.rs).",
    ),
    row(
        "BinnedRatio",
        StorageImage,
        Size::SliceBinsIf(Need::SliceBinnedGather),
        "slice-binned correction ratios",
        "The correction ratios of each pixel column and angle summed over the rows that fall in each lattice slice (CC nearest neighbour).",
    ),
    row(
        "PriorGradient",
        StorageImage,
        Size::LatticeIf(Need::Prior),
        "prior gradient",
        "A prior's gradient grad R(l) at every lattice point (`model::prior`), unscaled by beta.",
    ),
    row(
        "PriorValues",
        StorageBuffer,
        Size::PerSlot {
            words: 1,
            per: Per::LatticeGroup,
        },
        "prior value partials",
        "A prior's value R(l): partial sums, one per lattice workgroup, per slot.",
    ),
    row(
        "ViewTable",
        StorageBuffer,
        Size::HostData,
        "view table",
        "Per view of a per-view geometry: its detector frame, the axes' duals and a basis function's reach (`angles::ViewEntry`; one zero entry for a circular orbit).",
    ),
];

/// Safety-rule counters per statistics slot (`COUNTER_*` in GLSL).
pub const COUNTERS_PER_SLOT: u32 = 8;

/// Workgroup shape of the passes with one invocation per ray (a, b, k).
pub const RAY_GROUP: [u32; 3] = [8, 8, 1];
/// Workgroup shape of the passes with one invocation per lattice point.
pub const LATTICE_GROUP: [u32; 3] = [4, 4, 4];
/// Workgroup shape of the separable prefilter (one invocation per line).
pub const LINE_GROUP: [u32; 3] = [8, 8, 1];
/// Lattice slices one invocation of the slice-binned gather serves
/// (`SLICE_BLOCK` in GLSL).
pub const SLICE_BLOCK: u32 = 32;
/// Detector rows one invocation of the column-form forward projection
/// serves (`ROW_BLOCK` in GLSL).
pub const ROW_BLOCK: u32 = 8;
/// Samples near its column the sampled BCC column gather holds at once
/// before it walks the block's rows for them (`HERE_CHUNK` in GLSL).
pub const HERE_CHUNK: u32 = 8;
/// Workgroup shape of the correction (a fixed grid striding over the data).
pub const CORRECTION_GROUP: [u32; 3] = [256, 1, 1];
