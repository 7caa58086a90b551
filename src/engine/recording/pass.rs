//! The passes (generated from the pass table), the payloads of their
//! families, and the push constants every pass shares.

pub use super::super::pass_table::Threads;
use bytemuck::{Pod, Zeroable};

/// What the interpolation prefilter works on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PrefilterTarget {
    /// The volume's coefficients (the x pass reads the volume).
    Coefficients = 0,
    Backprojection = 1,
    Sensitivity = 2,
}

include!(concat!(env!("OUT_DIR"), "/pass.rs"));

/// A step of the collimator response's detector chain
/// (glsl/detector_response.comp; `DETECTOR_STEP`): U blurs along u, V
/// along v; the push constant `step` is the plane.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DetectorStep {
    /// The chain's sum starts as the farthest plane.
    Start = 0,
    /// U of the sum into the scratch image.
    ForwardU = 1,
    /// V of the scratch plus the plane before: the new sum.
    ForwardV = 2,
    /// V of the scratch into the model (plane 0's kernel).
    ForwardLast = 3,
    /// U of the ratios (plane 0's kernel).
    BackURatio = 4,
    /// U of ones, for the sensitivity without factors.
    BackUOnes = 5,
    /// U of the plane before's ratios.
    BackU = 6,
    /// V of the scratch: this plane's ratios.
    BackV = 7,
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
    /// to its partner (0: none). Gather of ones: non-zero where the
    /// dispatch's angles are pairs' firsts, which then count twice.
    pub partner_offset: u32,
    /// Correction: read the per-ray factors n (DESIGN section 12).
    pub ray_factors: u32,
    /// Correction: read the additive background b.
    pub background: u32,
    /// Update: mark each slice's rectangle of non-zero points (cleared
    /// before it), or keep the last ones, which still bound them: a point
    /// at 0 stays 0, so the support only shrinks.
    pub track_occupancy: u32,
    /// Update of BSREM: this sub-iteration's relaxation.
    pub relaxation: f32,
}
