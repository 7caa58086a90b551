//! An iteration as data: an ordered list of operations, each declaring the
//! resources it reads and writes, and the one function that derives the
//! barriers between them ([`plan_barriers`]).

pub use super::resources::Resource;
use super::table::{
    CORRECTION_GROUP, LATTICE_GROUP, LINE_GROUP, RAY_GROUP, ROW_BLOCK, SLICE_BLOCK,
};
use crate::model::geometry::Sampling;
use crate::model::kernel::{BackProjector, Prefilter};
use ash::vk;
use bytemuck::{Pod, Zeroable};

/// Upper bound on correction workgroups (each strides over the data).
const MAX_CORRECTION_GROUPS: u32 = 1024;

/// What the interpolation prefilter works on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PrefilterTarget {
    /// The volume's coefficients (the x pass reads the volume).
    Coefficients = 0,
    Backprojection = 1,
    Sensitivity = 2,
}

/// The compute passes (one pipeline each).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Pass {
    Forward,
    Backproject,
    Sensitivity,
    Correction,
    Update,
    /// RMSE and region statistics against the ground truth.
    Metrics,
    /// The prefilter along one axis (0, 1, 2), in place.
    Prefilter(PrefilterTarget, u8),
    /// One step of the quintic box spline's Chebyshev prefilter.
    Chebyshev(PrefilterTarget, ChebyshevStep),
    /// CC nearest neighbour: the forward projection in column form.
    ForwardColumns,
    /// CC nearest neighbour: the ratios summed over the rows of each slice.
    BinRows,
    /// CC nearest neighbour: the gather over the binned ratios, per column.
    GatherBinned,
    /// CC nearest neighbour: ones binned as [`Pass::BinRows`] bins ratios.
    BinOnes,
    /// CC nearest neighbour: the sensitivity from the binned ones.
    GatherBinnedSensitivity,
    /// BCC nearest neighbour: the gather by column and block of slices.
    GatherColumns,
    /// BCC nearest neighbour: the sensitivity by column and block of slices.
    GatherColumnsSensitivity,
    /// Opposite angles (chord model): the partners' projections mirrored
    /// from the firsts'.
    MirrorModel,
    /// Opposite angles: the partners' corrections folded into the firsts'.
    FoldRatios,
    /// The zero-ray skip: the sum of every ray's projection of the start
    /// of a submit, from the lattice (`sum_j l_j s_j`); the updates give
    /// it for the estimates they leave.
    ProjectionTotal,
}

/// Where a step of the Chebyshev prefilter reads and writes (iterates x_k,
/// right-hand side l the values to be filtered): x_1 = gamma l goes to A,
/// x_2 to B, then the odd steps overwrite A and the even ones B, each
/// invocation reading x_{k-2} at its own texel before it writes x_k there,
/// until the last step writes the target. Step k's weight omega_k is read
/// from the factors buffer at index k - 1 (push constant `step`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ChebyshevStep {
    /// x_1 = gamma l into A.
    First = 0,
    /// x_2 from x_1 (A) into B.
    Second = 1,
    /// Odd k: from x_{k-1} (B) and x_{k-2} (A) into A.
    Odd = 2,
    /// Even k: from x_{k-1} (A) and x_{k-2} (B) into B.
    Even = 3,
    /// The last (even) step: from A and B into the target.
    Last = 4,
}

impl ChebyshevStep {
    /// The role of step `k` (1-based) of `steps` (even, at least 4).
    pub fn of(k: u32, steps: u32) -> Self {
        debug_assert!(steps >= 4 && steps % 2 == 0 && (1..=steps).contains(&k));
        match k {
            1 => ChebyshevStep::First,
            2 => ChebyshevStep::Second,
            k if k == steps => ChebyshevStep::Last,
            k if k % 2 == 1 => ChebyshevStep::Odd,
            _ => ChebyshevStep::Even,
        }
    }
}

impl Pass {
    /// What the pass reads and what it writes: the single source of truth
    /// for synchronisation. Every shader variant that runs the pass binds
    /// only resources listed here, read only where read and written only
    /// where written: build.rs reflects each variant's SPIR-V and
    /// [`super::pipelines::undeclared_uses`] compares (tested for every
    /// problem). Host data (the sampling constants, the angle table, the
    /// prefilter factors) is never written, so it needs no barrier and is
    /// not listed.
    pub fn access(self) -> (Vec<Resource>, Vec<Resource>) {
        use Resource::*;
        if let Pass::Chebyshev(target, step) = self {
            let (rhs, out) = match target {
                PrefilterTarget::Coefficients => (Volume, Coefficients),
                PrefilterTarget::Backprojection => (Backprojection, Backprojection),
                PrefilterTarget::Sensitivity => (Sensitivity, Sensitivity),
            };
            return match step {
                ChebyshevStep::First => (vec![rhs], vec![IterateA]),
                ChebyshevStep::Second => (vec![rhs, IterateA], vec![IterateB]),
                ChebyshevStep::Odd => (vec![rhs, IterateA, IterateB], vec![IterateA]),
                ChebyshevStep::Even => (vec![rhs, IterateA, IterateB], vec![IterateB]),
                ChebyshevStep::Last => (vec![rhs, IterateA, IterateB], vec![out]),
            };
        }
        let (reads, writes): (&[Resource], &[Resource]) = match self {
            // The measurements for the zero-ray skip.
            Pass::Forward => (&[Volume, Coefficients, SliceOccupancy, Measured], &[Model]),
            // A gather split over angles adds to what it stored before.
            // A gather reads the volume for the zero-point skip.
            Pass::Backproject => (&[Ratio, Backprojection, Volume], &[Backprojection]),
            Pass::Sensitivity => (&[Sensitivity], &[Sensitivity]),
            Pass::Correction => (
                &[Measured, Model, Counters],
                &[Ratio, LogLikelihood, Counters],
            ),
            // It marks the slices that keep a non-zero point (cleared before)
            // and, for the zero-ray skip, sums the projection of what it
            // leaves.
            Pass::Update => (
                &[
                    Volume,
                    Backprojection,
                    Sensitivity,
                    Counters,
                    SliceOccupancy,
                ],
                &[Volume, Counters, SliceOccupancy, ProjectionTotals],
            ),
            Pass::Metrics => (&[Volume, Truth, Region], &[Metrics]),
            Pass::ForwardColumns => (&[Volume, SliceOccupancy, Measured], &[Model]),
            Pass::BinRows => (&[Ratio], &[BinnedRatio]),
            // Split over angles, it adds to what it stored before.
            Pass::GatherBinned => (&[BinnedRatio, Backprojection, Volume], &[Backprojection]),
            Pass::BinOnes => (&[], &[BinnedRatio]),
            Pass::GatherBinnedSensitivity => (&[BinnedRatio, Sensitivity], &[Sensitivity]),
            Pass::GatherColumns => (&[Ratio, Backprojection, Volume], &[Backprojection]),
            Pass::GatherColumnsSensitivity => (&[Sensitivity], &[Sensitivity]),
            Pass::MirrorModel => (&[Model], &[Model]),
            Pass::FoldRatios => (&[Ratio], &[Ratio]),
            Pass::ProjectionTotal => (&[Volume, Sensitivity], &[ProjectionTotals]),
            // The x pass reads the volume and, in its back substitution,
            // the coefficients it wrote.
            Pass::Prefilter(PrefilterTarget::Coefficients, 0) => {
                (&[Volume, Coefficients], &[Coefficients])
            }
            Pass::Prefilter(PrefilterTarget::Coefficients, _) => (&[Coefficients], &[Coefficients]),
            Pass::Prefilter(PrefilterTarget::Backprojection, _) => {
                (&[Backprojection], &[Backprojection])
            }
            Pass::Prefilter(PrefilterTarget::Sensitivity, _) => (&[Sensitivity], &[Sensitivity]),
            Pass::Chebyshev(..) => unreachable!("handled above"),
        };
        (reads.to_vec(), writes.to_vec())
    }
}

/// Push constants of every pass (`PassConstants` in glsl/include/pass_constants.glsl).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PassConstants {
    pub slot: u32,
    pub n_data: u32,
    pub partials_per_slot: u32,
    /// Chebyshev prefilter: the step's index into the weights (k - 1).
    pub step: u32,
    /// Forward projection, correction, binning and gather: the angles of
    /// this dispatch.
    pub angle_begin: u32,
    pub angle_end: u32,
    /// MLEM: the power of two the measured data were divided by (the
    /// engine sets it when it records; 1 outside a reconstruction), and its
    /// natural logarithm.
    pub data_scale: f32,
    pub log_data_scale: f32,
    /// Gather: add to what an earlier dispatch of the same gather stored.
    pub accumulate: u32,
    /// Update (ordered subsets): a point the subset does not see keeps its value.
    pub keep_unseen: u32,
    /// Gather of the back-projection: skip points whose value is 0.
    /// Forward projection: clip rays to the slice occupancy.
    pub skip_zero: u32,
    /// Forward projection and correction of MLEM: skip the rays that
    /// measured 0.
    pub skip_zero_rays: u32,
    /// Forward projection of opposite pairs' firsts: the angles from each
    /// to its partner (0: none).
    pub partner_offset: u32,
}

/// One recorded operation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Op {
    Dispatch {
        pass: Pass,
        groups: [u32; 3],
        constants: PassConstants,
    },
    /// Fill a buffer with zeros (transfer).
    Clear(Resource),
    /// Copy `depth` z-slices of image `src` from `src_z` into image `dst`
    /// at `dst_z` (transfer): the subsets' sensitivities to and from their
    /// stack.
    Copy {
        src: Resource,
        src_z: u32,
        dst: Resource,
        dst_z: u32,
        depth: u32,
    },
    /// Write timestamp query `n` once all earlier work is done.
    Timestamp(u32),
}

impl Op {
    fn access(&self) -> (Vec<Resource>, Vec<Resource>) {
        match self {
            Op::Dispatch { pass, .. } => pass.access(),
            Op::Clear(
                r @ (Resource::Counters
                | Resource::LogLikelihood
                | Resource::SliceOccupancy
                | Resource::ProjectionTotals),
            ) => (vec![], vec![*r]),
            Op::Clear(r) => panic!("only buffers of statistics are cleared, not {r:?}"),
            Op::Copy { src, dst, .. } => (vec![*src], vec![*dst]),
            Op::Timestamp(_) => (vec![], vec![]),
        }
    }

    fn stage(&self) -> vk::PipelineStageFlags {
        match self {
            Op::Dispatch { .. } => vk::PipelineStageFlags::COMPUTE_SHADER,
            Op::Clear(_) | Op::Copy { .. } => vk::PipelineStageFlags::TRANSFER,
            Op::Timestamp(_) => vk::PipelineStageFlags::empty(),
        }
    }

    fn write_access(&self) -> vk::AccessFlags {
        match self {
            Op::Dispatch { .. } => vk::AccessFlags::SHADER_WRITE,
            Op::Clear(_) | Op::Copy { .. } => vk::AccessFlags::TRANSFER_WRITE,
            Op::Timestamp(_) => vk::AccessFlags::empty(),
        }
    }
}

/// A global memory barrier before an operation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Barrier {
    pub src_stage: vk::PipelineStageFlags,
    pub dst_stage: vk::PipelineStageFlags,
    pub src_access: vk::AccessFlags,
    pub dst_access: vk::AccessFlags,
}

/// For each operation, the barrier that must precede it (if any).
///
/// A barrier is placed before an operation that reads or writes a resource
/// written since the last barrier (read-after-write, write-after-write), or
/// writes one read since then (write-after-read, an execution dependency).
/// It waits for every stage that ran since the last barrier and makes their
/// writes visible to both stages vkem records, compute and transfer: a
/// barrier forgets the accesses it covers, so it must order them before
/// every later operation, also a transfer that writes what a dispatch read
/// (the slice occupancy's clear after the forward projection that read it).
pub fn plan_barriers(ops: &[Op]) -> Vec<Option<Barrier>> {
    let mut written: Vec<Resource> = Vec::new();
    let mut read: Vec<Resource> = Vec::new();
    let mut stages = vk::PipelineStageFlags::empty();
    let mut writes = vk::AccessFlags::empty();
    let mut plan = Vec::with_capacity(ops.len());
    for op in ops {
        let (reads, writes_now) = op.access();
        let hazard = reads.iter().any(|r| written.contains(r))
            || writes_now
                .iter()
                .any(|r| written.contains(r) || read.contains(r));
        if hazard {
            plan.push(Some(Barrier {
                src_stage: stages,
                dst_stage: vk::PipelineStageFlags::COMPUTE_SHADER
                    | vk::PipelineStageFlags::TRANSFER,
                src_access: writes,
                dst_access: vk::AccessFlags::SHADER_READ
                    | vk::AccessFlags::SHADER_WRITE
                    | vk::AccessFlags::TRANSFER_READ
                    | vk::AccessFlags::TRANSFER_WRITE,
            }));
            written.clear();
            read.clear();
            stages = vk::PipelineStageFlags::empty();
            writes = vk::AccessFlags::empty();
        } else {
            plan.push(None);
        }
        if !op.stage().is_empty() {
            stages |= op.stage();
        }
        if !writes_now.is_empty() {
            writes |= op.write_access();
        }
        read.extend_from_slice(&reads);
        written.extend_from_slice(&writes_now);
    }
    plan
}

/// How a kernel's interpolation prefilter is dispatched.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PrefilterDispatch {
    /// Separable: one invocation per lattice line along each axis, the
    /// workgroups of the x, y and z passes.
    Lines([[u32; 3]; 3]),
    /// Chebyshev iteration: `steps` (even, at least 4) stencil passes of
    /// one invocation per lattice point.
    Chebyshev { steps: u32 },
}

/// How a problem's back-projection and sensitivity are gathered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GatherForm {
    /// One invocation per lattice point ([`Pass::Backproject`],
    /// [`Pass::Sensitivity`]), [`Dispatches::angles_per_gather`] angles per
    /// dispatch.
    PerPoint,
    /// CC nearest neighbour: rows binned into slices ([`Pass::BinRows`],
    /// [`Pass::BinOnes`]), then one invocation per lattice column and block
    /// of `SLICE_BLOCK` slices ([`Pass::GatherBinned`],
    /// [`Pass::GatherBinnedSensitivity`]).
    SliceBinned {
        /// One invocation per (pixel column, lattice slice, angle).
        bins: [u32; 3],
        columns: [u32; 3],
        angles_per_gather: u32,
    },
    /// BCC nearest neighbour: one invocation per storage column and block
    /// of `SLICE_BLOCK` slices ([`Pass::GatherColumns`],
    /// [`Pass::GatherColumnsSensitivity`]).
    BccColumns {
        columns: [u32; 3],
        angles_per_gather: u32,
    },
}

/// Workgroup counts and data sizes of the passes for one problem.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Dispatches {
    /// One invocation per ray.
    pub forward: [u32; 3],
    /// The forward projection in column form (CC nearest neighbour), when
    /// chosen: one invocation per pixel column, block of `ROW_BLOCK` rows
    /// and angle.
    pub forward_columns: Option<[u32; 3]>,
    /// One invocation per lattice point (back-projection, sensitivity, update).
    pub lattice: [u32; 3],
    /// Fixed grid striding over the data.
    pub correction: [u32; 3],
    /// One group per 4 x 4 column of the lattice, striding over z.
    pub metrics: [u32; 3],
    /// The prefilter's dispatches; `None` without a prefilter.
    pub prefilter: Option<PrefilterDispatch>,
    /// The back-projection is followed by the prefilter (the matched
    /// transpose of a prefiltered forward projector; not for voxel-driven).
    pub prefilter_back: bool,
    /// Number of angles.
    pub angles: u32,
    /// Angles per per-point gather dispatch (bounds the work of one
    /// invocation; the column gathers carry their own).
    pub angles_per_gather: u32,
    /// How the back-projection and the sensitivity are gathered.
    pub gather: GatherForm,
    /// Number of projection values.
    pub n_data: u32,
    /// The angles of each subset in visiting order, contiguous in the
    /// engine's angle order (one range of every angle for MLEM).
    pub subsets: Vec<Angles>,
    /// Where each subset's sensitivity comes from.
    pub subset_sensitivity: SubsetSensitivity,
    /// Storage slices of the lattice (a sensitivity's depth in the stack).
    pub nz: u32,
    /// The back-projection's gathers skip points whose value is 0 (never
    /// with a prefiltered pair, whose filter mixes them into their
    /// neighbours').
    pub skip_zero_points: bool,
    /// The nearest-neighbour forward projections skip the storage slices
    /// that hold only zeros and clip their rays to each slice's occupied
    /// rectangle (glsl/include/occupancy.glsl).
    pub clip_rays: bool,
    /// The rays that measured 0 are neither projected nor corrected
    /// (matched pairs only: the log-likelihood then takes the sum of all
    /// projections from `sum_j l_j s_j`, which needs `s = A^T 1`).
    pub skip_zero_rays: bool,
    /// Opposite angles paired (chord model), per subset: the subset's
    /// angles [b, b + P) are its pairs' firsts, [b + P, b + 2P) their
    /// partners (theta + pi), the rest unpaired; its forward projection
    /// computes the firsts and mirrors them, its gather folds the partners'
    /// corrections into the firsts' and gathers those. 0: no pairing.
    pub pairs: Vec<u32>,
}

/// The angles a pass covers, in the engine's order: all of them for MLEM,
/// a subset's for OSEM.
pub type Angles = std::ops::Range<u32>;

/// Where the update of a sub-iteration finds its subset's sensitivity.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SubsetSensitivity {
    /// One subset (MLEM): the sensitivity of every angle, computed once.
    Whole,
    /// Computed once per subset into a stack (`S` lattices) and copied
    /// into place before each update.
    Stored,
    /// Gathered again before each update, where the stack does not fit:
    /// one more gather of ones per sub-iteration.
    Recomputed,
}

impl Dispatches {
    /// The dispatches of a problem, with the workgroup shapes of the table
    /// and the gather split so that one invocation stays within
    /// `budget` loop iterations ([`super::limits::loop_budget`] of the
    /// device).
    ///
    /// `column_gather` chooses a gather by lattice column
    /// ([`GatherForm::SliceBinned`] on CC, [`GatherForm::BccColumns`] on
    /// BCC) where it applies: nearest neighbour, matched, within the loop
    /// budget.
    /// `columns` chooses the column-form forward projection
    /// ([`Pass::ForwardColumns`]) where it applies: CC, nearest neighbour,
    /// within the loop budget.
    pub fn new(
        sampling: &Sampling,
        back: BackProjector,
        column_gather: bool,
        columns: bool,
        budget: u64,
    ) -> Dispatches {
        let c = &sampling.constants;
        let n_data = sampling.geometry.len() as u32;
        let groups = |n: [u32; 3], shape: [u32; 3]| [0, 1, 2].map(|i| n[i].div_ceil(shape[i]));
        let correction_groups = n_data
            .div_ceil(CORRECTION_GROUP[0])
            .clamp(1, MAX_CORRECTION_GROUPS);
        let [mx, my, _] = groups([c.nx, c.ny, 1], LATTICE_GROUP);
        Dispatches {
            forward: groups([c.nu, c.nv, c.n_angles], RAY_GROUP),
            forward_columns: (columns && super::limits::column_forward_applies(sampling, budget))
                .then(|| groups([c.nu, c.nv.div_ceil(ROW_BLOCK), c.n_angles], RAY_GROUP)),
            lattice: groups([c.nx, c.ny, c.nz], LATTICE_GROUP),
            correction: [correction_groups, 1, 1],
            // Each invocation strides over z.
            metrics: [mx, my, 1],
            prefilter: sampling.kernel.prefilter().map(|p| match p {
                Prefilter::CubicSpline => PrefilterDispatch::Lines([
                    groups([c.ny, c.nz, 1], LINE_GROUP),
                    groups([c.nx, c.nz, 1], LINE_GROUP),
                    groups([c.nx, c.ny, 1], LINE_GROUP),
                ]),
                Prefilter::QuinticBox => PrefilterDispatch::Chebyshev {
                    steps: crate::model::kernel::QUINTIC_PREFILTER_STEPS,
                },
            }),
            prefilter_back: sampling.kernel.prefiltered() && back == BackProjector::Matched,
            angles: c.n_angles,
            angles_per_gather: super::limits::angles_per_gather(sampling, back, budget),
            gather: {
                let blocks = c.nz.div_ceil(SLICE_BLOCK);
                let columns = groups([c.nx, c.ny, blocks], LATTICE_GROUP);
                if column_gather && super::limits::slice_binned_applies(sampling, back, budget) {
                    GatherForm::SliceBinned {
                        bins: groups([c.nu, c.nz, c.n_angles], RAY_GROUP),
                        columns,
                        angles_per_gather: super::limits::binned_angles_per_gather(
                            sampling, budget,
                        ),
                    }
                } else if column_gather && super::limits::bcc_columns_apply(sampling, back, budget)
                {
                    GatherForm::BccColumns {
                        columns,
                        angles_per_gather: super::limits::bcc_columns_angles_per_gather(
                            sampling, budget,
                        ),
                    }
                } else {
                    GatherForm::PerPoint
                }
            },
            n_data,
            // One subset of every angle: MLEM.
            subsets: std::iter::once(0..c.n_angles).collect(),
            subset_sensitivity: SubsetSensitivity::Whole,
            nz: c.nz,
            skip_zero_points: false,
            clip_rays: false,
            skip_zero_rays: false,
            pairs: vec![0],
        }
    }

    /// The same dispatches for ordered subsets: `subsets` are the angle
    /// ranges of the subsets in visiting order (contiguous in the engine's
    /// angle order, together every angle once), `sensitivity` where each
    /// one's sensitivity comes from (`Whole` for a single subset only).
    pub fn with_subsets(mut self, subsets: Vec<Angles>, sensitivity: SubsetSensitivity) -> Self {
        debug_assert_eq!(subsets.len() == 1, sensitivity == SubsetSensitivity::Whole);
        debug_assert_eq!(
            subsets.iter().map(|r| r.len() as u32).sum::<u32>(),
            self.angles
        );
        self.pairs = vec![0; subsets.len()];
        self.subsets = subsets;
        self.subset_sensitivity = sensitivity;
        self
    }

    /// The dispatch of `pass` writing statistics slot `slot`.
    pub fn op(&self, pass: Pass, slot: u32) -> Op {
        self.op_with(pass, slot, |_| {})
    }

    /// As [`Dispatches::op`], with its push constants adjusted by `adjust`
    /// (a gather's angle range, a Chebyshev step's index).
    fn op_with(&self, pass: Pass, slot: u32, adjust: impl FnOnce(&mut PassConstants)) -> Op {
        let groups = match pass {
            Pass::Forward => self.forward,
            // One layer per pair (`op_for` sets it).
            Pass::MirrorModel | Pass::FoldRatios => [self.forward[0], self.forward[1], 1],
            Pass::ForwardColumns => self
                .forward_columns
                .expect("a column-form forward projection without its dispatch"),
            Pass::Correction => self.correction,
            Pass::Metrics => self.metrics,
            Pass::Prefilter(_, axis) => match self.prefilter {
                Some(PrefilterDispatch::Lines(groups)) => groups[axis as usize],
                other => panic!("a separable prefilter pass without one: {other:?}"),
            },
            Pass::Backproject
            | Pass::Sensitivity
            | Pass::Update
            | Pass::ProjectionTotal
            | Pass::Chebyshev(..) => self.lattice,
            Pass::BinRows | Pass::BinOnes => match self.gather {
                GatherForm::SliceBinned { bins, .. } => bins,
                other => panic!("{pass:?} without the slice-binned gather: {other:?}"),
            },
            Pass::GatherBinned
            | Pass::GatherBinnedSensitivity
            | Pass::GatherColumns
            | Pass::GatherColumnsSensitivity => match self.gather {
                GatherForm::SliceBinned { columns, .. }
                | GatherForm::BccColumns { columns, .. } => columns,
                GatherForm::PerPoint => panic!("{pass:?} without a column gather"),
            },
        };
        let partials_per_slot = match pass {
            Pass::Metrics => self.metrics[0] * self.metrics[1],
            _ => self.correction[0],
        };
        let mut constants = PassConstants {
            slot,
            n_data: self.n_data,
            partials_per_slot,
            step: 0,
            angle_begin: 0,
            angle_end: self.angles,
            data_scale: 1.0,
            log_data_scale: 0.0,
            accumulate: 0,
            keep_unseen: 0,
            skip_zero: 0,
            skip_zero_rays: 0,
            partner_offset: 0,
        };
        adjust(&mut constants);
        Op::Dispatch {
            pass,
            groups,
            constants,
        }
    }

    /// The gather of the back-projection, or of the sensitivity: its
    /// binning pass (if any), its gather pass, and the gather's angles per
    /// dispatch.
    fn gather_passes(&self, sensitivity: bool) -> (Option<Pass>, Pass, u32) {
        let pick = |back: Pass, sens: Pass| if sensitivity { sens } else { back };
        match self.gather {
            GatherForm::PerPoint => (
                None,
                pick(Pass::Backproject, Pass::Sensitivity),
                self.angles_per_gather,
            ),
            GatherForm::SliceBinned {
                angles_per_gather, ..
            } => (
                Some(pick(Pass::BinRows, Pass::BinOnes)),
                pick(Pass::GatherBinned, Pass::GatherBinnedSensitivity),
                angles_per_gather,
            ),
            GatherForm::BccColumns {
                angles_per_gather, ..
            } => (
                None,
                pick(Pass::GatherColumns, Pass::GatherColumnsSensitivity),
                angles_per_gather,
            ),
        }
    }

    /// Every angle: what MLEM's passes cover.
    pub fn all_angles(&self) -> Angles {
        0..self.angles
    }

    /// The dispatch of `pass` over the angles `angles` only: the forward
    /// passes, the binning and the pairs' mirror and fold get one layer of
    /// workgroups per angle of the range, the correction the range's data;
    /// their push constants carry it.
    fn op_for(&self, pass: Pass, slot: u32, angles: &Angles) -> Op {
        let mut op = self.op_with(pass, slot, |c| {
            c.angle_begin = angles.start;
            c.angle_end = angles.end;
        });
        if let Op::Dispatch { groups, .. } = &mut op {
            if matches!(
                pass,
                Pass::Forward
                    | Pass::ForwardColumns
                    | Pass::BinRows
                    | Pass::BinOnes
                    | Pass::MirrorModel
                    | Pass::FoldRatios
            ) {
                groups[2] = (angles.end - angles.start).div_ceil(RAY_GROUP[2]);
            }
        }
        op
    }

    /// The back-projection (or the sensitivity) over the angle ranges
    /// `ranges` writing slot `slot`: per range the binning pass, then the
    /// gather as dispatches of at most its angles per dispatch each (a
    /// dispatch after the first adds to the earlier); with `skip_zero`
    /// not at the points whose estimate is 0.
    fn gather_ops(
        &self,
        sensitivity: bool,
        skip_zero: bool,
        slot: u32,
        ranges: &[Angles],
    ) -> Vec<Op> {
        let (bin, pass, step) = self.gather_passes(sensitivity);
        let step = step.max(1);
        let mut ops: Vec<Op> = Vec::new();
        let mut first = true;
        for angles in ranges.iter().filter(|r| !r.is_empty()) {
            ops.extend(bin.map(|b| self.op_for(b, slot, angles)));
            for begin in angles.clone().step_by(step as usize) {
                ops.push(self.op_with(pass, slot, |c| {
                    c.angle_begin = begin;
                    c.angle_end = (begin + step).min(angles.end);
                    c.accumulate = u32::from(!first);
                    c.skip_zero = u32::from(skip_zero && !sensitivity);
                }));
                first = false;
            }
        }
        ops
    }

    /// The opposite pairs of the subset whose angles are `angles` (0 for
    /// any other range: it is computed whole).
    fn pairs_of(&self, angles: &Angles) -> u32 {
        self.subsets
            .iter()
            .position(|r| r == angles)
            .map_or(0, |q| self.pairs[q])
    }

    /// The angle ranges a projection or gather computes directly: with
    /// paired opposite angles the firsts and the unpaired ones.
    fn computed_ranges(&self, angles: &Angles) -> Vec<Angles> {
        let p = self.pairs_of(angles);
        if p == 0 {
            return vec![angles.clone()];
        }
        vec![
            angles.start..angles.start + p,
            angles.start + 2 * p..angles.end,
        ]
    }

    /// The mirror or fold pass of the pairs of `angles`, if it has any: over
    /// the pairs' firsts (their partners follow them).
    fn pair_op(&self, pass: Pass, slot: u32, angles: &Angles) -> Option<Op> {
        let p = self.pairs_of(angles);
        (p > 0).then(|| self.op_for(pass, slot, &(angles.start..angles.start + p)))
    }

    /// The forward projection of the volume (after the prefilter, if any).
    pub fn forward_ops(&self, slot: u32) -> Vec<Op> {
        self.forward_ops_for(slot, &self.all_angles())
    }

    /// The forward projection of the volume at the angles `angles`.
    pub fn forward_ops_for(&self, slot: u32, angles: &Angles) -> Vec<Op> {
        self.forward_ops_skipping(slot, angles, false)
    }

    /// As [`Dispatches::forward_ops_for`]; with `skip_zero_rays` the rays
    /// that measured 0 (both of a pair) are left at 0, not projected.
    fn forward_ops_skipping(&self, slot: u32, angles: &Angles, skip_zero_rays: bool) -> Vec<Op> {
        let pairs = self.pairs_of(angles);
        let mut ops = self.prefilter_ops(PrefilterTarget::Coefficients);
        let pass = match self.forward_columns {
            Some(_) => Pass::ForwardColumns,
            None => Pass::Forward,
        };
        for range in self
            .computed_ranges(angles)
            .iter()
            .filter(|r| !r.is_empty())
        {
            let mut op = self.op_for(pass, slot, range);
            if let Op::Dispatch { constants, .. } = &mut op {
                constants.skip_zero = u32::from(self.clip_rays);
                constants.skip_zero_rays = u32::from(skip_zero_rays);
                // The firsts of the pairs come first.
                if pairs > 0 && range.start == angles.start {
                    constants.partner_offset = pairs;
                }
            }
            ops.push(op);
        }
        ops.extend(self.pair_op(Pass::MirrorModel, slot, angles));
        ops
    }

    /// The correction of the angles `angles` into slot `slot`. With
    /// `skip_zero_rays` the log-likelihood takes the skipped rays'
    /// projections from the slot's projection total (MLEM): the update
    /// before wrote it, and the `first` slot of a submit gets it from
    /// [`Pass::ProjectionTotal`]. With subsets, whose sub-iterations'
    /// log-likelihood is not reported, there is none.
    fn correction_ops(
        &self,
        slot: u32,
        angles: &Angles,
        skip_zero_rays: bool,
        first: bool,
    ) -> Vec<Op> {
        let mut ops = Vec::new();
        if skip_zero_rays && first && self.subset_sensitivity == SubsetSensitivity::Whole {
            ops.push(self.op(Pass::ProjectionTotal, slot));
        }
        let mut op = self.op_for(Pass::Correction, slot, angles);
        if let Op::Dispatch { constants, .. } = &mut op {
            constants.skip_zero_rays = u32::from(skip_zero_rays);
        }
        ops.push(op);
        ops
    }

    /// The back-projection of the ratios (then the prefilter, if any) at
    /// every lattice point: the whole transpose, whatever the volume holds.
    pub fn back_ops(&self, slot: u32) -> Vec<Op> {
        self.back_ops_for(slot, &self.all_angles(), false)
    }

    /// The back-projection of the ratios of the angles `angles`; with
    /// `skip_zero_points` (MLEM's, where the option is on) not at the
    /// points whose estimate is 0, which the update keeps at 0.
    pub fn back_ops_for(&self, slot: u32, angles: &Angles, skip_zero_points: bool) -> Vec<Op> {
        let mut ops: Vec<Op> = self
            .pair_op(Pass::FoldRatios, slot, angles)
            .into_iter()
            .collect();
        let skip = skip_zero_points && self.skip_zero_points;
        ops.extend(self.gather_ops(false, skip, slot, &self.computed_ranges(angles)));
        if self.prefilter_back {
            ops.extend(self.prefilter_ops(PrefilterTarget::Backprojection));
        }
        ops
    }

    /// The sensitivity `s = A^T 1` (then the prefilter, if any).
    pub fn sensitivity_ops(&self) -> Vec<Op> {
        self.sensitivity_ops_for(&self.all_angles())
    }

    /// The sensitivity of the angles `angles`, `s_q = A_q^T 1`.
    pub fn sensitivity_ops_for(&self, angles: &Angles) -> Vec<Op> {
        // Every angle: the ones are not folded.
        let mut ops = self.gather_ops(true, false, 0, std::slice::from_ref(angles));
        if self.prefilter_back {
            ops.extend(self.prefilter_ops(PrefilterTarget::Sensitivity));
        }
        ops
    }

    /// The subsets' sensitivities into the stack, one after the other
    /// (only where they are stored).
    pub fn subset_sensitivity_ops(&self) -> Vec<Op> {
        let mut ops = Vec::new();
        if self.subset_sensitivity == SubsetSensitivity::Stored {
            for (q, angles) in self.subsets.iter().enumerate() {
                ops.extend(self.sensitivity_ops_for(angles));
                ops.push(Op::Copy {
                    src: Resource::Sensitivity,
                    src_z: 0,
                    dst: Resource::SubsetSensitivities,
                    dst_z: q as u32 * self.nz,
                    depth: self.nz,
                });
            }
        }
        ops
    }

    fn prefilter_ops(&self, target: PrefilterTarget) -> Vec<Op> {
        match self.prefilter {
            Some(PrefilterDispatch::Lines(_)) => (0..3)
                .map(|axis| self.op(Pass::Prefilter(target, axis), 0))
                .collect(),
            Some(PrefilterDispatch::Chebyshev { steps }) => (1..=steps)
                .map(|k| {
                    let pass = Pass::Chebyshev(target, ChebyshevStep::of(k, steps));
                    self.op_with(pass, 0, |c| c.step = k - 1)
                })
                .collect(),
            None => Vec::new(),
        }
    }
}

/// The phases of an MLEM iteration, each followed by a timestamp so that
/// the log shows where an iteration's device time goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// The forward projection (with the prefilter, if any).
    Forward = 0,
    /// The correction c = y / p and the log-likelihood.
    Correction = 1,
    /// The back-projection by gather (with the prefilter, if any).
    Gather = 2,
    /// The multiplicative update.
    Update = 3,
    /// The figures of merit (empty without a truth).
    Metrics = 4,
}

impl Phase {
    /// Every phase, in recording order.
    pub const ALL: [Phase; 5] = [
        Phase::Forward,
        Phase::Correction,
        Phase::Gather,
        Phase::Update,
        Phase::Metrics,
    ];

    /// The timestamp written after this phase of iteration `n` (0-based)
    /// of a submit; timestamp 0 precedes the first iteration.
    pub fn timestamp(self, n: u32) -> u32 {
        1 + n * Phase::ALL.len() as u32 + self as u32
    }
}

/// The operations of `iterations` MLEM iterations, followed by one forward
/// projection and correction that give the log-likelihood of the final
/// estimate: [`osem_ops`] with one subset.
pub fn mlem_ops(iterations: u32, d: &Dispatches, timestamps: bool, metrics: bool) -> Vec<Op> {
    osem_ops(0, iterations, d, timestamps, metrics)
}

/// The operations of `n` sub-iterations, the first being sub-iteration
/// `first` of the run (it visits subset `first mod S`), followed by one
/// forward projection and correction of every angle that give the
/// log-likelihood of the final estimate. A sub-iteration projects,
/// corrects and gathers its subset's angles, brings its subset's
/// sensitivity into place (for S > 1), and updates; with one subset that is
/// an MLEM iteration. Statistics slot `n` holds the correction of the
/// estimate sub-iteration `n` starts from (the tail's in the last slot),
/// the update of sub-iteration `n` and, with `metrics`, the figures of
/// merit of its result. With `timestamps`, timestamp 0 precedes the first
/// sub-iteration and [`Phase::timestamp`] follows each phase of each.
pub fn osem_ops(first: u32, n: u32, d: &Dispatches, timestamps: bool, metrics: bool) -> Vec<Op> {
    let mut ops = vec![
        Op::Clear(Resource::Counters),
        Op::Clear(Resource::LogLikelihood),
        Op::Clear(Resource::ProjectionTotals),
    ];
    let stamp = |ops: &mut Vec<Op>, phase: Phase, n: u32| {
        if timestamps {
            ops.push(Op::Timestamp(phase.timestamp(n)));
        }
    };
    if timestamps {
        ops.push(Op::Timestamp(0));
    }
    let s = d.subsets.len() as u32;
    for i in 0..n {
        let q = ((first + i) % s) as usize;
        let angles = &d.subsets[q];
        ops.extend(d.forward_ops_skipping(i, angles, d.skip_zero_rays));
        stamp(&mut ops, Phase::Forward, i);
        ops.extend(d.correction_ops(i, angles, d.skip_zero_rays, i == 0));
        stamp(&mut ops, Phase::Correction, i);
        ops.extend(d.back_ops_for(i, angles, true));
        match d.subset_sensitivity {
            SubsetSensitivity::Whole => {}
            SubsetSensitivity::Stored => ops.push(Op::Copy {
                src: Resource::SubsetSensitivities,
                src_z: q as u32 * d.nz,
                dst: Resource::Sensitivity,
                dst_z: 0,
                depth: d.nz,
            }),
            SubsetSensitivity::Recomputed => ops.extend(d.sensitivity_ops_for(angles)),
        }
        stamp(&mut ops, Phase::Gather, i);
        ops.push(Op::Clear(Resource::SliceOccupancy));
        ops.push(d.op_with(Pass::Update, i, |c| {
            c.keep_unseen = u32::from(d.subset_sensitivity != SubsetSensitivity::Whole);
            // The projection total of the estimate it leaves, for the
            // correction of the next slot.
            c.skip_zero_rays = u32::from(d.skip_zero_rays && c.keep_unseen == 0);
        }));
        stamp(&mut ops, Phase::Update, i);
        if metrics {
            ops.push(d.op(Pass::Metrics, i));
        }
        stamp(&mut ops, Phase::Metrics, i);
    }
    // With subsets the sensitivity now held is one subset's, not the
    // whole acquisition's that the projection total needs.
    let skip = d.skip_zero_rays && d.subset_sensitivity == SubsetSensitivity::Whole;
    ops.extend(d.forward_ops_skipping(n, &d.all_angles(), skip));
    ops.extend(d.correction_ops(n, &d.all_angles(), skip, n == 0));
    ops
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dispatches() -> Dispatches {
        Dispatches {
            forward: [1, 1, 1],
            forward_columns: None,
            lattice: [1, 1, 1],
            correction: [1, 1, 1],
            metrics: [1, 1, 1],
            prefilter: None,
            prefilter_back: false,
            angles: 1,
            angles_per_gather: 1,
            gather: GatherForm::PerPoint,
            n_data: 1,
            subsets: std::iter::once(0..1).collect(),
            subset_sensitivity: SubsetSensitivity::Whole,
            nz: 1,
            skip_zero_points: false,
            clip_rays: false,
            skip_zero_rays: false,
            pairs: vec![0],
        }
    }

    /// The index of the first dispatch of `pass` in `ops`.
    fn position_of(ops: &[Op], pass: Pass) -> usize {
        ops.iter()
            .position(|op| matches!(op, Op::Dispatch { pass: p, .. } if *p == pass))
            .unwrap_or_else(|| panic!("no {pass:?} among the ops"))
    }

    #[test]
    fn every_pass_waits_for_its_producer() {
        let ops = mlem_ops(2, &dispatches(), true, false);
        let plan = plan_barriers(&ops);
        // Skip the clears, the first timestamp and the first forward.
        for (i, (op, barrier)) in ops.iter().zip(&plan).enumerate().skip(5) {
            if let Op::Dispatch { pass, .. } = op {
                // Each pass of an iteration consumes the previous one's output.
                assert!(barrier.is_some(), "op {i} ({pass:?}) has no barrier");
            }
        }
        // The three clears touch different buffers: no barrier between
        // them, and none before the first.
        assert_eq!(&plan[..3], [None; 3]);
        // The first forward only reads the volume, which nothing wrote.
        assert_eq!(plan[4], None);
        assert!(plan.iter().flatten().all(|b| !b.src_stage.is_empty()));
    }

    #[test]
    fn metrics_wait_for_the_update_and_the_next_forward_need_not_wait_for_them() {
        let ops = mlem_ops(2, &dispatches(), false, true);
        let plan = plan_barriers(&ops);
        let metrics: Vec<usize> = ops
            .iter()
            .enumerate()
            .filter(|(_, op)| {
                matches!(
                    op,
                    Op::Dispatch {
                        pass: Pass::Metrics,
                        ..
                    }
                )
            })
            .map(|(i, _)| i)
            .collect();
        assert_eq!(metrics.len(), 2);
        for &i in &metrics {
            assert!(
                plan[i].is_some(),
                "metrics read the volume the update wrote"
            );
            // The next forward projection only reads the volume, as the metrics do.
            assert!(plan[i + 1].is_none());
        }
    }

    #[test]
    fn prefilter_passes_are_chained() {
        let d = Dispatches {
            prefilter: Some(PrefilterDispatch::Lines([[1, 1, 1]; 3])),
            prefilter_back: true,
            ..dispatches()
        };
        let ops = mlem_ops(1, &d, false, false);
        let plan = plan_barriers(&ops);
        // Three clears, then x, y, z prefilter of the coefficients, forward.
        assert!(matches!(
            ops[3],
            Op::Dispatch {
                pass: Pass::Prefilter(PrefilterTarget::Coefficients, 0),
                ..
            }
        ));
        assert_eq!(plan[3], None, "the x pass reads the volume nothing wrote");
        for (i, barrier) in plan.iter().enumerate().take(7).skip(4) {
            assert!(barrier.is_some(), "op {i} reads what op {} wrote", i - 1);
        }
        // The update waits for the last prefilter pass of the back-projection.
        let u = position_of(&ops, Pass::Update);
        // The slice occupancy is cleared for the update to mark.
        assert_eq!(ops[u - 1], Op::Clear(Resource::SliceOccupancy));
        assert!(matches!(
            ops[u - 2],
            Op::Dispatch {
                pass: Pass::Prefilter(PrefilterTarget::Backprojection, 2),
                ..
            }
        ));
        assert!(plan[u].is_some());
    }

    #[test]
    fn chebyshev_steps_alternate_their_iterates_and_end_in_the_target() {
        let d = Dispatches {
            prefilter: Some(PrefilterDispatch::Chebyshev { steps: 6 }),
            prefilter_back: true,
            ..dispatches()
        };
        let ops = d.back_ops(0);
        // The gather, then six steps, each waiting for the one before.
        assert_eq!(ops.len(), 7);
        let plan = plan_barriers(&ops);
        let roles: Vec<ChebyshevStep> = ops[1..]
            .iter()
            .enumerate()
            .map(|(i, op)| match op {
                Op::Dispatch {
                    pass: Pass::Chebyshev(PrefilterTarget::Backprojection, role),
                    constants,
                    ..
                } => {
                    assert_eq!(constants.step, i as u32);
                    *role
                }
                other => panic!("{other:?}"),
            })
            .collect();
        use ChebyshevStep::*;
        assert_eq!(roles, [First, Second, Odd, Even, Odd, Last]);
        assert!(plan[1..].iter().all(Option::is_some));
        // The last step writes the back-projection; the update waits for it.
        let (_, writes) = ops[6].access();
        assert_eq!(writes, [Resource::Backprojection]);
    }

    #[test]
    fn a_timestamp_follows_every_phase_of_every_iteration() {
        let ops = mlem_ops(2, &dispatches(), true, false);
        let stamps: Vec<u32> = ops
            .iter()
            .filter_map(|op| match op {
                Op::Timestamp(n) => Some(*n),
                _ => None,
            })
            .collect();
        assert_eq!(stamps, (0..=10).collect::<Vec<u32>>());
        assert_eq!(Phase::Metrics.timestamp(1), 10);
        // The forward projection's stamp follows the forward pass at once.
        let i = ops
            .iter()
            .position(|op| *op == Op::Timestamp(Phase::Forward.timestamp(0)))
            .unwrap();
        assert!(matches!(
            ops[i - 1],
            Op::Dispatch {
                pass: Pass::Forward,
                ..
            }
        ));
        assert!(!mlem_ops(2, &dispatches(), false, false)
            .iter()
            .any(|op| matches!(op, Op::Timestamp(_))));
    }

    #[test]
    fn one_subset_is_mlem_and_more_bring_each_subsets_sensitivity() {
        let d = Dispatches {
            angles: 6,
            angles_per_gather: 6,
            subsets: std::iter::once(0..6).collect(),
            ..dispatches()
        };
        // MLEM: every pass covers every angle, nothing is copied, points
        // no ray sees are held at 0.
        for op in mlem_ops(2, &d, false, false) {
            match op {
                Op::Dispatch { constants, .. } => {
                    assert_eq!((constants.angle_begin, constants.angle_end), (0, 6));
                    assert_eq!(constants.keep_unseen, 0);
                }
                Op::Copy { .. } => panic!("MLEM copies nothing"),
                _ => {}
            }
        }
        let d = d.with_subsets(vec![0..3, 3..6], SubsetSensitivity::Stored);
        let ops = osem_ops(1, 2, &d, false, false);
        // Sub-iterations 1 and 2 visit subsets 1 and 0.
        let forwards: Vec<(u32, u32, [u32; 3])> = ops
            .iter()
            .filter_map(|op| match op {
                Op::Dispatch {
                    pass: Pass::Forward,
                    constants,
                    groups,
                } => Some((constants.angle_begin, constants.angle_end, *groups)),
                _ => None,
            })
            .collect();
        assert_eq!(forwards[0].0..forwards[0].1, 3..6);
        assert_eq!(forwards[0].2[2], 3, "one layer of workgroups per angle");
        assert_eq!(forwards[1].0..forwards[1].1, 0..3);
        // The tail projects every angle.
        assert_eq!(forwards[2].0..forwards[2].1, 0..6);
        let copies = ops
            .iter()
            .filter(|op| matches!(op, Op::Copy { .. }))
            .count();
        assert_eq!(copies, 2);
        // The update waits for its subset's sensitivity to be copied in.
        let plan = plan_barriers(&ops);
        let u = position_of(&ops, Pass::Update);
        // The slice occupancy is cleared for the update to mark.
        assert_eq!(ops[u - 1], Op::Clear(Resource::SliceOccupancy));
        assert!(matches!(
            ops[u - 2],
            Op::Copy {
                dst: Resource::Sensitivity,
                ..
            }
        ));
        let b = plan[u].expect("the update reads what the copy wrote");
        assert!(b.src_stage.contains(vk::PipelineStageFlags::TRANSFER));
        // The stack is filled subset by subset, each copy after its gather.
        let fill = d.subset_sensitivity_ops();
        assert_eq!(
            fill.iter()
                .filter(|op| matches!(op, Op::Copy { .. }))
                .count(),
            2
        );
        assert!(plan_barriers(&fill).iter().skip(1).any(Option::is_some));
    }

    #[test]
    fn the_zero_ray_skip_takes_each_slots_projection_total_from_the_update_before() {
        let d = Dispatches {
            skip_zero_rays: true,
            ..dispatches()
        };
        let ops = mlem_ops(3, &d, false, false);
        let dispatched = |pass: Pass| -> Vec<PassConstants> {
            ops.iter()
                .filter_map(|op| match op {
                    Op::Dispatch {
                        pass: p, constants, ..
                    } if *p == pass => Some(*constants),
                    _ => None,
                })
                .collect()
        };
        // Only the first slot of the submit has its total computed whole.
        let totals = dispatched(Pass::ProjectionTotal);
        assert_eq!(totals.len(), 1);
        assert_eq!(totals[0].slot, 0);
        // Every update stores the total of what it leaves (for slot + 1),
        // every forward and correction skips, the tail's too.
        assert!(dispatched(Pass::Update)
            .iter()
            .all(|c| c.skip_zero_rays == 1));
        for pass in [Pass::Forward, Pass::Correction] {
            let c = dispatched(pass);
            assert_eq!(c.len(), 4);
            assert!(c.iter().all(|c| c.skip_zero_rays == 1), "{pass:?}");
        }
        // The totals are cleared before anything stores one.
        let clear = ops
            .iter()
            .position(|op| *op == Op::Clear(Resource::ProjectionTotals))
            .unwrap();
        assert!(clear < position_of(&ops, Pass::ProjectionTotal));
        // With subsets: no totals, updates store none, the tail projects
        // every ray.
        let d = Dispatches {
            angles: 4,
            angles_per_gather: 4,
            ..d
        }
        .with_subsets(vec![0..2, 2..4], SubsetSensitivity::Stored);
        let ops = osem_ops(0, 2, &d, false, false);
        assert!(!ops.iter().any(|op| matches!(
            op,
            Op::Dispatch {
                pass: Pass::ProjectionTotal,
                ..
            }
        )));
        let flags: Vec<(Pass, u32)> = ops
            .iter()
            .filter_map(|op| match op {
                Op::Dispatch {
                    pass, constants, ..
                } => Some((*pass, constants.skip_zero_rays)),
                _ => None,
            })
            .collect();
        let tail_correction = flags.iter().rev().find(|(p, _)| *p == Pass::Correction);
        assert_eq!(tail_correction, Some(&(Pass::Correction, 0)));
        assert!(flags
            .iter()
            .filter(|(p, _)| *p == Pass::Update)
            .all(|(_, f)| *f == 0));
    }

    #[test]
    fn write_after_read_is_ordered() {
        let d = dispatches();
        // Forward reads the volume; update then writes it.
        let ops = [d.op(Pass::Forward, 0), d.op(Pass::Update, 0)];
        let plan = plan_barriers(&ops);
        assert_eq!(plan[0], None);
        let b = plan[1].expect("WAR needs a barrier");
        assert_eq!(b.src_stage, vk::PipelineStageFlags::COMPUTE_SHADER);
    }

    #[test]
    fn independent_passes_share_no_barrier() {
        let d = dispatches();
        let ops = [d.op(Pass::Forward, 0), d.op(Pass::Sensitivity, 0)];
        assert_eq!(plan_barriers(&ops), vec![None, None]);
    }

    #[test]
    fn clear_then_atomic_counters() {
        let d = dispatches();
        let ops = [Op::Clear(Resource::Counters), d.op(Pass::Update, 0)];
        let b = plan_barriers(&ops)[1].expect("counters were cleared");
        assert_eq!(b.src_stage, vk::PipelineStageFlags::TRANSFER);
        assert_eq!(b.src_access, vk::AccessFlags::TRANSFER_WRITE);
        assert!(b.dst_stage.contains(vk::PipelineStageFlags::COMPUTE_SHADER));
    }
}
