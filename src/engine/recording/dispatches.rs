//! The sizes and forms of one problem's dispatches, and the operation that
//! dispatches a pass: its threads, from the pass table's rule, divided by
//! the pass's reflected workgroup.

use super::barriers::Op;
use super::pass::{Pass, PassConstants, Threads};
use crate::engine::limits;
use crate::engine::table::{ROW_BLOCK, SLICE_BLOCK};
use crate::model::geometry::Sampling;
use crate::model::kernel::{BackProjector, Prefilter};

/// Upper bound on correction workgroups (each strides over the data) on a
/// GPU; [`Dispatches::correction_groups_most`] is the device's.
pub const MAX_CORRECTION_GROUPS: u32 = 1024;

/// How a kernel's interpolation prefilter is dispatched.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PrefilterDispatch {
    /// Separable: one invocation per lattice line along each axis
    /// ([`Pass::Prefilter`]).
    Lines,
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
    SliceBinned { angles_per_gather: u32 },
    /// BCC nearest neighbour: one invocation per storage column and block
    /// of `SLICE_BLOCK` slices ([`Pass::GatherColumns`],
    /// [`Pass::GatherColumnsSensitivity`]).
    BccColumns { angles_per_gather: u32 },
}

/// The sizes, forms and options of the passes for one problem.
#[derive(Clone, Debug, PartialEq)]
pub struct Dispatches {
    /// Detector columns, rows and angles.
    pub rays: [u32; 3],
    /// The lattice's storage dimensions.
    pub points: [u32; 3],
    /// The forward projection in column form (CC nearest neighbour,
    /// [`Pass::ForwardColumns`]) is chosen.
    pub forward_columns: bool,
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
    /// The correction reads per-ray factors n, and the sensitivity is
    /// their gather `A^T n` (DESIGN section 12).
    pub ray_factors: bool,
    /// The correction reads an additive background b.
    pub background: bool,
    /// The forward projections and gathers weigh every point by its
    /// transmission in each view (attenuation, DESIGN section 12).
    pub attenuation: bool,
    /// MAP reconstruction: the prior's gradient pass runs
    /// ([`crate::model::prior`]).
    pub prior: bool,
    /// BSREM: the update's relaxation, per full iteration.
    pub relaxation: Option<crate::model::prior::Relaxation>,
    /// Angles per dispatch of the transmission pass (its march is up to
    /// a ray's samples long per angle).
    pub angles_per_transmission: u32,
    /// Steps of the image-space PSF ([`Pass::Psf`]: 3 on CC, 6 on BCC)
    /// before each forward projection and after each gather; 0 without
    /// one.
    pub psf_steps: u8,
    /// Depth planes of the collimator response ([`Pass::Detector`] after
    /// each forward projection and before each gather); 0 without one.
    pub collimator_planes: u32,
    /// At most this many correction workgroups ([`limits::correction_groups`]
    /// of the device).
    pub correction_groups_most: u32,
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
    /// The dispatches of a problem, with the gather split so that one
    /// invocation stays within `budget` loop iterations
    /// ([`limits::loop_budget`] of the device).
    ///
    /// `column_gather` chooses a gather by lattice column
    /// ([`GatherForm::SliceBinned`] on CC, [`GatherForm::BccColumns`] on
    /// BCC) where it applies: where `passes` (the pair's, from the pass
    /// table) have it, within the loop budget.
    /// `columns` chooses the column-form forward projection
    /// ([`Pass::ForwardColumns`]) where it applies, the same way.
    pub fn new(
        sampling: &Sampling,
        back: BackProjector,
        passes: &[Pass],
        column_gather: bool,
        columns: bool,
        budget: u64,
    ) -> Dispatches {
        let c = &sampling.constants;
        // The column forms rest on rows at one height and the circular
        // orbit's footprints: a per-view geometry takes the per-ray and
        // per-point passes.
        let circular = sampling.views.is_none();
        let has = |pass: Pass| circular && passes.contains(&pass);
        Dispatches {
            rays: [c.nu, c.nv, c.n_angles],
            points: [c.nx, c.ny, c.nz],
            forward_columns: columns
                && has(Pass::ForwardColumns)
                && limits::column_forward_fits(sampling, budget),
            prefilter: sampling.kernel.prefilter().map(|p| match p {
                Prefilter::CubicSpline => PrefilterDispatch::Lines,
                Prefilter::QuinticBox => PrefilterDispatch::Chebyshev {
                    steps: crate::model::kernel::QUINTIC_PREFILTER_STEPS,
                },
            }),
            prefilter_back: sampling.kernel.prefiltered() && back == BackProjector::Matched,
            angles: c.n_angles,
            angles_per_gather: limits::angles_per_gather(sampling, back, budget),
            gather: if column_gather
                && has(Pass::GatherBinned)
                && limits::slice_binned_fits(sampling, budget)
            {
                GatherForm::SliceBinned {
                    angles_per_gather: limits::binned_angles_per_gather(sampling, budget),
                }
            } else if column_gather
                && has(Pass::GatherColumns)
                && limits::bcc_columns_fit(sampling, budget)
            {
                GatherForm::BccColumns {
                    angles_per_gather: limits::bcc_columns_angles_per_gather(sampling, budget),
                }
            } else {
                GatherForm::PerPoint
            },
            n_data: sampling.geometry.len() as u32,
            // One subset of every angle: MLEM.
            subsets: std::iter::once(0..c.n_angles).collect(),
            subset_sensitivity: SubsetSensitivity::Whole,
            nz: c.nz,
            skip_zero_points: false,
            clip_rays: false,
            skip_zero_rays: false,
            pairs: vec![0],
            ray_factors: false,
            background: false,
            attenuation: false,
            prior: false,
            relaxation: None,
            angles_per_transmission: limits::angles_per_transmission(sampling, budget),
            psf_steps: 0,
            collimator_planes: 0,
            correction_groups_most: MAX_CORRECTION_GROUPS,
        }
    }

    /// Whether the problem can dispatch `pass` at all: the PSF's steps and
    /// the transmission only where it has them (every other pass of its
    /// pair may run).
    pub fn dispatches(&self, pass: Pass) -> bool {
        match pass {
            Pass::Psf(_, step) => step < self.psf_steps,
            Pass::Transmission => self.attenuation,
            Pass::PriorGradient | Pass::PriorValue => self.prior,
            Pass::Detector(_) => self.collimator_planes > 0,
            _ => true,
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

    /// The invocations of `pass` over `angles` angles (those of the passes
    /// with one layer per angle), by the pass table's rule.
    pub fn threads(&self, pass: Pass, angles: u32) -> [u32; 3] {
        let [nu, nv, _] = self.rays;
        let [nx, ny, nz] = self.points;
        match pass.threads() {
            Threads::Rays => [nu, nv, angles],
            Threads::RayRowBlocks => [nu, nv.div_ceil(ROW_BLOCK), angles],
            Threads::SliceBins => [nu, nz, angles],
            Threads::Points => [nx, ny, nz],
            Threads::PointColumnBlocks => [nx, ny, nz.div_ceil(SLICE_BLOCK)],
            Threads::PointColumns => [nx, ny, 1],
            Threads::DataStriding => {
                let most = self.correction_groups_most * pass.workgroup()[0];
                [self.n_data.clamp(1, most), 1, 1]
            }
            Threads::Lines => match pass {
                Pass::Prefilter(_, axis) => [[ny, nz, 1], [nx, nz, 1], [nx, ny, 1]][axis as usize],
                other => panic!("{other:?} is not a pass over lattice lines"),
            },
        }
    }

    /// The workgroups of `pass` over `angles` angles.
    pub fn groups(&self, pass: Pass, angles: u32) -> [u32; 3] {
        let threads = self.threads(pass, angles);
        let shape = pass.workgroup();
        [0, 1, 2].map(|i| threads[i].div_ceil(shape[i]))
    }

    /// The correction's workgroups (one log-likelihood partial each).
    pub fn correction_groups(&self) -> u32 {
        self.groups(Pass::Correction, self.angles)[0]
    }

    /// The metrics pass's workgroups (one partial each).
    pub fn metrics_groups(&self) -> u32 {
        let [x, y, _] = self.groups(Pass::Metrics, self.angles);
        x * y
    }

    /// The workgroups of the passes with one invocation per lattice point.
    pub fn point_groups(&self) -> u32 {
        self.groups(Pass::Update, self.angles).iter().product()
    }

    /// Whether the updates sum the projection total of the estimate they
    /// leave, for the next correction: MLEM with the zero-ray skip (with
    /// subsets an update keeps unseen points and the next correction sees
    /// one subset, so none does).
    pub fn update_projection_total(&self) -> bool {
        self.skip_zero_rays && self.subset_sensitivity == SubsetSensitivity::Whole
    }

    /// The dispatch of `pass` over every angle, writing statistics slot
    /// `slot`.
    pub fn op(&self, pass: Pass, slot: u32) -> Op {
        self.op_with(pass, slot, |_| {})
    }

    /// As [`Dispatches::op`], with its push constants adjusted by `adjust`
    /// (a gather's angle range, a Chebyshev step's index).
    pub(super) fn op_with(
        &self,
        pass: Pass,
        slot: u32,
        adjust: impl FnOnce(&mut PassConstants),
    ) -> Op {
        self.dispatch(pass, slot, &self.all_angles(), adjust)
    }

    /// Every angle: what MLEM's passes cover.
    pub fn all_angles(&self) -> Angles {
        0..self.angles
    }

    /// The dispatch of `pass` over the angles `angles` only: the passes
    /// with one layer per angle get one per angle of the range, the
    /// correction the range's data; their push constants carry it.
    pub(super) fn op_for(&self, pass: Pass, slot: u32, angles: &Angles) -> Op {
        self.op_for_step(pass, slot, angles, 0)
    }

    /// As [`Dispatches::op_for`], with the push constant `step` (a detector
    /// chain's plane).
    pub(super) fn op_for_step(&self, pass: Pass, slot: u32, angles: &Angles, step: u32) -> Op {
        self.dispatch(pass, slot, angles, |c| {
            c.angle_begin = angles.start;
            c.angle_end = angles.end;
            c.step = step;
        })
    }

    fn dispatch(
        &self,
        pass: Pass,
        slot: u32,
        angles: &Angles,
        adjust: impl FnOnce(&mut PassConstants),
    ) -> Op {
        let partials_per_slot = match pass {
            Pass::Metrics => self.metrics_groups(),
            _ => self.correction_groups(),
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
            relaxation: 0.0,
            accumulate: 0,
            keep_unseen: 0,
            skip_zero: 0,
            skip_zero_rays: 0,
            partner_offset: 0,
            ray_factors: 0,
            background: 0,
            // An update marks the rectangles unless the recording says not.
            track_occupancy: 1,
        };
        adjust(&mut constants);
        Op::Dispatch {
            pass,
            groups: self.groups(pass, angles.end - angles.start),
            constants,
        }
    }
}
