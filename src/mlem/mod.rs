//! MLEM (DESIGN section 4) as host math, below the engine: the safety rules
//! of the correction and update, shared by the GPU engine and the CPU
//! reference; the figures of merit and the data scale ([`figures`]); the
//! per-iteration log ([`log`]); the ordered subsets of OSEM ([`subsets`]).
//!
//! Rules (documented in docs/how-it-works.md, counted in the log):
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

pub mod exact_sum;
pub mod figures;
pub mod function_space;
pub mod log;
pub mod subsets;

pub use exact_sum::ExactSum;
pub use figures::{data_scale, data_scale_of, data_sum, host_figures, Figures};
pub use log::{IterationRecord, PhaseSeconds};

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
        self.model_correction(y, 1.0, p, counts)
    }

    /// The correction of a ray with factor `n` and expected data `ybar =
    /// n p + b` (DESIGN section 12): `c = n y / ybar` with the rules
    /// applied; 0 for a ray that is not measured (`n = 0`).
    pub fn model_correction(&self, y: f64, n: f64, ybar: f64, counts: &mut SafetyCounts) -> f64 {
        if n == 0.0 {
            return 0.0;
        }
        if ybar <= f64::from(self.model_floor) {
            if y > 0.0 {
                counts.unexplained_rays += 1;
            } else {
                counts.empty_rays += 1;
            }
            return 0.0;
        }
        let c = n * y / ybar;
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
