//! The collimator-detector response of parallel-hole SPECT (DESIGN section
//! 12): a point at distance `d = R - x . e_d` from the detector face is
//! seen as a 2D Gaussian of standard deviation
//! `sigma(d) = sqrt(sigma0^2 + (slope d)^2)` around its projection.
//!
//! The pair models it by depth planes, as rotation-based projectors do
//! (Zeng and Gullberg's incremental blurring), but without rotating:
//! - planes b = 0 .. B at `t_b = rho - b D` along e_d (plane 0 nearest the
//!   detector), `rho` the support's radius about the axis;
//! - each lattice point is shared between its two nearest planes by
//!   linear interpolation in t (weights `w_b(j)`, a partition of unity);
//! - the forward projection of view k is `p = sum_b K_b A W_b l`, where
//!   `A W_b` is the plain pair (with attenuation) on the points weighed by
//!   `w_b`, and `K_b` the detector blur of plane b;
//! - `K_b = G(t_0) G(t_1 - t_0) ... G(t_b - t_(b-1))`, `t_b = sigma_b^2` in
//!   pixel units per detector axis and G the discrete Gaussian kernel
//!   `e^-t I_n(t)` (modified Bessel), whose variance is exactly t and which
//!   composes exactly: `K_b` is the discrete Gaussian of variance
//!   `sigma_b^2`, cut at the detector's edge (what falls beyond it is not
//!   measured);
//! - the gather is the transpose: `r_b = K_b^T r`, then `sum_b W_b A^T r_b`.
//!
//! The interpolation gives a point between planes the mixture of its two
//! planes' Gaussians, whose variance is the linear interpolation of
//! `sigma^2` between them; the plane spacing D is chosen so that this is
//! within 1% of `sigma(d)^2` everywhere (`slope^2 D^2 / 4 <= 0.01
//! sigma_min^2`), and no finer than the lattice spacing. A response that
//! does not grow with depth (`slope = 0`) needs one plane.

use crate::model::geometry::Sampling;
use anyhow::{ensure, Result};

/// Most depth planes (they multiply the plane projections' memory).
pub const MAX_PLANES: u32 = 64;

/// Standard deviations a detector kernel reaches on each side.
const SIGMAS_KEPT: f64 = 5.0;

/// The response's parameters: `sigma(d) = sqrt(sigma0^2 + (slope d)^2)`,
/// world units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Collimator {
    pub sigma0: f64,
    pub slope: f64,
}

impl Collimator {
    /// Refuses parameters that are not finite and non-negative, or that
    /// blur nothing.
    pub fn new(sigma0: f64, slope: f64) -> Result<Collimator> {
        ensure!(
            sigma0.is_finite() && sigma0 >= 0.0 && slope.is_finite() && slope >= 0.0,
            "the collimator response needs a finite, non-negative sigma0 and slope, not {sigma0} \
             and {slope}"
        );
        ensure!(
            sigma0 > 0.0 || slope > 0.0,
            "the collimator response with sigma0 = slope = 0 blurs nothing; leave it out"
        );
        Ok(Collimator { sigma0, slope })
    }

    /// `sigma(d)`.
    pub fn sigma(&self, depth: f64) -> f64 {
        (self.sigma0 * self.sigma0 + (self.slope * depth).powi(2)).sqrt()
    }
}

/// The radius about the rotation axis (z) of `lattice`'s support box: the
/// farthest any of its points' views can see it from the axis.
pub fn support_radius(lattice: &crate::model::lattice::Lattice) -> f64 {
    let (lo, hi) = lattice.support_box();
    [lo[0], hi[0]]
        .iter()
        .flat_map(|&x| [lo[1], hi[1]].map(|y| (x * x + y * y).sqrt()))
        .fold(0.0f64, f64::max)
}

/// The widest spacing of depth planes between which the linear
/// interpolation of `sigma^2` stays within 1% of `sigma(d)^2` for depths
/// from `nearest` on (`slope^2 D^2 / 4 <= 0.01 sigma(nearest)^2`); `None`
/// when the response does not grow with depth (one plane serves).
pub fn widest_plane_spacing(collimator: Collimator, nearest: f64) -> Option<f64> {
    (collimator.slope > 0.0).then(|| 0.2 * collimator.sigma(nearest) / collimator.slope)
}

/// A detector image (`nu x nv`, u fastest) blurred by `ku` along u, then
/// `kv` along v, zero beyond its edges.
pub fn blur_image(image: &[f64], [nu, nv]: [usize; 2], [ku, kv]: &[AxisKernel; 2]) -> Vec<f64> {
    let rows: Vec<f64> = image.chunks(nu).flat_map(|row| ku.apply(row)).collect();
    let mut out = rows.clone();
    for a in 0..nu {
        let column: Vec<f64> = (0..nv).map(|v| rows[v * nu + a]).collect();
        for (v, x) in kv.apply(&column).into_iter().enumerate() {
            out[v * nu + a] = x;
        }
    }
    out
}

/// The response on an orbit: the detector face at `radius` from the
/// rotation axis in every view (an engine built with per-view radii takes
/// those instead).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CollimatorOrbit {
    pub collimator: Collimator,
    pub radius: f64,
}

/// One discrete Gaussian kernel on a detector axis: taps `-radius ..=
/// radius`, symmetric.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisKernel {
    pub radius: u32,
    /// Taps 0 ..= radius (the rest by symmetry).
    pub taps: Vec<f64>,
}

impl AxisKernel {
    /// The discrete Gaussian `e^-t I_n(t)` of variance `t` (pixels^2), cut
    /// at 5 standard deviations (and 2 taps) and renormalised; `t = 0` is
    /// the identity.
    pub fn of_variance(t: f64) -> AxisKernel {
        if t <= 0.0 {
            return AxisKernel {
                radius: 0,
                taps: vec![1.0],
            };
        }
        // Two more taps: for small t the tails hold a notable share of it.
        let radius = (SIGMAS_KEPT * t.sqrt()).ceil().max(1.0) as u32 + 2;
        // e^-t I_n(t) = (1 / 2 pi) integral over a period of
        // e^(t (cos th - 1)) cos(n th): the trapezoid rule on a periodic,
        // smooth integrand converges geometrically.
        let steps = (64.0 + 16.0 * t.sqrt() + 4.0 * f64::from(radius)).ceil() as usize;
        let taps: Vec<f64> = (0..=radius)
            .map(|n| {
                (0..steps)
                    .map(|j| {
                        let th = 2.0 * std::f64::consts::PI * j as f64 / steps as f64;
                        (t * (th.cos() - 1.0)).exp() * (f64::from(n) * th).cos()
                    })
                    .sum::<f64>()
                    / steps as f64
            })
            .collect();
        let total = taps[0] + 2.0 * taps[1..].iter().sum::<f64>();
        AxisKernel {
            radius,
            taps: taps.iter().map(|w| w / total).collect(),
        }
    }

    /// The kernel applied to a line, zero beyond its ends.
    pub fn apply(&self, line: &[f64]) -> Vec<f64> {
        let r = self.radius as i64;
        let n = line.len() as i64;
        (0..n)
            .map(|i| {
                (-r..=r)
                    .filter(|d| (0..n).contains(&(i + d)))
                    .map(|d| self.taps[d.unsigned_abs() as usize] * line[(i + d) as usize])
                    .sum()
            })
            .collect()
    }
}

/// The response on one problem: its planes and, per view and plane, the
/// detector kernels of the chain.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectorResponse {
    pub planes: u32,
    /// `rho`: plane 0's t, the support's radius about the rotation axis.
    pub rho: f64,
    /// The plane spacing D (1 with one plane).
    pub spacing: f64,
    /// Per view (the sampling's order), plane and detector axis (u, v):
    /// plane 0's kernel is `G(t_0)`, plane b's `G(t_b - t_(b-1))`.
    pub kernels: Vec<[AxisKernel; 2]>,
}

impl DetectorResponse {
    /// The response of `collimator` on `sampling`, with the detector face
    /// at `radii[k]` from the rotation axis in view k (one radius for all).
    pub fn new(sampling: &Sampling, collimator: Collimator, radii: &[f64]) -> Result<Self> {
        let g = &sampling.geometry;
        let m = g.angles.len();
        ensure!(
            radii.len() == 1 || radii.len() == m,
            "--radius: {} radii for {m} angles (give one, or one per angle)",
            radii.len()
        );
        let rho = support_radius(&sampling.lattice);
        let radius = |k: usize| radii[if radii.len() == 1 { 0 } else { k }];
        for k in 0..m {
            let r = radius(k);
            ensure!(
                r.is_finite() && r >= rho,
                "--radius: the detector face at {r} from the axis (angle {k}) cuts the \
                 reconstruction's support, which reaches {rho:.4} from it",
            );
        }
        // The nearest depth of any view, where sigma is smallest.
        let nearest = (0..m)
            .map(|k| radius(k) - rho)
            .fold(f64::INFINITY, f64::min);
        let planes = match widest_plane_spacing(collimator, nearest) {
            None => 1,
            Some(widest) => {
                let widest = widest.max(sampling.lattice.spacing);
                let planes = (2.0 * rho / widest).ceil() as u32 + 1;
                ensure!(
                    planes <= MAX_PLANES,
                    "--collimator: {planes} depth planes would be needed (sigma {:.4} at the \
                     nearest depth, slope {}), more than the limit of {MAX_PLANES}",
                    collimator.sigma(nearest),
                    collimator.slope
                );
                planes.max(2)
            }
        };
        let spacing = if planes > 1 {
            2.0 * rho / f64::from(planes - 1)
        } else {
            1.0
        };
        let pitch = g.pixel_size;
        let mut kernels = Vec::with_capacity(m * planes as usize);
        for k in 0..m {
            let mut before = [0.0f64; 2];
            for b in 0..planes {
                let depth = radius(k) - (rho - f64::from(b) * spacing);
                let s2 = collimator.sigma(depth).powi(2);
                let t = [s2 / (pitch[0] * pitch[0]), s2 / (pitch[1] * pitch[1])];
                kernels.push([0, 1].map(|a| AxisKernel::of_variance(t[a] - before[a])));
                before = t;
            }
        }
        Ok(DetectorResponse {
            planes,
            rho,
            spacing,
            kernels,
        })
    }

    /// The GPU's table (`CollimatorKernels` in glsl/include/planes.glsl):
    /// the plane count, rho and 1 / D as f32 bits, a pad; the (offset,
    /// radius) of every view's, plane's and axis's kernel; their taps.
    pub fn to_words(&self) -> Vec<u32> {
        let mut words = vec![
            self.planes,
            (self.rho as f32).to_bits(),
            ((1.0 / self.spacing) as f32).to_bits(),
            0,
        ];
        let mut offset = (words.len() + 4 * self.kernels.len()) as u32;
        let mut taps = Vec::new();
        for kernel in self.kernels.iter().flatten() {
            words.extend([offset, kernel.radius]);
            offset += kernel.radius + 1;
            taps.extend(kernel.taps.iter().map(|&w| (w as f32).to_bits()));
        }
        words.extend(taps);
        words
    }

    /// The two planes point `x` (world) is shared between in a view of
    /// direction `e_d` (its `t = x . e_d`), with their weights; the second
    /// weight is 0 with one plane.
    pub fn planes_of(&self, t: f64) -> (u32, [f64; 2]) {
        if self.planes == 1 {
            return (0, [1.0, 0.0]);
        }
        let f = ((self.rho - t) / self.spacing).clamp(0.0, f64::from(self.planes - 1));
        let b = (f.floor() as u32).min(self.planes - 2);
        let w = f - f64::from(b);
        (b, [1.0 - w, w])
    }

    /// The detector blur `K_b = G_0 .. G_b` of view k's plane b applied to
    /// a detector image (`nu x nv`, u fastest), in f64 (`transposed`: its
    /// transpose, `G_b .. G_0`, the gather's).
    pub fn blur(
        &self,
        k: usize,
        b: u32,
        image: &[f64],
        [nu, nv]: [usize; 2],
        transposed: bool,
    ) -> Vec<f64> {
        let mut out = image.to_vec();
        let order: Vec<u32> = match transposed {
            true => (0..=b).collect(),
            false => (0..=b).rev().collect(),
        };
        for p in order {
            let kernels = &self.kernels[k * self.planes as usize + p as usize];
            out = blur_image(&out, [nu, nv], kernels);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_discrete_gaussian_has_its_variance_and_composes() {
        for t in [0.05, 0.3, 1.0, 4.7, 30.0] {
            let k = AxisKernel::of_variance(t);
            let r = k.radius as i64;
            let var: f64 = (-r..=r)
                .map(|n| k.taps[n.unsigned_abs() as usize] * (n * n) as f64)
                .sum();
            assert!(
                (var - t).abs() <= 1e-4 * t.max(1.0),
                "t {t}: variance {var}"
            );
            assert!(k.taps.iter().all(|&w| w > 0.0));
        }
        // G(a) G(b) = G(a + b) on a line long enough to hold them.
        let mut line = vec![0.0; 101];
        line[50] = 1.0;
        let two = AxisKernel::of_variance(2.0).apply(&AxisKernel::of_variance(3.5).apply(&line));
        let one = AxisKernel::of_variance(5.5).apply(&line);
        let diff = two
            .iter()
            .zip(&one)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(diff < 1e-6, "{diff}");
    }

    #[test]
    fn planes_share_each_point_and_sigma_grows_with_depth() {
        use crate::model::geometry::ParallelBeam;
        use crate::model::lattice::{Lattice, LatticeKind};
        let lattice = Lattice::centred(LatticeKind::Cc, [16, 16, 4], 0.125).unwrap();
        let geometry = ParallelBeam::unit_square(4, 4);
        let sampling = Sampling::new(geometry, lattice, 0.05).unwrap();
        let c = Collimator::new(0.02, 0.05).unwrap();
        let r = DetectorResponse::new(&sampling, c, &[2.0]).unwrap();
        assert!(r.planes >= 2);
        let (b, w) = r.planes_of(0.1);
        assert!((w[0] + w[1] - 1.0).abs() < 1e-12 && b + 1 < r.planes);
        // Plane spacing keeps the interpolated variance within 1%.
        let s = c.sigma(2.0 - r.rho);
        assert!(c.slope.powi(2) * r.spacing.powi(2) / 4.0 <= 0.0101 * s * s);
        // A face inside the support, and a response of nothing, are refused.
        assert!(DetectorResponse::new(&sampling, c, &[0.5]).is_err());
        assert!(Collimator::new(0.0, 0.0).is_err());
        assert!(Collimator::new(-1.0, 0.1).is_err());
        // No growth: one plane.
        let flat = DetectorResponse::new(&sampling, Collimator::new(0.03, 0.0).unwrap(), &[2.0]);
        assert_eq!(flat.unwrap().planes, 1);
    }
}
