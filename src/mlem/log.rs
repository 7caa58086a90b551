//! The iteration log: one CSV row per MLEM iteration.

use super::{Figures, SafetyCounts};

/// One line of the iteration log.
#[derive(Clone, Debug, PartialEq)]
pub struct IterationRecord {
    /// 1-based iteration number (with ordered subsets, of the full
    /// iteration this sub-iteration belongs to).
    pub iteration: u32,
    /// 1-based position of this sub-iteration's subset in its iteration
    /// (`subset == subsets` ends a full iteration; always 1 for MLEM).
    pub subset: u32,
    /// Subsets per iteration (1 for MLEM).
    pub subsets: u32,
    /// Device seconds spent on this iteration.
    pub seconds: f64,
    /// Poisson log-likelihood of the estimate after this iteration. With
    /// ordered subsets only the last sub-iteration of each submit has it
    /// (the submit ends with a projection of every angle); NaN, written
    /// empty, elsewhere.
    pub log_likelihood: f64,
    /// Rules fired while computing this iteration's correction.
    pub counts: SafetyCounts,
    /// Lattice points the update left at 0: the next gather skips them
    /// (with the zero-point skip on).
    pub zero_points: u64,
    /// Rays that measured 0 and were skipped (with the zero-ray skip on):
    /// not corrected and, unless their opposite partner measured more, not
    /// projected.
    pub skipped_rays: u64,
    /// Against the ground truth, when one was given.
    pub figures: Option<Figures>,
    /// Device seconds of each phase, when the queue has timestamps.
    pub phases: Option<PhaseSeconds>,
    /// MAP: the prior's value R of the estimate after this iteration,
    /// where its log-likelihood is known (NaN elsewhere and without a prior).
    pub prior_value: f64,
    /// MAP: the objective log-likelihood - beta R (NaN where either is).
    pub objective: f64,
    /// MAP, one step late: points whose denominator s + beta grad R was not
    /// positive in this update, which kept their value.
    pub prior_guarded: u64,
}

/// Device seconds of the phases of one iteration; together they are the
/// iteration's seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PhaseSeconds {
    /// The forward projection (with the prefilter, if any).
    pub forward: f64,
    /// The correction and the log-likelihood.
    pub correction: f64,
    /// The back-projection by gather (with the prefilter, if any).
    pub gather: f64,
    /// The multiplicative update.
    pub update: f64,
    /// The figures of merit (0 without a truth).
    pub metrics: f64,
}

impl PhaseSeconds {
    /// From the seconds of the phases in recording order.
    pub fn from_array(s: [f64; 5]) -> Self {
        PhaseSeconds {
            forward: s[0],
            correction: s[1],
            gather: s[2],
            update: s[3],
            metrics: s[4],
        }
    }

    /// The phases summed over `records`; `None` unless every record has them.
    pub fn total(records: &[IterationRecord]) -> Option<PhaseSeconds> {
        let all = records
            .iter()
            .map(|r| r.phases.map(PhaseSeconds::to_array))
            .collect::<Option<Vec<[f64; 5]>>>()?;
        Some(PhaseSeconds::from_array(std::array::from_fn(|p| {
            all.iter().map(|s| s[p]).sum()
        })))
    }

    /// The seconds in recording order.
    pub fn to_array(self) -> [f64; 5] {
        [
            self.forward,
            self.correction,
            self.gather,
            self.update,
            self.metrics,
        ]
    }
}

impl IterationRecord {
    /// Header of the CSV log.
    pub const CSV_HEADER: &'static str =
        "iteration,subset,subsets,seconds,log_likelihood,rmse,psnr_db,region_variance,region_rmse,\
         empty_rays,unexplained_rays,capped_ratios,unseen_lattice_points,negative_updates,zero_points,\
         skipped_rays,\
         forward_seconds,correction_seconds,gather_seconds,update_seconds,metrics_seconds,\
         prior_value,objective,prior_guarded";

    /// One CSV row; figures of merit are empty when there is no truth, the
    /// phases' seconds when the queue has no timestamps.
    pub fn csv_row(&self) -> String {
        let f = self.figures;
        let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.8e}"));
        let phases = match self.phases {
            Some(p) => p.to_array().map(|s| format!("{s:.6}")).join(","),
            None => ",,,,".to_string(),
        };
        let nan_empty = |v: f64| {
            if v.is_nan() {
                String::new()
            } else {
                format!("{v:.10e}")
            }
        };
        format!(
            "{},{},{},{:.6},{},{},{},{},{},{},{},{},{},{},{},{},{phases},{},{},{}",
            self.iteration,
            self.subset,
            self.subsets,
            self.seconds,
            if self.log_likelihood.is_nan() {
                String::new()
            } else {
                format!("{:.10e}", self.log_likelihood)
            },
            opt(f.map(|f| f.rmse)),
            opt(f.map(|f| f.psnr_db)),
            opt(f.and_then(|f| f.region_variance)),
            opt(f.and_then(|f| f.region_rmse)),
            self.counts.empty_rays,
            self.counts.unexplained_rays,
            self.counts.capped_ratios,
            self.counts.unseen_lattice_points,
            self.counts.negative_updates,
            self.zero_points,
            self.skipped_rays,
            nan_empty(self.prior_value),
            nan_empty(self.objective),
            self.prior_guarded
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_has_a_field_per_header_column() {
        let columns = IterationRecord::CSV_HEADER.split(',').count();
        let mut r = IterationRecord {
            iteration: 1,
            subset: 1,
            subsets: 1,
            seconds: 0.5,
            log_likelihood: -3.0,
            counts: SafetyCounts::default(),
            zero_points: 0,
            skipped_rays: 0,
            figures: None,
            phases: None,
            prior_value: f64::NAN,
            objective: f64::NAN,
            prior_guarded: 0,
        };
        assert_eq!(r.csv_row().split(',').count(), columns);
        r.phases = Some(PhaseSeconds::from_array([0.1, 0.01, 0.3, 0.02, 0.0]));
        let row = r.csv_row();
        assert_eq!(row.split(',').count(), columns);
        assert!(
            row.ends_with(",0.100000,0.010000,0.300000,0.020000,0.000000,,,0"),
            "{row}"
        );
    }
}
