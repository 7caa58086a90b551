//! The one table of the engine's compute passes, beside the resource table
//! ([`super::table`]).
//!
//! Each row is one GLSL file serving one pass: its variants as data (the
//! lattice, kernels and model each serves, with the `#define`s that select
//! its code path), the rule that sizes its dispatch in threads, the
//! back-projector it runs with, and the resources it declares it reads and
//! writes. Like the resource table, this file is shared with `build.rs`
//! (through `#[path]`) and holds plain data only. From it the build:
//! - compiles every variant and generates the [`Pass`](super::Pass) enum, the
//!   variant table `PASS_VARIANTS` and each pass's workgroup and dispatch
//!   rule;
//! - checks every variant's SPIR-V against its row: a resource it reads or
//!   writes that the row does not declare so, a declared resource that no
//!   variant touches that way, a write of host data, or a workgroup shape
//!   other than the row's fails the build;
//! - checks every Rust struct that mirrors a GLSL block ([`MIRRORS`])
//!   against the reflected member offsets and size.
//!
//! At run time a pair's passes are the rows with a variant for it, the
//! barriers are planned from the chosen variant's reflected access, and
//! dispatches divide the row's threads by the reflected workgroup. So a new
//! pass is its GLSL file, one row here and its place in the pair's script
//! (`recording/script.rs`).

use super::table::{Size, CORRECTION_GROUP, LATTICE_GROUP, LINE_GROUP, RAY_GROUP, RESOURCES};

/// What one invocation of a pass covers, which sizes its dispatch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Threads {
    /// One per ray (pixel, row, angle of the dispatch's range).
    Rays,
    /// One per pixel column, block of `ROW_BLOCK` rows and angle of the range.
    RayRowBlocks,
    /// One per pixel column, lattice slice and angle of the range.
    SliceBins,
    /// One per lattice point.
    Points,
    /// One per lattice column and block of `SLICE_BLOCK` slices.
    PointColumnBlocks,
    /// One per lattice column, striding over its slices.
    PointColumns,
    /// A grid of at most `MAX_CORRECTION_GROUPS` workgroups striding over
    /// the projection values.
    DataStriding,
    /// One per lattice line along the pass's axis (the separable prefilter).
    Lines,
}

/// The instances of a pass family: one pass per (target, axis) or (target,
/// step), each a variant of its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Instances {
    /// A unit pass (`Pass::{name}`).
    One,
    /// `Pass::Prefilter(target, axis)` for these targets and the axes 0, 1, 2
    /// (`#define PREFILTER_TARGET` and `PREFILTER_AXIS`).
    PrefilterAxes(&'static [&'static str]),
    /// `Pass::Chebyshev(target, step)` for these targets and every step
    /// (`#define PREFILTER_TARGET` and `CHEBYSHEV_STEP`).
    ChebyshevSteps(&'static [&'static str]),
    /// `Pass::Psf(target, step)` for these targets and every step of the
    /// lattice's chain ([`psf_steps`]; `#define PSF_TARGET` and `PSF_STEP`).
    PsfSteps(&'static [&'static str]),
    /// `Pass::Detector(step)` for every step of the collimator response's
    /// chain ([`DETECTOR_STEPS`]; `#define DETECTOR_STEP`).
    DetectorSteps,
}

/// `DetectorStep` variants, in discriminant order (= `DETECTOR_STEP`).
pub const DETECTOR_STEPS: [&str; 8] = [
    "Start",
    "ForwardU",
    "ForwardV",
    "ForwardLast",
    "BackURatio",
    "BackUOnes",
    "BackU",
    "BackV",
];

/// The steps of the image-space PSF on a lattice (a `LatticeKind`
/// variant): three 1D passes on CC, two chains of three on BCC
/// (glsl/psf.comp).
pub const fn psf_steps(lattice: &str) -> u8 {
    match lattice.as_bytes() {
        b"Cc" => 3,
        _ => 6,
    }
}

/// `PrefilterTarget` variants, in discriminant order (= `PREFILTER_TARGET`).
pub const TARGETS: [&str; 3] = ["Coefficients", "Backprojection", "Sensitivity"];
/// `ChebyshevStep` variants, in discriminant order (= `CHEBYSHEV_STEP`).
pub const STEPS: [&str; 5] = ["First", "Second", "Odd", "Even", "Last"];

/// One compiled variant of a row: the problems it serves (`None`: any) and
/// the `#define`s of its code path.
#[derive(Clone, Copy, Debug)]
pub struct VariantRow {
    /// Appended to the row's name (`FORWARD` + `CC_NN`).
    pub suffix: &'static str,
    /// A `LatticeKind` variant.
    pub lattice: Option<&'static str>,
    /// `Kernel` variants.
    pub kernels: Option<&'static [&'static str]>,
    /// A `Model` variant.
    pub model: Option<&'static str>,
    pub defines: &'static [&'static str],
}

/// One GLSL file serving one pass.
#[derive(Clone, Copy, Debug)]
pub struct PassRow {
    /// The `Pass` variant it runs; rows may share one (a pass's files for
    /// different back-projectors).
    pub pass: &'static str,
    /// The pass's rustdoc (taken from its first row).
    pub doc: &'static str,
    pub instances: Instances,
    /// Source file in `glsl/`.
    pub file: &'static str,
    /// Prefix of its variants' names.
    pub name: &'static str,
    /// `#define`s of every variant of the row.
    pub defines: &'static [&'static str],
    /// Workgroup shape (`WORKGROUP_X`, `_Y`, `_Z`): every variant's
    /// reflected `LocalSize` must equal it.
    pub workgroup: [u32; 3],
    pub threads: Threads,
    /// A `BackProjector` variant the pass runs with, or any.
    pub back: Option<&'static str>,
    pub variants: &'static [VariantRow],
    /// The resources (rows of [`super::table::RESOURCES`]) the pass reads
    /// and writes, host data aside (anyone may read it, no one writes it).
    /// Over the row's variants and instances, the SPIR-V must touch exactly
    /// these, each as declared.
    pub reads: &'static [&'static str],
    pub writes: &'static [&'static str],
}

const fn variant(
    suffix: &'static str,
    lattice: &'static str,
    kernels: &'static [&'static str],
    model: Option<&'static str>,
    defines: &'static [&'static str],
) -> VariantRow {
    VariantRow {
        suffix,
        lattice: Some(lattice),
        kernels: Some(kernels),
        model,
        defines,
    }
}

/// Any problem.
const ANY: &[VariantRow] = &[VariantRow {
    suffix: "",
    lattice: None,
    kernels: None,
    model: None,
    defines: &[],
}];

const NN: &[&str] = &["Nearest"];
const SAMPLED: Option<&str> = Some("Sampled");
const CHORD: Option<&str> = Some("Chord");
const MATCHED: Option<&str> = Some("Matched");

/// The forward projection's variants: every kernel of each lattice in the
/// order `Kernel::available` lists them (build.rs generates that list from
/// these rows' sampled variants), then the chord model.
const FORWARD: &[VariantRow] = &[
    variant("CC_NN", "Cc", NN, SAMPLED, &["LATTICE_CC", "KERNEL_NN"]),
    variant(
        "CC_TRILINEAR",
        "Cc",
        &["Trilinear"],
        SAMPLED,
        &["LATTICE_CC", "KERNEL_TRILINEAR"],
    ),
    variant(
        "CC_CUBIC",
        "Cc",
        &["CubicBspline"],
        SAMPLED,
        &["LATTICE_CC", "KERNEL_CUBIC"],
    ),
    variant(
        "CC_CUBIC_PREFILTERED",
        "Cc",
        &["CubicPrefiltered"],
        SAMPLED,
        &["LATTICE_CC", "KERNEL_CUBIC", "FORWARD_FROM_COEFFICIENTS"],
    ),
    variant("BCC_NN", "Bcc", NN, SAMPLED, &["LATTICE_BCC", "KERNEL_NN"]),
    variant(
        "BCC_LINEAR_BOX",
        "Bcc",
        &["LinearBox"],
        SAMPLED,
        &["LATTICE_BCC", "KERNEL_LINEAR_BOX"],
    ),
    variant(
        "BCC_QUINTIC_BOX",
        "Bcc",
        &["QuinticBox"],
        SAMPLED,
        &["LATTICE_BCC", "KERNEL_QUINTIC_BOX"],
    ),
    variant(
        "BCC_QUINTIC_BOX_PREFILTERED",
        "Bcc",
        &["QuinticBoxPrefiltered"],
        SAMPLED,
        &[
            "LATTICE_BCC",
            "KERNEL_QUINTIC_BOX",
            "FORWARD_FROM_COEFFICIENTS",
        ],
    ),
    variant(
        "CC_CHORD",
        "Cc",
        NN,
        CHORD,
        &["LATTICE_CC", "KERNEL_NN", "MODEL_CHORD"],
    ),
    variant(
        "BCC_CHORD",
        "Bcc",
        NN,
        CHORD,
        &["LATTICE_BCC", "KERNEL_NN", "MODEL_CHORD"],
    ),
];

/// The matched gathers: a prefiltered kernel gathers with its spline (the
/// prefilter of the gather follows it).
const GATHER: &[VariantRow] = &[
    variant("CC_NN", "Cc", NN, SAMPLED, &["LATTICE_CC", "KERNEL_NN"]),
    variant(
        "CC_TRILINEAR",
        "Cc",
        &["Trilinear"],
        SAMPLED,
        &["LATTICE_CC", "KERNEL_TRILINEAR"],
    ),
    variant(
        "CC_CUBIC",
        "Cc",
        &["CubicBspline", "CubicPrefiltered"],
        SAMPLED,
        &["LATTICE_CC", "KERNEL_CUBIC"],
    ),
    variant("BCC_NN", "Bcc", NN, SAMPLED, &["LATTICE_BCC", "KERNEL_NN"]),
    variant(
        "BCC_LINEAR_BOX",
        "Bcc",
        &["LinearBox"],
        SAMPLED,
        &["LATTICE_BCC", "KERNEL_LINEAR_BOX"],
    ),
    variant(
        "BCC_QUINTIC_BOX",
        "Bcc",
        &["QuinticBox", "QuinticBoxPrefiltered"],
        SAMPLED,
        &["LATTICE_BCC", "KERNEL_QUINTIC_BOX"],
    ),
    variant(
        "CC_CHORD",
        "Cc",
        NN,
        CHORD,
        &["LATTICE_CC", "KERNEL_NN", "MODEL_CHORD"],
    ),
    variant(
        "BCC_CHORD",
        "Bcc",
        NN,
        CHORD,
        &["LATTICE_BCC", "KERNEL_NN", "MODEL_CHORD"],
    ),
];

/// CC nearest neighbour, both models.
const CC_NN: &[VariantRow] = &[
    variant("CC_NN", "Cc", NN, SAMPLED, &["LATTICE_CC", "KERNEL_NN"]),
    variant(
        "CC_CHORD",
        "Cc",
        NN,
        CHORD,
        &["LATTICE_CC", "KERNEL_NN", "MODEL_CHORD"],
    ),
];

/// BCC nearest neighbour, both models.
const BCC_NN: &[VariantRow] = &[
    variant("BCC_NN", "Bcc", NN, SAMPLED, &["LATTICE_BCC", "KERNEL_NN"]),
    variant(
        "BCC_CHORD",
        "Bcc",
        NN,
        CHORD,
        &["LATTICE_BCC", "KERNEL_NN", "MODEL_CHORD"],
    ),
];

/// The chord model's nearest neighbour on either lattice.
const CHORD_NN: &[VariantRow] = &[VariantRow {
    suffix: "",
    lattice: None,
    kernels: Some(NN),
    model: CHORD,
    defines: &[],
}];

/// The separable prefilter: CC's prefiltered cubic B-spline only.
const CUBIC_PREFILTERED: &[VariantRow] = &[VariantRow {
    suffix: "",
    lattice: Some("Cc"),
    kernels: Some(&["CubicPrefiltered"]),
    model: None,
    defines: &[],
}];

/// The Chebyshev prefilter: BCC's prefiltered quintic box spline only.
const QUINTIC_PREFILTERED: &[VariantRow] = &[VariantRow {
    suffix: "",
    lattice: Some("Bcc"),
    kernels: Some(&["QuinticBoxPrefiltered"]),
    model: None,
    defines: &[],
}];

const fn row(
    pass: &'static str,
    doc: &'static str,
    file: &'static str,
    name: &'static str,
    threads: Threads,
    variants: &'static [VariantRow],
) -> PassRow {
    let workgroup = match threads {
        Threads::Rays | Threads::RayRowBlocks | Threads::SliceBins => RAY_GROUP,
        Threads::Points | Threads::PointColumnBlocks | Threads::PointColumns => LATTICE_GROUP,
        Threads::DataStriding => CORRECTION_GROUP,
        Threads::Lines => LINE_GROUP,
    };
    PassRow {
        pass,
        doc,
        instances: Instances::One,
        file,
        name,
        defines: &[],
        workgroup,
        threads,
        back: None,
        variants,
        reads: &[],
        writes: &[],
    }
}

impl PassRow {
    const fn reads(mut self, reads: &'static [&'static str]) -> Self {
        self.reads = reads;
        self
    }

    const fn writes(mut self, writes: &'static [&'static str]) -> Self {
        self.writes = writes;
        self
    }

    const fn defines(mut self, defines: &'static [&'static str]) -> Self {
        self.defines = defines;
        self
    }

    const fn back(mut self, back: Option<&'static str>) -> Self {
        self.back = back;
        self
    }

    const fn instances(mut self, instances: Instances) -> Self {
        self.instances = instances;
        self
    }
}

/// Each lattice, any kernel, model and back-projector (the voxel-driven
/// back-projector, the transmission and the PSF).
const EACH_LATTICE: &[VariantRow] = &[
    VariantRow {
        suffix: "CC",
        lattice: Some("Cc"),
        kernels: None,
        model: None,
        defines: &["LATTICE_CC"],
    },
    VariantRow {
        suffix: "BCC",
        lattice: Some("Bcc"),
        kernels: None,
        model: None,
        defines: &["LATTICE_BCC"],
    },
];

const GATHERED_RATIOS: &[&str] = &["Ratio", "Backprojection", "Volume", "Transmission"];
/// The per-point gather also reads the collimator response's plane ratios.
const PLANE_GATHERED_RATIOS: &[&str] = &[
    "Ratio",
    "Backprojection",
    "Volume",
    "Transmission",
    "PlaneProjections",
];
const PREFILTERED_GATHERS: Instances = Instances::PrefilterAxes(&["Backprojection", "Sensitivity"]);
const CHEBYSHEV_GATHERS: Instances = Instances::ChebyshevSteps(&["Backprojection", "Sensitivity"]);

/// Every pass, in the order the build compiles them.
pub const PASSES: &[PassRow] = &[
    // The measurements for the zero-ray skip; the occupancy for the ray clip.
    row(
        "Forward",
        "The forward projection p = A l.",
        "forward.comp",
        "FORWARD",
        Threads::Rays,
        FORWARD,
    )
    .reads(&[
        "Volume",
        "Coefficients",
        "SliceOccupancy",
        "Measured",
        "Transmission",
        "PlaneProjections",
    ])
    .writes(&["Model", "PlaneProjections"]),
    // A gather split over angles adds to what it stored before; it reads
    // the volume for the zero-point skip.
    row(
        "Backproject",
        "The back-projection b = A^T c, by gather.",
        "backproject.comp",
        "BACKPROJECT",
        Threads::Points,
        GATHER,
    )
    .reads(PLANE_GATHERED_RATIOS)
    .writes(&["Backprojection"])
    .back(MATCHED),
    row(
        "Sensitivity",
        "The sensitivity s = A^T 1, by gather.",
        "backproject.comp",
        "SENSITIVITY",
        Threads::Points,
        GATHER,
    )
    .reads(&["Sensitivity", "Transmission"])
    .writes(&["Sensitivity"])
    .defines(&["SENSITIVITY"])
    .back(MATCHED),
    row(
        "Backproject",
        "",
        "backproject_voxel.comp",
        "BACKPROJECT_VOXEL",
        Threads::Points,
        EACH_LATTICE,
    )
    .reads(GATHERED_RATIOS)
    .writes(&["Backprojection"])
    .back(Some("VoxelDriven")),
    row(
        "Sensitivity",
        "",
        "backproject_voxel.comp",
        "SENSITIVITY_VOXEL",
        Threads::Points,
        EACH_LATTICE,
    )
    .reads(&["Sensitivity", "Transmission"])
    .writes(&["Sensitivity"])
    .defines(&["SENSITIVITY"])
    .back(Some("VoxelDriven")),
    row(
        "Correction",
        "The correction c = n y / (n p + b), the log-likelihood and the safety counters.",
        "correction.comp",
        "CORRECTION",
        Threads::DataStriding,
        ANY,
    )
    .reads(&["Measured", "Model", "RayFactors", "Background", "Counters"])
    .writes(&["Ratio", "LogLikelihood", "Counters"]),
    // It marks the slices that keep a non-zero point (cleared before) and,
    // for the zero-ray skip, sums the projection of what it leaves.
    row(
        "Update",
        "The multiplicative update l <- l b / s (one step late with a prior: l b / (s + beta grad R)).",
        "update.comp",
        "UPDATE",
        Threads::Points,
        ANY,
    )
    .reads(&[
        "Volume",
        "Backprojection",
        "Sensitivity",
        "Counters",
        "SliceOccupancy",
        "PriorGradient",
    ])
    .writes(&["Volume", "Counters", "SliceOccupancy", "ProjectionTotals"]),
    row(
        "Metrics",
        "RMSE and region statistics against the ground truth.",
        "metrics.comp",
        "METRICS",
        Threads::PointColumns,
        ANY,
    )
    .reads(&["Volume", "Truth", "Region"])
    .writes(&["Metrics"]),
    // The x pass reads the volume and, in its back substitution, the
    // coefficients it wrote.
    row(
        "Prefilter",
        "The prefilter along one axis (0, 1, 2), in place.",
        "prefilter.comp",
        "PREFILTER",
        Threads::Lines,
        CUBIC_PREFILTERED,
    )
    .reads(&["Volume", "Coefficients"])
    .writes(&["Coefficients"])
    .instances(Instances::PrefilterAxes(&["Coefficients"])),
    // The matched transpose of a prefiltered pair filters its gathers too.
    row(
        "Prefilter",
        "",
        "prefilter.comp",
        "PREFILTER",
        Threads::Lines,
        CUBIC_PREFILTERED,
    )
    .reads(&["Backprojection", "Sensitivity"])
    .writes(&["Backprojection", "Sensitivity"])
    .instances(PREFILTERED_GATHERS)
    .back(MATCHED),
    row(
        "Chebyshev",
        "One step of the quintic box spline's Chebyshev prefilter.",
        "prefilter_bcc.comp",
        "CHEBYSHEV",
        Threads::Points,
        QUINTIC_PREFILTERED,
    )
    .reads(&["Volume", "IterateA", "IterateB"])
    .writes(&["IterateA", "IterateB", "Coefficients"])
    .instances(Instances::ChebyshevSteps(&["Coefficients"])),
    row(
        "Chebyshev",
        "",
        "prefilter_bcc.comp",
        "CHEBYSHEV",
        Threads::Points,
        QUINTIC_PREFILTERED,
    )
    .reads(&["Backprojection", "Sensitivity", "IterateA", "IterateB"])
    .writes(&["IterateA", "IterateB", "Backprojection", "Sensitivity"])
    .instances(CHEBYSHEV_GATHERS)
    .back(MATCHED),
    row(
        "ForwardColumns",
        "CC nearest neighbour: the forward projection in column form.",
        "forward_columns.comp",
        "FORWARD_COLUMNS",
        Threads::RayRowBlocks,
        CC_NN,
    )
    .reads(&[
        "Volume",
        "Coefficients",
        "SliceOccupancy",
        "Measured",
        "Transmission",
    ])
    .writes(&["Model"]),
    // Rows binned into slices are the same for both models.
    row(
        "BinRows",
        "CC nearest neighbour: the ratios summed over the rows of each slice.",
        "bin_rows.comp",
        "BIN_ROWS",
        Threads::SliceBins,
        &[variant(
            "CC_NN",
            "Cc",
            NN,
            None,
            &["LATTICE_CC", "KERNEL_NN"],
        )],
    )
    .reads(&["Ratio"])
    .writes(&["BinnedRatio"])
    .back(MATCHED),
    // Split over angles, it adds to what it stored before.
    row(
        "GatherBinned",
        "CC nearest neighbour: the gather over the binned ratios, per column.",
        "gather_binned.comp",
        "GATHER_BINNED",
        Threads::PointColumnBlocks,
        CC_NN,
    )
    .reads(&["BinnedRatio", "Backprojection", "Volume", "Transmission"])
    .writes(&["Backprojection"])
    .back(MATCHED),
    row(
        "BinOnes",
        "CC nearest neighbour: ones binned as `BinRows` bins ratios.",
        "bin_rows.comp",
        "BIN_ONES",
        Threads::SliceBins,
        &[variant(
            "CC_NN",
            "Cc",
            NN,
            None,
            &["LATTICE_CC", "KERNEL_NN"],
        )],
    )
    .reads(&[])
    .writes(&["BinnedRatio"])
    .defines(&["SENSITIVITY"])
    .back(MATCHED),
    row(
        "GatherBinnedSensitivity",
        "CC nearest neighbour: the sensitivity from the binned ones.",
        "gather_binned.comp",
        "GATHER_BINNED_SENSITIVITY",
        Threads::PointColumnBlocks,
        CC_NN,
    )
    .reads(&["BinnedRatio", "Sensitivity", "Transmission"])
    .writes(&["Sensitivity"])
    .defines(&["SENSITIVITY"])
    .back(MATCHED),
    row(
        "GatherColumns",
        "BCC nearest neighbour: the gather by column and block of slices.",
        "gather_columns_bcc.comp",
        "GATHER_COLUMNS",
        Threads::PointColumnBlocks,
        BCC_NN,
    )
    .reads(GATHERED_RATIOS)
    .writes(&["Backprojection"])
    .back(MATCHED),
    row(
        "GatherColumnsSensitivity",
        "BCC nearest neighbour: the sensitivity by column and block of slices.",
        "gather_columns_bcc.comp",
        "GATHER_COLUMNS_SENSITIVITY",
        Threads::PointColumnBlocks,
        BCC_NN,
    )
    .reads(&["Sensitivity", "Transmission"])
    .writes(&["Sensitivity"])
    .defines(&["SENSITIVITY"])
    .back(MATCHED),
    row(
        "MirrorModel",
        "Opposite angles (chord model): the partners' projections mirrored from the firsts'.",
        "mirror_model.comp",
        "MIRROR_MODEL",
        Threads::Rays,
        CHORD_NN,
    )
    .reads(&["Model"])
    .writes(&["Model"])
    .back(MATCHED),
    row(
        "FoldRatios",
        "Opposite angles: the partners' corrections folded into the firsts'.",
        "fold_ratios.comp",
        "FOLD_RATIOS",
        Threads::Rays,
        CHORD_NN,
    )
    .reads(&["Ratio"])
    .writes(&["Ratio"])
    .back(MATCHED),
    // Filled once per attenuation map; any back-projector (both gather it).
    row(
        "Transmission",
        "Attenuation: every lattice point's transmission to the detector in each view.",
        "transmission.comp",
        "TRANSMISSION",
        Threads::Points,
        EACH_LATTICE,
    )
    .reads(&["Attenuation"])
    .writes(&["Transmission"]),
    // MAP reconstruction: the prior's gradient and value at the estimate.
    row(
        "PriorGradient",
        "A prior's gradient grad R(l).",
        "prior.comp",
        "PRIOR_GRADIENT",
        Threads::Points,
        EACH_LATTICE,
    )
    .reads(&["Volume"])
    .writes(&["PriorGradient"]),
    row(
        "PriorValue",
        "A prior's value R(l): its partial sums per workgroup.",
        "prior.comp",
        "PRIOR_VALUE",
        Threads::Points,
        EACH_LATTICE,
    )
    .reads(&["Volume"])
    .writes(&["PriorValues"])
    .defines(&["PRIOR_VALUE"]),
    // Before the forward projection (into the coefficients' image) and
    // after every gather, for any pair (C is symmetric).
    row(
        "Psf",
        "One step (0 ..) of the image-space PSF C l.",
        "psf.comp",
        "PSF",
        Threads::Points,
        EACH_LATTICE,
    )
    .reads(&[
        "Volume",
        "Backprojection",
        "Sensitivity",
        "IterateA",
        "IterateB",
        "IterateC",
    ])
    .writes(&[
        "Coefficients",
        "Backprojection",
        "Sensitivity",
        "IterateA",
        "IterateB",
        "IterateC",
    ])
    .instances(Instances::PsfSteps(&[
        "Coefficients",
        "Backprojection",
        "Sensitivity",
    ])),
    // After the forward projection into the planes, and before the gather
    // of the plane ratios, for matched pairs.
    row(
        "Detector",
        "One step of the collimator response's detector chain.",
        "detector_response.comp",
        "DETECTOR",
        Threads::Rays,
        EACH_LATTICE,
    )
    .reads(&["PlaneProjections", "DetectorAcc", "DetectorTmp", "Ratio"])
    .writes(&["DetectorAcc", "DetectorTmp", "Model", "PlaneProjections"])
    .instances(Instances::DetectorSteps)
    .back(MATCHED),
    // The zero-ray skip's log-likelihood needs s = A^T 1 (matched pairs).
    row(
        "ProjectionTotal",
        "The zero-ray skip: the sum of every ray's projection of the start of a submit, \
         from the lattice (`sum_j l_j s_j`); the updates give it for the estimates they leave.",
        "projection_total.comp",
        "PROJECTION_TOTAL",
        Threads::Points,
        ANY,
    )
    .reads(&["Volume", "Sensitivity"])
    .writes(&["ProjectionTotals"])
    .back(MATCHED),
];

/// How a Rust struct mirrors a GLSL block.
#[derive(Clone, Copy, Debug)]
pub enum Mirror {
    /// The push-constant block: every member at the offset of the Rust
    /// field of the same name, and the same size.
    PushConstants,
    /// The block bound at this resource: members by name, as above.
    Block(&'static str),
    /// The elements of the runtime array that fills the block bound at this
    /// resource: the Rust struct's size equals the array stride.
    Elements(&'static str),
}

/// Every Rust struct that mirrors a GLSL block: (its path in the crate, how).
pub const MIRRORS: &[(&str, Mirror)] = &[
    (
        "crate::engine::recording::PassConstants",
        Mirror::PushConstants,
    ),
    (
        "crate::model::geometry::SamplingConstants",
        Mirror::Block("SamplingConstants"),
    ),
    (
        "crate::model::angles::AngleEntry",
        Mirror::Elements("AngleTable"),
    ),
    (
        "crate::model::chord::ChordEntry",
        Mirror::Elements("ChordTable"),
    ),
    (
        "crate::model::angles::ViewEntry",
        Mirror::Elements("ViewTable"),
    ),
];

/// The index in [`RESOURCES`] of a resource a row names.
fn resource_index(row: &PassRow, name: &str) -> usize {
    RESOURCES
        .iter()
        .position(|r| r.name == name)
        .unwrap_or_else(|| {
            panic!(
                "pass table: {} (glsl/{}) declares {name}, which is not in the resource table",
                row.pass, row.file
            )
        })
}

/// One variant's reflected SPIR-V (its `(binding, read, written)` uses and
/// its `LocalSize`) against its row: a problem for each use the row does
/// not declare (a read of a resource not declared read, a write of one not
/// declared written, any write of host data) and for a workgroup shape
/// other than the row's. The build fails on any.
pub fn undeclared(
    row: &PassRow,
    variant: &str,
    uses: &[(usize, bool, bool)],
    local_size: [u32; 3],
) -> Vec<String> {
    let declared = |list: &[&str], b: usize| list.iter().any(|n| resource_index(row, n) == b);
    let mut problems = Vec::new();
    for &(b, read, written) in uses {
        let resource = &RESOURCES[b];
        let host = resource.size == Size::HostData;
        if written && (host || !declared(row.writes, b)) {
            problems.push(format!(
                "{variant} writes {}, which its row ({}, glsl/{}) does not declare as written",
                resource.name, row.pass, row.file
            ));
        }
        if read && !host && !declared(row.reads, b) {
            problems.push(format!(
                "{variant} reads {}, which its row ({}, glsl/{}) does not declare as read",
                resource.name, row.pass, row.file
            ));
        }
    }
    if local_size != row.workgroup {
        problems.push(format!(
            "{variant} has the workgroup {local_size:?}, its row ({}) says {:?}",
            row.pass, row.workgroup
        ));
    }
    problems
}

/// A row's declarations that none of its variants (`uses`, one list each)
/// has: each declared read must be read, and each declared write written,
/// by some variant. The build fails on any.
pub fn unused_declarations(row: &PassRow, uses: &[&[(usize, bool, bool)]]) -> Vec<String> {
    let mut problems = Vec::new();
    for (list, what, written) in [(row.reads, "read", false), (row.writes, "written", true)] {
        for name in list {
            let b = resource_index(row, name);
            let seen = uses.iter().any(|variant| {
                variant
                    .iter()
                    .any(|&(r, read, w)| r == b && if written { w } else { read })
            });
            if !seen {
                problems.push(format!(
                    "the row of {} (glsl/{}) declares {name} as {what}, which none of its \
                     variants' SPIR-V does",
                    row.pass, row.file
                ));
            }
        }
    }
    problems
}
