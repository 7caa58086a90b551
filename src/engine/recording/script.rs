//! The pair's script: which passes, in which order, make a forward
//! projection, a back-projection, a sensitivity, and MLEM and OSEM
//! iterations. A new pass takes its place here with one line.

use super::barriers::Op;
use super::dispatches::{Angles, Dispatches, GatherForm, PrefilterDispatch, SubsetSensitivity};
use super::pass::{ChebyshevStep, DetectorStep, Pass, PrefilterTarget};
use super::Resource;

impl Dispatches {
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
            GatherForm::SliceBinned { angles_per_gather } => (
                Some(pick(Pass::BinRows, Pass::BinOnes)),
                pick(Pass::GatherBinned, Pass::GatherBinnedSensitivity),
                angles_per_gather,
            ),
            GatherForm::BccColumns { angles_per_gather } => (
                None,
                pick(Pass::GatherColumns, Pass::GatherColumnsSensitivity),
                angles_per_gather,
            ),
        }
    }

    /// The back-projection (or the sensitivity) over the angle ranges
    /// `ranges` writing slot `slot`: per range the binning pass, then the
    /// gather as dispatches of at most its angles per dispatch each (a
    /// dispatch after the first adds to the earlier); with `skip_zero`
    /// not at the points whose estimate is 0. A sensitivity's range that
    /// starts at `firsts` holds `pairs` opposite pairs' firsts, each
    /// counted for its partner too.
    fn gather_ops(
        &self,
        sensitivity: bool,
        skip_zero: bool,
        slot: u32,
        ranges: &[Angles],
        (firsts, pairs): (u32, u32),
    ) -> Vec<Op> {
        let (bin, pass, step) = self.gather_passes(sensitivity);
        let step = step.max(1);
        let mut ops: Vec<Op> = Vec::new();
        let mut first = true;
        for angles in ranges.iter().filter(|r| !r.is_empty()) {
            let paired = sensitivity && pairs > 0 && angles.start == firsts;
            ops.extend(bin.map(|b| self.op_for(b, slot, angles)));
            for begin in angles.clone().step_by(step as usize) {
                ops.push(self.op_with(pass, slot, |c| {
                    c.angle_begin = begin;
                    c.angle_end = (begin + step).min(angles.end);
                    c.accumulate = u32::from(!first);
                    c.skip_zero = u32::from(skip_zero && !sensitivity);
                    c.partner_offset = if paired { pairs } else { 0 };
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
        let mut ops = self.psf_ops(PrefilterTarget::Coefficients);
        ops.extend(self.prefilter_ops(PrefilterTarget::Coefficients));
        let pass = match self.forward_columns {
            true => Pass::ForwardColumns,
            false => Pass::Forward,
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
        ops.extend(self.detector_forward_ops(slot, angles));
        ops
    }

    /// The collimator response's forward chain over the angles `angles`:
    /// the plane projections blurred and summed into the model
    /// (glsl/detector_response.comp); none without one.
    fn detector_forward_ops(&self, slot: u32, angles: &Angles) -> Vec<Op> {
        let planes = self.collimator_planes;
        if planes == 0 {
            return Vec::new();
        }
        let step = |s: DetectorStep, b: u32| self.op_for_step(Pass::Detector(s), slot, angles, b);
        let mut ops = vec![step(DetectorStep::Start, planes - 1)];
        for b in (1..planes).rev() {
            ops.push(step(DetectorStep::ForwardU, b));
            ops.push(step(DetectorStep::ForwardV, b));
        }
        ops.push(step(DetectorStep::ForwardU, 0));
        ops.push(step(DetectorStep::ForwardLast, 0));
        ops
    }

    /// The collimator response's back chain over the angles `angles`: the
    /// ratios (or ones) blurred into every plane for the gather; none
    /// without one.
    fn detector_back_ops(&self, slot: u32, angles: &Angles, ones: bool) -> Vec<Op> {
        let planes = self.collimator_planes;
        if planes == 0 {
            return Vec::new();
        }
        let step = |s: DetectorStep, b: u32| self.op_for_step(Pass::Detector(s), slot, angles, b);
        let first = match ones {
            true => DetectorStep::BackUOnes,
            false => DetectorStep::BackURatio,
        };
        let mut ops = vec![step(first, 0), step(DetectorStep::BackV, 0)];
        for b in 1..planes {
            ops.push(step(DetectorStep::BackU, b));
            ops.push(step(DetectorStep::BackV, b));
        }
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
            constants.ray_factors = u32::from(self.ray_factors);
            constants.background = u32::from(self.background);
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
        ops.extend(self.detector_back_ops(slot, angles, false));
        let ranges = self.computed_ranges(angles);
        ops.extend(self.gather_ops(false, skip, slot, &ranges, (0, 0)));
        if self.prefilter_back {
            ops.extend(self.prefilter_ops(PrefilterTarget::Backprojection));
        }
        ops.extend(self.psf_ops(PrefilterTarget::Backprojection));
        ops
    }

    /// The sensitivity `s = A^T 1`, or `A^T n` with ray factors (then the
    /// prefilter, if any).
    pub fn sensitivity_ops(&self) -> Vec<Op> {
        self.sensitivity_ops_for(&self.all_angles())
    }

    /// The sensitivity of the angles `angles`, `s_q = A_q^T 1`; with ray
    /// factors `A_q^T n`, the back-projection's gather of the factors put
    /// in the ratios' place (which no later pass of a sub-iteration reads
    /// before the next correction writes them).
    pub fn sensitivity_ops_for(&self, angles: &Angles) -> Vec<Op> {
        // With opposite pairs, as the iterations' gather: the pairs' firsts
        // stand for their partners, whose rows are theirs mirrored (the
        // ones count twice, the factors are folded). With the collimator
        // response (no pairs) the ones or factors are blurred per plane
        // and gathered as ratios.
        let ranges = self.computed_ranges(angles);
        let mut ops = if self.ray_factors || self.collimator_planes > 0 {
            let mut ops = Vec::new();
            if self.ray_factors {
                ops.push(Op::Copy {
                    src: Resource::RayFactors,
                    src_z: angles.start,
                    dst: Resource::Ratio,
                    dst_z: angles.start,
                    depth: angles.end - angles.start,
                });
                ops.extend(self.pair_op(Pass::FoldRatios, 0, angles));
            }
            ops.extend(self.detector_back_ops(0, angles, !self.ray_factors));
            ops.extend(self.gather_ops(false, false, 0, &ranges, (0, 0)));
            ops.push(Op::Copy {
                src: Resource::Backprojection,
                src_z: 0,
                dst: Resource::Sensitivity,
                dst_z: 0,
                depth: self.nz,
            });
            ops
        } else {
            let pairs = (angles.start, self.pairs_of(angles));
            self.gather_ops(true, false, 0, &ranges, pairs)
        };
        if self.prefilter_back {
            ops.extend(self.prefilter_ops(PrefilterTarget::Sensitivity));
        }
        ops.extend(self.psf_ops(PrefilterTarget::Sensitivity));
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

    /// The transmission table of the attenuation map (every angle, in
    /// dispatches of at most `angles_per_transmission` angles); none
    /// without attenuation.
    /// The prior's gradient at the estimate; none without a prior.
    pub fn prior_ops(&self, slot: u32) -> Vec<Op> {
        if !self.prior {
            return Vec::new();
        }
        vec![self.op(Pass::PriorGradient, slot)]
    }

    /// The prior's value at the estimate, into `slot`'s partial sums; none
    /// without a prior.
    pub fn prior_value_ops(&self, slot: u32) -> Vec<Op> {
        if !self.prior {
            return Vec::new();
        }
        vec![self.op(Pass::PriorValue, slot)]
    }

    /// Whether slot `slot` of a submit of `n` sub-iterations (with `tail`)
    /// takes the prior's value ([`osem_ops`]): where the objective is
    /// logged, each sub-iteration's for MLEM and the tail's.
    pub fn prior_value_at(&self, slot: u32, n: u32, tail: bool) -> bool {
        self.prior && ((self.subsets.len() == 1 && slot < n) || (tail && slot == n))
    }

    pub fn transmission_ops(&self) -> Vec<Op> {
        if !self.attenuation {
            return Vec::new();
        }
        let step = self.angles_per_transmission.max(1);
        (0..self.angles)
            .step_by(step as usize)
            .map(|begin| {
                self.op_for(
                    Pass::Transmission,
                    0,
                    &(begin..(begin + step).min(self.angles)),
                )
            })
            .collect()
    }

    /// The image-space PSF of `target` (the coefficients' image from the
    /// volume, or a gather in place); none without one.
    fn psf_ops(&self, target: PrefilterTarget) -> Vec<Op> {
        (0..self.psf_steps)
            .map(|step| self.op(Pass::Psf(target, step), 0))
            .collect()
    }

    fn prefilter_ops(&self, target: PrefilterTarget) -> Vec<Op> {
        match self.prefilter {
            Some(PrefilterDispatch::Lines) => (0..3)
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

/// What a recording of sub-iterations holds beside them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Recorded {
    /// Timestamp 0 before the first sub-iteration and one after each phase.
    pub timestamps: bool,
    /// The figures of merit of each sub-iteration's result.
    pub metrics: bool,
    /// The tail: a projection and correction of every angle, for the
    /// log-likelihood of the last result.
    pub tail: bool,
}

impl Recorded {
    /// A host's recording: the tail, no timestamps, no figures.
    pub const HOST: Recorded = Recorded {
        timestamps: false,
        metrics: false,
        tail: true,
    };
}

/// The operations of `iterations` MLEM iterations, followed by one forward
/// projection and correction that give the log-likelihood of the final
/// estimate: [`osem_ops`] with one subset.
pub fn mlem_ops(iterations: u32, d: &Dispatches, timestamps: bool, metrics: bool) -> Vec<Op> {
    let recorded = Recorded {
        timestamps,
        metrics,
        tail: true,
    };
    osem_ops(0, iterations, d, recorded)
}

/// The operations of `n` sub-iterations, the first being sub-iteration
/// `first` of the run (it visits subset `first mod S`), followed, with
/// `recorded.tail`, by one forward projection and correction of every
/// angle that give the log-likelihood of the final estimate. A sub-iteration projects,
/// corrects and gathers its subset's angles, brings its subset's
/// sensitivity into place (for S > 1), and updates; with one subset that is
/// an MLEM iteration. Statistics slot `n` holds the correction of the
/// estimate sub-iteration `n` starts from (the tail's in the last slot),
/// the update of sub-iteration `n` and, with `metrics`, the figures of
/// merit of its result. With `timestamps`, timestamp 0 precedes the first
/// sub-iteration and [`Phase::timestamp`] follows each phase of each.
pub fn osem_ops(first: u32, n: u32, d: &Dispatches, recorded: Recorded) -> Vec<Op> {
    let Recorded {
        timestamps,
        metrics,
        tail,
    } = recorded;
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
        // A recomputed sensitivity first: with factors or the collimator
        // response it is gathered through the ratios, the plane
        // projections and the back-projection, which the sub-iteration
        // then fills with its own.
        if d.subset_sensitivity == SubsetSensitivity::Recomputed {
            ops.extend(d.sensitivity_ops_for(angles));
        }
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
            SubsetSensitivity::Recomputed => {}
        }
        stamp(&mut ops, Phase::Gather, i);
        // The slices' rectangles of non-zero points, remade once per full
        // iteration (at its first subset): a point at 0 stays 0, so the
        // last rectangles still bound the support, and the forward pass's
        // clip to them stays exact. Remaking them costs the update more
        // than its arithmetic on lavapipe (docs/choices.md).
        // MAP: the prior's gradient at the estimate this sub-iteration
        // started from and, where the objective is logged, its value.
        ops.extend(d.prior_ops(i));
        if d.prior_value_at(i, n, tail) {
            ops.extend(d.prior_value_ops(i));
        }
        let track_occupancy = (first + i) % s == 0;
        if track_occupancy {
            ops.push(Op::Clear(Resource::SliceOccupancy));
        }
        ops.push(d.op_with(Pass::Update, i, |c| {
            c.track_occupancy = u32::from(track_occupancy);
            c.keep_unseen = u32::from(d.subset_sensitivity != SubsetSensitivity::Whole);
            // The projection total of the estimate it leaves, for the
            // correction of the next slot (the pipeline is specialised for
            // it: EngineConstants::update_projection_total).
            c.skip_zero_rays = u32::from(d.update_projection_total());
            // BSREM's step of this full iteration.
            c.relaxation = d.relaxation.map_or(0.0, |r| r.at((first + i) / s) as f32);
        }));
        stamp(&mut ops, Phase::Update, i);
        if metrics {
            ops.push(d.op(Pass::Metrics, i));
        }
        stamp(&mut ops, Phase::Metrics, i);
    }
    if tail {
        // With subsets the sensitivity now held is one subset's, not the
        // whole acquisition's that the projection total needs.
        let skip = d.skip_zero_rays && d.subset_sensitivity == SubsetSensitivity::Whole;
        ops.extend(d.forward_ops_skipping(n, &d.all_angles(), skip));
        ops.extend(d.correction_ops(n, &d.all_angles(), skip, n == 0));
        ops.extend(d.prior_value_ops(n));
    }
    ops
}
