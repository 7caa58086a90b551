//! MLEM (DESIGN section 4): the safety rules of the correction and update,
//! shared by the GPU engine and the CPU reference, and the per-iteration log.
//!
//! Rules (documented in the README, counted in the log):
//! - **Model below the floor** (`p_i <= 1e-30`): the ray sees no activity in
//!   the model, so every lattice point it meets is already 0 and stays 0 under
//!   the multiplicative update whatever `c_i` is. The ratio is set to 0 and the
//!   ray is left out of the log-likelihood. Counted as an *empty ray* when
//!   `y_i = 0` (harmless) and as an *unexplained ray* when `y_i > 0` (data the
//!   model cannot explain: a ray that misses the volume, or activity the
//!   estimate has lost).
//! - **Ratio cap** (`y_i / p_i > 1e6`): clamped to 1e6 and counted, so that one
//!   update multiplies a value by at most 1e6 and never overflows f32.
//! - **Unseen lattice points** (`s_j = 0`): no ray reaches them; they are held
//!   at 0 and counted once. With a prefiltered pair the filtered sensitivity
//!   `P A^T 1` can also be zero or negative at a point some ray meets; the
//!   same rule holds it at 0.
//! - **Negative update** (`l_j b_j / s_j < 0`): set to 0 and counted. Only a
//!   prefiltered pair can produce it: its system matrix `A P` has negative
//!   entries (P = B^-1 does), so `b` and `s` can be negative and MLEM's
//!   non-negativity is no longer automatic.

/// The numbers behind the rules above, identical on CPU and GPU.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CorrectionPolicy {
    /// Models at or below this are treated as zero.
    pub model_floor: f32,
    /// Largest correction ratio.
    pub ratio_cap: f32,
}

impl Default for CorrectionPolicy {
    fn default() -> Self {
        CorrectionPolicy {
            model_floor: 1e-30,
            ratio_cap: 1e6,
        }
    }
}

impl CorrectionPolicy {
    /// The correction `c = y / p` with the rules applied (CPU twin of
    /// `glsl/correction.comp`).
    pub fn correction(&self, y: f64, p: f64, counts: &mut SafetyCounts) -> f64 {
        if p <= f64::from(self.model_floor) {
            if y > 0.0 {
                counts.unexplained_rays += 1;
            } else {
                counts.empty_rays += 1;
            }
            return 0.0;
        }
        let c = y / p;
        if c > f64::from(self.ratio_cap) {
            counts.capped_ratios += 1;
            f64::from(self.ratio_cap)
        } else {
            c
        }
    }
}

/// How often each safety rule fired.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SafetyCounts {
    pub empty_rays: u64,
    pub unexplained_rays: u64,
    pub capped_ratios: u64,
    pub unseen_lattice_points: u64,
    pub negative_updates: u64,
}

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
    pub figures: Option<crate::engine::Figures>,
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
