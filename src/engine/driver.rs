//! The MLEM driver: forward, correct, back-project, update, as the recording
//! lists them ([`mlem_ops`]), many iterations per submit, with the
//! statistics and figures of merit read back after each submit.

use super::recording::{osem_ops, Op, Phase, Recorded};
use super::table::COUNTERS_PER_SLOT;
use super::{Engine, Resource};
use crate::mlem::figures::figures_from_sums;
use crate::mlem::ExactSum;
use crate::mlem::{
    data_scale, CorrectionPolicy, Figures, IterationRecord, PhaseSeconds, SafetyCounts,
};
use anyhow::{bail, ensure, Result};
use std::time::Instant;

/// MLEM run settings.
#[derive(Clone, Copy, Debug)]
pub struct MlemSettings {
    pub iterations: u32,
    /// Value of the positive start estimate.
    pub initial: f32,
    /// Iterations recorded into one command buffer and submitted together.
    pub iterations_per_submit: u32,
    pub policy: CorrectionPolicy,
    /// With subsets, when the log-likelihood of the whole data is
    /// computed: each costs a projection of every angle. MLEM has every
    /// iteration's at no cost (the next iteration's projection is it).
    pub log_likelihood: LikelihoodSchedule,
    /// The stopping rules; `iterations` stays the maximum.
    pub stop: StopRule,
}

/// When a run stops before its maximum of iterations: the first rule that
/// fires, checked at the end of every full iteration.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StopRule {
    /// Stop once the objective (the log-likelihood, minus beta R with a
    /// prior) changes by less than this, relative to its value, per full
    /// iteration between two submits. Every submit then ends with a
    /// projection of every angle at a full iteration's end.
    pub objective: Option<f64>,
    /// Stop once the estimate changes by less than this in one full
    /// iteration: `||l_k - l_(k-1)|| / ||l_k||` (L2 over the stored
    /// points). Every full iteration then ends a submit, and the estimate
    /// is read back after it.
    pub estimate: Option<f64>,
}

impl StopRule {
    /// `--stop-when`: comma-separated `objective:TOL` and `change:TOL`
    /// (either firing stops the run); `None` is no rule.
    pub fn parse(text: Option<&str>) -> Result<StopRule> {
        let mut rule = StopRule::default();
        let Some(text) = text else { return Ok(rule) };
        for part in text.split(',') {
            let (what, tol) = part.split_once(':').ok_or_else(|| {
                anyhow::anyhow!(
                    "--stop-when {text:?}: expected objective:TOL or change:TOL (e.g. \
                     objective:1e-6,change:1e-3)"
                )
            })?;
            let tol: f64 = tol
                .parse()
                .ok()
                .filter(|t: &f64| t.is_finite() && *t > 0.0)
                .ok_or_else(|| {
                    anyhow::anyhow!("--stop-when {text:?}: TOL {tol:?} must be a positive number")
                })?;
            let slot = match what {
                "objective" => &mut rule.objective,
                "change" => &mut rule.estimate,
                other => anyhow::bail!(
                    "--stop-when {text:?}: {other:?} is not a rule; the rules are objective:TOL \
                     and change:TOL"
                ),
            };
            ensure!(
                slot.is_none(),
                "--stop-when {text:?}: {what} is given twice"
            );
            *slot = Some(tol);
        }
        Ok(rule)
    }

    /// Whether any rule is set.
    pub fn any(&self) -> bool {
        self.objective.is_some() || self.estimate.is_some()
    }
}

/// When an OSEM run computes the log-likelihood of its estimate over every
/// ray ([`MlemSettings::log_likelihood`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LikelihoodSchedule {
    /// Only the final estimate's: one projection of every angle per run.
    #[default]
    Final,
    /// After every full iteration: one projection of every angle per
    /// iteration, about half an iteration's work more.
    EachIteration,
}

impl LikelihoodSchedule {
    /// The schedule a name gives (`final`, `each`), or an error naming
    /// `what` (the option or keyword) and the names it takes.
    pub fn from_name(name: &str, what: &str) -> Result<Self> {
        match name {
            "final" => Ok(LikelihoodSchedule::Final),
            "each" => Ok(LikelihoodSchedule::EachIteration),
            other => bail!("{what} {other:?}: expected \"final\" or \"each\""),
        }
    }
}

impl Default for MlemSettings {
    fn default() -> Self {
        MlemSettings {
            iterations: 10,
            initial: 1.0,
            iterations_per_submit: 8,
            policy: CorrectionPolicy::default(),
            log_likelihood: LikelihoodSchedule::default(),
            stop: StopRule::default(),
        }
    }
}

/// What a reconstruction returns.
pub struct MlemResult {
    pub volume: Vec<f32>,
    /// Log-likelihood of the start estimate.
    pub initial_log_likelihood: f64,
    pub records: Vec<IterationRecord>,
    /// Where the host's wall time went.
    pub wall: ReconstructionWall,
    /// Why the run stopped before its iterations were done (a stopping
    /// rule), or `None` when it ran them all.
    pub stopped: Option<String>,
}

/// The wall time of [`Engine::reconstruct`] by stage (host clock, seconds).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReconstructionWall {
    /// Checks and uploads of the data and the start, and the sensitivities
    /// not yet computed.
    pub prepare: f64,
    /// The submits of the iterations (their recording, the device's work
    /// and the statistics' read-back).
    pub iterations: f64,
    /// The estimate's download.
    pub read_back: f64,
}

impl ReconstructionWall {
    /// From a reconstruction's clock and the seconds on it at which it
    /// had prepared and iterated (read back: until now).
    pub(super) fn of(clock: Instant, prepared: f64, iterated: f64) -> Self {
        ReconstructionWall {
            prepare: prepared,
            iterations: iterated - prepared,
            read_back: clock.elapsed().as_secs_f64() - iterated,
        }
    }
}

/// Refuses a start volume MLEM cannot start from: of another size than
/// `lattice`, with a negative or non-finite value, or zero everywhere;
/// returns its largest value.
pub fn check_start(lattice: &crate::model::lattice::Lattice, start: &[f32]) -> Result<f32> {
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
    Ok(largest)
}

/// The rays with factor 0 (not measured), and how many of them hold
/// counts (which are left out); none without factors.
pub fn unmeasured_rays(factors: Option<&[f32]>, measured: &[f32]) -> (u64, u64) {
    let Some(n) = factors else {
        return (0, 0);
    };
    let gaps = n.iter().filter(|&&v| v == 0.0).count() as u64;
    let counted = n
        .iter()
        .zip(measured)
        .filter(|(&n, &y)| n == 0.0 && y > 0.0)
        .count() as u64;
    (gaps, counted)
}

/// The count-matched start `sum(y - b) / sum(n p)` over the measured rays
/// (n > 0) from the projection `p = A 1`.
pub(super) fn count_matched(
    projected: &[f32],
    measured: &[f32],
    factors: Option<&[f32]>,
    background: Option<&[f32]>,
) -> Result<f32> {
    let (model, counts) = count_matched_shares(projected, measured, factors, background);
    count_matched_of(&model, &counts)
}

/// The exact sums `sum(n p)` and `sum(y - b)` (over the measured rays) of
/// the count-matched start, of the whole data or of a share of it (the
/// shares of a split problem add to the whole's).
pub fn count_matched_shares(
    projected: &[f32],
    measured: &[f32],
    factors: Option<&[f32]>,
    background: Option<&[f32]>,
) -> (ExactSum, ExactSum) {
    let n = |i: usize| factors.map_or(1.0, |n| f64::from(n[i]));
    let b = |i: usize| background.map_or(0.0, |b| f64::from(b[i]));
    let model: ExactSum = projected
        .iter()
        .enumerate()
        .map(|(i, &v)| n(i) * f64::from(v))
        .collect();
    let counts: ExactSum = measured
        .iter()
        .enumerate()
        .filter(|&(i, _)| n(i) > 0.0)
        .map(|(i, &v)| f64::from(v) - b(i))
        .collect();
    (model, counts)
}

/// The count-matched start from its sums ([`count_matched_shares`]).
pub fn count_matched_of(model: &ExactSum, counts: &ExactSum) -> Result<f32> {
    let (model, counts) = (model.value(), counts.value());
    ensure!(
        model > 0.0,
        "no ray meets the lattice: the geometry sees nothing to reconstruct"
    );
    ensure!(
        counts > 0.0,
        "the measured projections are all zero (or no more than the background): no \
         count-matched start exists"
    );
    Ok((counts / model) as f32)
}

/// Checks that a start whose largest value is `largest` stays in f32's
/// safe range once divided by the data's power-of-two `scale`.
pub(super) fn check_start_scale(largest: f32, scale: f32) -> Result<()> {
    let ratio = largest / scale;
    ensure!(
        (2f32.powi(-60)..=2f32.powi(60)).contains(&ratio),
        "the start's largest value {largest} is {ratio:.1e} times the mean of the data \
         ({scale:.3e}), beyond the range 2^-60 to 2^60 that keeps f32 safe; MLEM's iterates \
         do not depend on the start's scale, so choose one near the data's (or the \
         count-matched start, `--initial matched`)"
    );
    Ok(())
}

/// The error of a reconstruction stopped by Ctrl-C after `done` of its
/// `iterations` full iterations.
pub(super) fn interrupted(done: u32, iterations: u32) -> anyhow::Error {
    crate::error::Interrupted(format!(
        "interrupted (Ctrl-C) after iteration {done} of {iterations}; nothing was written"
    ))
    .into()
}

/// Checks a constant start.
pub(super) fn check_initial(initial: f32) -> Result<()> {
    ensure!(
        initial.is_finite() && initial > 0.0,
        "the start value must be positive and finite, got {initial}"
    );
    Ok(())
}

/// Checks ray factors for an engine `built` with them or not.
pub(super) fn check_ray_factors(built: bool, factors: &[f32], n_data: usize) -> Result<()> {
    ensure!(
        built,
        "this engine was built without ray factors (EngineOptions::ray_factors)"
    );
    check_term(factors, n_data, "ray factors")?;
    ensure!(
        factors.iter().any(|&v| v > 0.0),
        "ray factors: every factor is 0, so no ray is measured"
    );
    Ok(())
}

/// Checks a background for an engine `built` with one or not.
pub(super) fn check_background(built: bool, background: &[f32], n_data: usize) -> Result<()> {
    ensure!(
        built,
        "this engine was built without a background (EngineOptions::background)"
    );
    check_term(background, n_data, "background")
}

/// Checks an attenuation map of `points` values for an engine `built`
/// with attenuation or not.
pub(super) fn check_attenuation(built: bool, mu: &[f32], points: usize) -> Result<()> {
    ensure!(
        built,
        "this engine was built without attenuation (EngineOptions::attenuation)"
    );
    ensure!(
        mu.len() == points,
        "attenuation map: {} values, the lattice {points}",
        mu.len()
    );
    crate::io::check_non_negative("attenuation map", mu)
}

/// Checks a projection-shaped term of the data model (DESIGN section 12):
/// `n_data` finite, non-negative values.
fn check_term(values: &[f32], n_data: usize, what: &str) -> Result<()> {
    ensure!(
        values.len() == n_data,
        "{what}: {} values, the projections {n_data}",
        values.len()
    );
    crate::io::check_non_negative(what, values)
}

impl Engine {
    /// Sets the per-ray factors n of the data model ybar = n (A l) + b
    /// (projection-shaped, acquisition order; finite, non-negative, not
    /// all 0): efficiencies, decay, attenuation factors; n = 0 marks a ray
    /// that is not measured. The sensitivity becomes `A^T n` (computed
    /// again). The engine must be built with [`EngineOptions::ray_factors`](super::EngineOptions::ray_factors).
    pub fn set_ray_factors(&mut self, factors: &[f32]) -> Result<()> {
        let n_data = self.sampling.geometry.pixels_per_view() * self.sampling.geometry.angles.len();
        check_ray_factors(self.dispatches.ray_factors, factors, n_data)?;
        self.upload(Resource::RayFactors, factors)?;
        self.ray_factors = Some(factors.to_vec());
        self.forget_sensitivities();
        Ok(())
    }

    /// Sets the additive background b of the data model ybar = n (A l) +
    /// b (projection-shaped, acquisition order, in the data's units;
    /// finite, non-negative): scatter, randoms. It enters only the
    /// correction's denominator and the log-likelihood. The engine must be
    /// built with [`EngineOptions::background`](super::EngineOptions::background).
    pub fn set_background(&mut self, background: &[f32]) -> Result<()> {
        let n_data = self.sampling.geometry.pixels_per_view() * self.sampling.geometry.angles.len();
        check_background(self.dispatches.background, background, n_data)?;
        self.background = Some(background.to_vec());
        Ok(())
    }

    /// Sets the attenuation map mu on the reconstruction's lattice (storage
    /// order, inverse world length units; finite, non-negative; see
    /// [`crate::model::attenuation::resample_onto`] for a map on its own
    /// grid) and fills the transmission table from it on the device. The
    /// sensitivity is computed again. The engine must be built with
    /// [`EngineOptions::attenuation`](super::EngineOptions::attenuation).
    pub fn set_attenuation(&mut self, mu: &[f32]) -> Result<()> {
        check_attenuation(self.dispatches.attenuation, mu, self.sampling.lattice.len())?;
        self.upload(Resource::Attenuation, mu)?;
        let ops = self.dispatches.transmission_ops();
        self.run(&ops, "transmission table")?;
        self.forget_sensitivities();
        Ok(())
    }

    /// Forgets every sensitivity computed so far (the ray factors or the
    /// attenuation they were computed through changed): the next
    /// reconstruction computes them again.
    pub(super) fn forget_sensitivities(&mut self) {
        self.sensitivity_ready = false;
        self.subset_stack_ready = false;
        self.whole_sensitivity = None;
    }

    /// The transmission table: per acquisition angle (its order, not the
    /// engine's), every lattice point's transmission (storage order).
    pub fn transmission(&mut self) -> Result<Vec<f32>> {
        ensure!(
            self.dispatches.attenuation,
            "this engine was built without attenuation (EngineOptions::attenuation)"
        );
        let engine: Vec<f32> = self.download_as(Resource::Transmission)?;
        let points = self.sampling.lattice.len();
        let mut out = vec![0.0; engine.len()];
        for (position, chunk) in engine.chunks(points).enumerate() {
            let k = self.angle_order.as_ref().map_or(position, |o| o[position]);
            out[k * points..(k + 1) * points].copy_from_slice(chunk);
        }
        Ok(out)
    }

    /// The rays with factor 0 (not measured), and how many of them hold
    /// counts (which are left out).
    pub fn unmeasured_rays(&self, measured: &[f32]) -> (u64, u64) {
        unmeasured_rays(self.ray_factors.as_deref(), measured)
    }

    /// The constant start whose expected data have the data's total
    /// counts: `sum(y - b) / sum(n A 1)` over the measured rays (`sum(y) /
    /// sum(A 1)` without factors and background; one extra forward
    /// projection).
    pub fn count_matched_start(&mut self, measured: &[f32]) -> Result<f32> {
        let ones = vec![1.0f32; self.sampling.lattice.len()];
        let projected = self.forward(&ones)?;
        count_matched(
            &projected,
            measured,
            self.ray_factors.as_deref(),
            self.background.as_deref(),
        )
    }

    /// MLEM from the constant start `settings.initial`; `progress(done,
    /// total)` is called after every submit.
    pub fn reconstruct(
        &mut self,
        measured: &[f32],
        settings: &MlemSettings,
        progress: impl FnMut(u32, u32),
    ) -> Result<MlemResult> {
        check_initial(settings.initial)?;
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
        let per_submit = settings.iterations_per_submit.clamp(1, self.slots - 1);
        let clock = Instant::now();
        let scale = self.prepare(measured, start, settings, true)?;
        let prepared = clock.elapsed().as_secs_f64();
        self.data_scale = scale;
        let result = self.iterate(settings, per_submit, &mut progress);
        self.data_scale = 1.0;
        let (initial_log_likelihood, records, stopped) = result?;
        let iterated = clock.elapsed().as_secs_f64();
        let volume = self
            .download(Resource::Volume)?
            .iter()
            .map(|&v| v * scale)
            .collect();
        Ok(MlemResult {
            volume,
            initial_log_likelihood,
            records,
            wall: ReconstructionWall::of(clock, prepared, iterated),
            stopped,
        })
    }

    /// A reconstruction's set-up, for a host application that records the
    /// iterations into its own command buffers ([`Engine::iteration_ops`],
    /// [`Engine::record`]): checks and uploads the data and the start, and
    /// brings the sensitivities into place. The data are not scaled (the
    /// volume image holds the estimate in the data's units, for the host
    /// to use as it is), so the data's and the start's values must stay
    /// well inside f32 (counts from about 1e-30 to 1e30).
    pub fn prepare_reconstruction(
        &mut self,
        measured: &[f32],
        start: &[f32],
        settings: &MlemSettings,
    ) -> Result<()> {
        self.prepare(measured, start, settings, false)?;
        self.data_scale = 1.0;
        Ok(())
    }

    /// The operations of `n` sub-iterations (iterations for MLEM) from
    /// sub-iteration `first`, then a projection and correction of every
    /// angle (for the log-likelihood of the result), for
    /// [`Engine::record`] after [`Engine::prepare_reconstruction`]. At most
    /// `iterations_per_submit` of the engine's options per recording
    /// (each uses a statistics slot); [`Engine::host_records`] reads them.
    pub fn iteration_ops(&self, first: u32, n: u32) -> Result<Vec<Op>> {
        ensure!(
            (1..self.slots).contains(&n),
            "{n} iterations in one recording: the engine has room for 1 to {}              (EngineOptions::iterations_per_submit)",
            self.slots - 1
        );
        Ok(osem_ops(first, n, &self.dispatches, Recorded::HOST))
    }

    /// After the host's execution of [`Engine::iteration_ops`]`(first, n)`
    /// has completed: one record per sub-iteration (log-likelihood of each
    /// result for MLEM, of the last with subsets; the safety counts; no
    /// seconds, which the host's queue knows).
    pub fn host_records(&mut self, first: u32, n: u32) -> Result<Vec<IterationRecord>> {
        let stats = self.submit_statistics(n, true)?;
        Ok(records_of(
            first,
            n,
            self.dispatches.subsets.len() as u32,
            true,
            &stats,
            &[],
            &[],
            &[],
        ))
    }

    /// Checks the inputs and brings the data, the start and the
    /// sensitivities into place; with `scale_data`, divided by the data's
    /// power-of-two scale (returned; 1 without).
    fn prepare(
        &mut self,
        measured: &[f32],
        start: &[f32],
        settings: &MlemSettings,
        scale_data: bool,
    ) -> Result<f32> {
        let largest = check_start(&self.sampling.lattice, start)?;
        ensure!(
            settings.policy == CorrectionPolicy::default(),
            "the correction policy is built into the pipelines; only the default is supported"
        );
        crate::io::check_non_negative("measured projections", measured)?;
        // The data and the estimate are held divided by a power of two near
        // the data's mean: every f32 operation commutes with it exactly, so
        // the iterates are those of the data as given, but the model floor
        // and the f32 range are relative to the data's own scale.
        let scale = if scale_data {
            data_scale(measured)
        } else {
            1.0
        };
        check_start_scale(largest, scale)?;
        let scaled: Vec<f32> = measured.iter().map(|&v| v / scale).collect();
        self.upload(Resource::Measured, &scaled)?;
        ensure!(
            !self.dispatches.ray_factors || self.ray_factors.is_some(),
            "this engine models ray factors: set them (Engine::set_ray_factors) first"
        );
        if self.dispatches.background {
            let Some(b) = &self.background else {
                bail!("this engine models a background: set it (Engine::set_background) first");
            };
            // In the data's scaled units, as the measured values.
            let scaled: Vec<f32> = b.iter().map(|&v| v / scale).collect();
            self.upload(Resource::Background, &scaled)?;
        }
        let mut start: Vec<f32> = start.iter().map(|&v| v / scale).collect();
        let subsets = self.dispatches.subsets.len();
        if subsets > 1 {
            // Points no ray of any subset sees start at 0 (and stay there);
            // a point only one subset misses keeps its value in that
            // subset's update. The whole sensitivity is kept on the host,
            // the subsets' in their stack, for the next reconstruction.
            let sensitivity = self.sensitivity()?;
            for (l, s) in start.iter_mut().zip(&sensitivity) {
                if *s <= 0.0 {
                    *l = 0.0;
                }
            }
            self.prepare_subset_stack()?;
            // From here on the image holds one subset's (copied in or
            // gathered before each update).
            self.sensitivity_ready = false;
        } else {
            self.compute_sensitivity()?;
        }
        self.upload(Resource::Volume, &start)?;
        Ok(scale)
    }

    /// The submits of [`Engine::reconstruct`]: the start's log-likelihood
    /// and one record per sub-iteration (per iteration for MLEM), in the
    /// data's units. `progress` counts sub-iterations.
    fn iterate(
        &mut self,
        settings: &MlemSettings,
        per_submit: u32,
        progress: &mut impl FnMut(u32, u32),
    ) -> Result<(f64, Vec<IterationRecord>, Option<String>)> {
        let subsets = self.dispatches.subsets.len() as u32;
        let total = settings.iterations * subsets;
        let mut records: Vec<IterationRecord> = Vec::with_capacity(total as usize);
        let mut initial_log_likelihood = f64::NAN;
        let stop = settings.stop.objective;
        for tol in [stop, settings.stop.estimate].into_iter().flatten() {
            ensure!(
                tol.is_finite() && tol > 0.0,
                "the stopping rule's tolerance {tol} must be positive"
            );
        }
        // The objective at the end of the last submit, and its iteration.
        let mut last_objective: Option<(f64, u32)> = None;
        // The estimate after the last full iteration, for the change rule.
        let mut last_estimate: Option<Vec<f32>> = None;
        let each = subsets > 1
            && (settings.log_likelihood == LikelihoodSchedule::EachIteration || stop.is_some());
        let mut done = 0;
        while done < total {
            if crate::interrupt::requested() {
                return Err(interrupted(done / subsets, settings.iterations));
            }
            let mut n = per_submit.min(total - done);
            if each || settings.stop.estimate.is_some() {
                // A submit ends where an iteration does: for its tail, or
                // for the change rule to read its estimate back.
                n = n.min(subsets - done % subsets);
            }
            // The projection of every angle that closes a submit is only
            // needed for the run's last estimate and, with `each`, an
            // iteration's: MLEM's next submit gets the rest from its own
            // first correction.
            // With a stopping rule every full iteration that ends a submit
            // ends with its tail (with subsets, `each` already has them).
            let tail = done + n == total
                || (each && (done + n) % subsets == 0)
                || (stop.is_some() && subsets == 1);
            let ops = osem_ops(
                done,
                n,
                &self.dispatches,
                Recorded {
                    timestamps: self.timestamps.is_some(),
                    metrics: self.truth_info.is_some(),
                    tail,
                },
            );
            let started = Instant::now();
            self.run(&ops, "MLEM iterations")?;
            let wall = started.elapsed().as_secs_f64();
            let (seconds, phases) = self.phase_seconds(n, wall)?;
            let stats = self.submit_statistics(n, tail)?;
            let figures = self.read_figures(n)?;
            // Slot 0 corrected the estimate this submit starts from (and,
            // with a prior, took its value): the start's, or the previous
            // submit's last result's.
            if let Some(r) = records.last_mut() {
                if r.prior_value.is_nan() {
                    r.prior_value = stats.prior_values[0];
                }
            }
            if subsets == 1 {
                match records.last_mut() {
                    None => initial_log_likelihood = stats.log_likelihood[0],
                    Some(r) => {
                        r.log_likelihood = stats.log_likelihood[0];
                        r.objective = r.log_likelihood - stats.beta * r.prior_value;
                    }
                }
            }
            records.extend(records_of(
                done, n, subsets, tail, &stats, &seconds, &figures, &phases,
            ));
            done += n;
            progress(done, total);
            if let (Some(tol), true) = (stop, done % subsets == 0) {
                let last = records.last().expect("a record per sub-iteration");
                let objective = if last.objective.is_nan() {
                    last.log_likelihood
                } else {
                    last.objective
                };
                let iteration = done / subsets;
                if let Some((before, at)) = last_objective {
                    let change = (objective - before).abs()
                        / objective.abs()
                        / f64::from((iteration - at).max(1));
                    if change < tol && done < total {
                        let why = format!(
                            "stopped after {iteration} of {} iterations: the objective changed \
                             by {change:.3e} of its value per iteration (--stop-when objective:{tol})",
                            settings.iterations
                        );
                        return Ok((initial_log_likelihood, records, Some(why)));
                    }
                }
                last_objective = Some((objective, iteration));
            }
            if let (Some(tol), true) = (settings.stop.estimate, done % subsets == 0) {
                let estimate = self.download_as::<f32>(Resource::Volume)?;
                if let Some(before) = &last_estimate {
                    let change = relative_change(before, &estimate);
                    if change < tol && done < total {
                        let why = format!(
                            "stopped after {} of {} iterations: the estimate changed by \
                             {change:.3e} (relative L2) in the last iteration (--stop-when \
                             change:{tol})",
                            done / subsets,
                            settings.iterations
                        );
                        return Ok((initial_log_likelihood, records, Some(why)));
                    }
                }
                last_estimate = Some(estimate);
            }
        }
        Ok((initial_log_likelihood, records, None))
    }

    /// Seconds of each of the `n` MLEM iterations of the last submit and,
    /// from timestamps, of each of their phases ([`mlem_ops`] writes one
    /// after every phase; an iteration's seconds are its phases' sum);
    /// without timestamps the wall time shared evenly and no phases.
    fn phase_seconds(&self, n: u32, wall: f64) -> Result<(Vec<f64>, Vec<PhaseSeconds>)> {
        let per = Phase::ALL.len();
        let Some(intervals) = self.stamp_intervals(n * per as u32)? else {
            return Ok((vec![wall / f64::from(n); n as usize], Vec::new()));
        };
        let phases: Vec<PhaseSeconds> = intervals
            .chunks_exact(per)
            .map(|c| PhaseSeconds::from_array(std::array::from_fn(|p| c[p])))
            .collect();
        let total = phases.iter().map(|p| p.to_array().iter().sum()).collect();
        Ok((total, phases))
    }

    /// Seconds of each of the `n` repeats [`Engine::time_pass`] recorded:
    /// from timestamps when the queue has them, else the wall time shared
    /// evenly.
    pub(super) fn iteration_seconds(&self, n: u32, wall: f64) -> Result<Vec<f64>> {
        Ok(self
            .stamp_intervals(n)?
            .unwrap_or_else(|| vec![wall / f64::from(n); n as usize]))
    }

    /// Seconds between timestamps 0, 1, ..., `count` of the last submit;
    /// `None` when the queue has no timestamps.
    fn stamp_intervals(&self, count: u32) -> Result<Option<Vec<f64>>> {
        let (Some(ts), Some(period)) = (&self.timestamps, self.device.timestamp_period_ns) else {
            return Ok(None);
        };
        let ticks = ts.read(count + 1)?;
        Ok(Some(
            ticks
                .windows(2)
                .map(|w| w[1].wrapping_sub(w[0]) as f64 * period * 1e-9)
                .collect(),
        ))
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
        let g = self.dispatches.metrics_groups() as usize;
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

    /// The statistics of a submit of `n` sub-iterations (with `tail`): its
    /// `n + 1` slots, the prior's value only where the submit took it.
    fn submit_statistics(&mut self, n: u32, tail: bool) -> Result<SlotStatistics> {
        let mut stats = self.read_statistics(n + 1)?;
        for (s, v) in stats.prior_values.iter_mut().enumerate() {
            if !self.dispatches.prior_value_at(s as u32, n, tail) {
                *v = f64::NAN;
            }
        }
        Ok(stats)
    }

    /// Log-likelihood, safety counts, zero points (after the update) and
    /// skipped rays of the first `slots` slots.
    pub(super) fn read_statistics(&mut self, slots: u32) -> Result<SlotStatistics> {
        let partials = self.download(Resource::LogLikelihood)?;
        let totals = self.download(Resource::ProjectionTotals)?;
        let counters: Vec<u32> = self.download_as(Resource::Counters)?;
        let sum = |v: &[f32]| v.iter().map(|&v| f64::from(v)).sum::<f64>();
        let g = self.dispatches.correction_groups() as usize;
        let t = self.dispatches.point_groups() as usize;
        // The partials are the log-likelihood divided by the data scale;
        // with the zero-ray skip the correction leaves out every ray's -p,
        // whose sum is the slot's projection total (0 without the skip).
        let scale = f64::from(self.data_scale);
        let log_likelihood = (0..slots as usize)
            .map(|s| {
                scale * (sum(&partials[s * g..(s + 1) * g]) - sum(&totals[s * t..(s + 1) * t]))
            })
            .collect();
        let slot = |s: usize| &counters[s * COUNTERS_PER_SLOT as usize..];
        let counts = (0..slots as usize)
            .map(|s| {
                let c = slot(s);
                SafetyCounts {
                    empty_rays: u64::from(c[0]),
                    unexplained_rays: u64::from(c[1]),
                    capped_ratios: u64::from(c[2]),
                    unseen_lattice_points: u64::from(c[3]),
                    negative_updates: u64::from(c[4]),
                }
            })
            .collect();
        let word = |w: usize| (0..slots as usize).map(|s| u64::from(slot(s)[w])).collect();
        // MAP: the prior's value of each slot's estimate (its partials are
        // written where the slot ran the prior's pass).
        let prior_values = match self.prior {
            Some(_) => {
                let p = self.download(Resource::PriorValues)?;
                (0..slots as usize)
                    .map(|s| sum(&p[s * t..(s + 1) * t]))
                    .collect()
            }
            None => vec![f64::NAN; slots as usize],
        };
        Ok(SlotStatistics {
            log_likelihood,
            counts,
            zero_points: word(5),
            skipped_rays: word(6),
            prior_guarded: word(7),
            prior_values,
            beta: self.prior.map_or(0.0, |p| p.beta),
        })
    }
}

/// What the statistics slots of a submit hold, one entry per slot
/// (glsl/include/pass_constants.glsl's counters).
pub(super) struct SlotStatistics {
    pub(super) log_likelihood: Vec<f64>,
    pub(super) counts: Vec<SafetyCounts>,
    /// Lattice points the update left at 0.
    pub(super) zero_points: Vec<u64>,
    /// Rays that measured 0, neither corrected nor (unless their
    /// opposite partner measured more) projected.
    pub(super) skipped_rays: Vec<u64>,
    /// MAP: points the one-step-late update left as they were.
    pub(super) prior_guarded: Vec<u64>,
    /// MAP: the prior's value R of each slot's estimate (NaN without).
    pub(super) prior_values: Vec<f64>,
    /// MAP: beta (0 without a prior).
    pub(super) beta: f64,
}

/// The records of the `n` sub-iterations from `first` of one submit, from
/// its statistics slots (slot i holds the correction of the estimate
/// sub-iteration i starts from and its update; the tail's correction, of
/// the last result, is slot n) and, where measured, its seconds, figures
/// and phases; without `tail` the last has no log-likelihood.
#[allow(clippy::too_many_arguments)]
fn records_of(
    first: u32,
    n: u32,
    subsets: u32,
    tail: bool,
    stats: &SlotStatistics,
    seconds: &[f64],
    figures: &[Figures],
    phases: &[PhaseSeconds],
) -> Vec<IterationRecord> {
    (0..n as usize)
        .map(|i| {
            let g = first + i as u32;
            let log_likelihood =
                if (subsets == 1 && i + 1 < n as usize) || (tail && i + 1 == n as usize) {
                    stats.log_likelihood[i + 1]
                } else {
                    f64::NAN
                };
            // The estimate after sub-iteration i is slot i + 1's (NaN
            // where the submit took no value: submit_statistics).
            let prior_value = stats.prior_values[i + 1];
            IterationRecord {
                iteration: g / subsets + 1,
                subset: g % subsets + 1,
                subsets,
                seconds: seconds.get(i).copied().unwrap_or(0.0),
                // With subsets a slot's correction sees one subset's rays;
                // only the tail's, after the submit's last sub-iteration,
                // sees every ray.
                log_likelihood,
                counts: stats.counts[i],
                zero_points: stats.zero_points[i],
                skipped_rays: stats.skipped_rays[i],
                figures: figures.get(i).copied(),
                phases: phases.get(i).copied(),
                prior_value,
                objective: log_likelihood - stats.beta * prior_value,
                prior_guarded: stats.prior_guarded[i],
            }
        })
        .collect()
}

/// `||after - before|| / ||after||` in f64 (0 for two zero volumes): the
/// estimate-change rule's measure, independent of the data's scale.
pub fn relative_change(before: &[f32], after: &[f32]) -> f64 {
    let (mut diff, mut norm) = (0.0f64, 0.0f64);
    for (&b, &a) in before.iter().zip(after) {
        diff += (f64::from(a) - f64::from(b)).powi(2);
        norm += f64::from(a).powi(2);
    }
    if norm == 0.0 {
        0.0
    } else {
        (diff / norm).sqrt()
    }
}
