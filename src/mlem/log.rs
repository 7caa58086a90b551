//! The iteration log: one CSV row per MLEM iteration.

use super::{Figures, SafetyCounts};

/// One line of the iteration log.
#[derive(Clone, Debug, PartialEq)]
pub struct IterationRecord {
    /// 1-based iteration number.
    pub iteration: u32,
    /// Device seconds spent on this iteration.
    pub seconds: f64,
    /// Poisson log-likelihood of the estimate after this iteration.
    pub log_likelihood: f64,
    /// Rules fired while computing this iteration's correction.
    pub counts: SafetyCounts,
    /// Against the ground truth, when one was given.
    pub figures: Option<Figures>,
}

impl IterationRecord {
    /// Header of the CSV log.
    pub const CSV_HEADER: &'static str =
        "iteration,seconds,log_likelihood,rmse,psnr_db,region_variance,region_rmse,\
         empty_rays,unexplained_rays,capped_ratios,unseen_lattice_points,negative_updates";

    /// One CSV row; figures of merit are empty when there is no truth.
    pub fn csv_row(&self) -> String {
        let f = self.figures;
        let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.8e}"));
        format!(
            "{},{:.6},{:.10e},{},{},{},{},{},{},{},{},{}",
            self.iteration,
            self.seconds,
            self.log_likelihood,
            opt(f.map(|f| f.rmse)),
            opt(f.map(|f| f.psnr_db)),
            opt(f.and_then(|f| f.region_variance)),
            opt(f.and_then(|f| f.region_rmse)),
            self.counts.empty_rays,
            self.counts.unexplained_rays,
            self.counts.capped_ratios,
            self.counts.unseen_lattice_points,
            self.counts.negative_updates
        )
    }
}
