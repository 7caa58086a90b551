//! The image-space PSF (DESIGN section 12): a Gaussian convolution of the
//! lattice values, applied before the forward projection and after the
//! gather (`A C` and its transpose `C A^T`, C being symmetric).
//!
//! C = K + D on the lattice's own points, CC or BCC:
//! - `K_pq = w(dx) w(dy) w(dz)`, the Gaussian's samples at the offset from
//!   q to p (in lattice spacings, whole on CC, whole or half on BCC),
//!   truncated at `radius` (`radius + 1/2` for half offsets) and at the
//!   lattice's edge, and normalised so that a point far from the edge keeps
//!   its sum (`sum_q K_pq = 1`);
//! - D the diagonal that gives back what the edge cut off,
//!   `D_pp = 1 - sum_q K_pq` (the value a point would blur out of the
//!   lattice stays where it is).
//!
//! So C is symmetric and every row and column sums to 1: it is its own
//! adjoint and keeps the total activity, on either lattice. On CC the GPU
//! applies K as three passes along the axes; on BCC as two such chains, one
//! over each point's own sub-lattice (whole offsets) and one over the other
//! (half offsets), summed (glsl/psf.comp). [`Psf::apply`] is the brute-force
//! twin: the sum over every pair of points, from their positions.

use crate::model::lattice::{Lattice, LatticeKind};
use anyhow::{ensure, Result};

/// FWHM over standard deviation of a Gaussian, `2 sqrt(2 ln 2)`.
pub const FWHM_PER_SIGMA: f64 = 2.354_820_045_030_949_3;

/// The largest kernel radius, in lattice spacings: it bounds one
/// invocation's loop and keeps the kernel within small lattices.
pub const MAX_RADIUS: u32 = 16;

/// Standard deviations the kernel reaches on each side before it is cut.
const SIGMAS_KEPT: f64 = 4.0;

/// An isotropic Gaussian PSF of full width at half maximum `fwhm` (world
/// length units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Psf {
    pub fwhm: f64,
}

/// A PSF's weights on one lattice: `whole[m]` at the offset m (m = 0 ..=
/// radius) and `half[m]` at m + 1/2 (m = 0 ..= radius) lattice spacings,
/// each the Gaussian's sample over the cube root of the normaliser.
#[derive(Clone, Debug, PartialEq)]
pub struct PsfWeights {
    pub radius: u32,
    pub whole: Vec<f64>,
    pub half: Vec<f64>,
}

impl Psf {
    /// A PSF of `fwhm`, refused where it is not a positive finite width.
    pub fn new(fwhm: f64) -> Result<Psf> {
        ensure!(
            fwhm.is_finite() && fwhm > 0.0,
            "the PSF's FWHM must be a positive, finite length, not {fwhm}"
        );
        Ok(Psf { fwhm })
    }

    /// Its standard deviation in world units.
    pub fn sigma(&self) -> f64 {
        self.fwhm / FWHM_PER_SIGMA
    }

    /// Its weights on `lattice`, refused where its kernel would reach
    /// beyond [`MAX_RADIUS`] spacings.
    pub fn weights(&self, lattice: &Lattice) -> Result<PsfWeights> {
        let sigma = self.sigma() / lattice.spacing;
        let radius = (SIGMAS_KEPT * sigma).ceil().max(1.0);
        ensure!(
            radius <= f64::from(MAX_RADIUS),
            "a PSF FWHM of {} is {:.2} lattice spacings ({} each); its kernel would reach \
             {radius} spacings, more than the limit of {MAX_RADIUS} (at most a FWHM of {:.4})",
            self.fwhm,
            self.fwhm / lattice.spacing,
            lattice.spacing,
            f64::from(MAX_RADIUS) / SIGMAS_KEPT * FWHM_PER_SIGMA * lattice.spacing
        );
        let radius = radius as u32;
        let g = |d: f64| (-0.5 * (d / sigma).powi(2)).exp();
        let whole: Vec<f64> = (0..=radius).map(|m| g(f64::from(m))).collect();
        let half: Vec<f64> = (0..=radius).map(|m| g(f64::from(m) + 0.5)).collect();
        // Sums over every offset on one axis.
        let whole_sum = whole[0] + 2.0 * whole[1..].iter().sum::<f64>();
        let half_sum = 2.0 * half.iter().sum::<f64>();
        // A point's weights over the whole lattice: its own sub-lattice
        // (whole offsets on all three axes) and, on BCC, the other one.
        let total = match lattice.kind {
            LatticeKind::Cc => whole_sum.powi(3),
            LatticeKind::Bcc => whole_sum.powi(3) + half_sum.powi(3),
        };
        let scale = total.cbrt();
        Ok(PsfWeights {
            radius,
            whole: whole.iter().map(|w| w / scale).collect(),
            half: half.iter().map(|w| w / scale).collect(),
        })
    }

    /// Its weights on `sampling`'s lattice, refused as [`Psf::weights`]
    /// does and with a prefiltered kernel, whose prefilter would filter
    /// the volume rather than the blurred volume.
    pub fn weights_for(&self, sampling: &crate::model::geometry::Sampling) -> Result<PsfWeights> {
        ensure!(
            !sampling.kernel.prefiltered(),
            "a PSF with the {} kernel: its prefilter would filter the volume, not the \
             blurred volume; take a kernel without a prefilter with a PSF",
            sampling.kernel.name()
        );
        self.weights(&sampling.lattice)
    }

    /// `C values` on `lattice` in f64, by brute force over every pair of
    /// points within the kernel (the twin of glsl/psf.comp).
    pub fn apply(&self, lattice: &Lattice, values: &[f64]) -> Result<Vec<f64>> {
        ensure!(
            values.len() == lattice.len(),
            "PSF: {} values for a lattice of {} points",
            values.len(),
            lattice.len()
        );
        let w = self.weights(lattice)?;
        let r = i64::from(w.radius);
        // Offsets in half spacings along one axis: even ones whole, odd half.
        let weight = |d2: i64| -> f64 {
            let m = d2.unsigned_abs();
            if d2 % 2 == 0 {
                w.whole.get((m / 2) as usize).copied().unwrap_or(0.0)
            } else {
                w.half.get((m / 2) as usize).copied().unwrap_or(0.0)
            }
        };
        // Every point's position in half spacings from the origin, and a
        // dense grid of them, so that each point visits only those within
        // reach (2 radius + 1 half spacings on each axis).
        let positions: Vec<[i64; 3]> = (0..lattice.len())
            .map(|p| {
                let x = lattice.position(lattice.texel(p));
                [0, 1, 2]
                    .map(|c| ((x[c] - lattice.origin[c]) / lattice.spacing * 2.0).round() as i64)
            })
            .collect();
        let extent = [0, 1, 2].map(|c| positions.iter().map(|x| x[c]).max().unwrap_or(0) + 1);
        let mut grid = vec![usize::MAX; (extent[0] * extent[1] * extent[2]) as usize];
        let cell = |x: [i64; 3]| ((x[2] * extent[1] + x[1]) * extent[0] + x[0]) as usize;
        for (p, &x) in positions.iter().enumerate() {
            grid[cell(x)] = p;
        }
        let reach = 2 * r + 1;
        Ok(positions
            .iter()
            .enumerate()
            .map(|(p, &xp)| {
                let mut sum = 0.0;
                let mut row = 0.0;
                let lo = xp.map(|v| (v - reach).max(0));
                let hi = [0, 1, 2].map(|c| (xp[c] + reach).min(extent[c] - 1));
                for z in lo[2]..=hi[2] {
                    for y in lo[1]..=hi[1] {
                        for x in lo[0]..=hi[0] {
                            let q = grid[cell([x, y, z])];
                            if q == usize::MAX {
                                continue;
                            }
                            let k = weight(xp[0] - x) * weight(xp[1] - y) * weight(xp[2] - z);
                            sum += k * values[q];
                            row += k;
                        }
                    }
                }
                sum + (1.0 - row).max(0.0) * values[p]
            })
            .collect())
    }
}

impl PsfWeights {
    /// The GPU's weight buffer (`PsfWeights` in glsl/psf.comp): the radius,
    /// then `whole`, then `half`, as f32.
    pub fn to_words(&self) -> Vec<u32> {
        std::iter::once(self.radius)
            .chain(self.whole.iter().map(|&w| (w as f32).to_bits()))
            .chain(self.half.iter().map(|&w| (w as f32).to_bits()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lattice(kind: LatticeKind, n: u32) -> Lattice {
        let dims = match kind {
            LatticeKind::Cc => [n, n, n],
            LatticeKind::Bcc => [n, n, 2 * n],
        };
        Lattice::centred(kind, dims, 0.1).unwrap()
    }

    fn pseudo_random(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (s >> 11) as f64 / (1u64 << 53) as f64
            })
            .collect()
    }

    #[test]
    fn symmetric_and_sum_preserving_on_both_lattices() {
        for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
            let l = lattice(kind, 7);
            let psf = Psf::new(0.2).unwrap();
            let x = pseudo_random(l.len(), 1);
            let y = pseudo_random(l.len(), 2);
            let cx = psf.apply(&l, &x).unwrap();
            let cy = psf.apply(&l, &y).unwrap();
            let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a * b).sum::<f64>();
            let (xcy, cxy) = (dot(&cy, &x), dot(&cx, &y));
            assert!(
                (xcy - cxy).abs() <= 1e-12 * xcy.abs(),
                "{kind:?}: {xcy} vs {cxy}"
            );
            let before: f64 = x.iter().sum();
            let after: f64 = cx.iter().sum();
            assert!(
                (before - after).abs() <= 1e-12 * before,
                "{kind:?}: {before} vs {after}"
            );
        }
    }

    #[test]
    fn a_central_point_spreads_with_the_gaussian_variance() {
        // The second moment of a blurred point far from the edge along
        // each axis is sigma^2, to the sampling's accuracy.
        for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
            let l = lattice(kind, 15);
            let psf = Psf::new(0.25).unwrap();
            let mut x = vec![0.0; l.len()];
            let centre = match kind {
                LatticeKind::Cc => [7, 7, 7],
                LatticeKind::Bcc => [7, 7, 14],
            };
            let c = l.index(centre);
            x[c] = 1.0;
            let cx = psf.apply(&l, &x).unwrap();
            let xc = l.position(centre);
            for (axis, centre) in xc.iter().enumerate() {
                let var: f64 = cx
                    .iter()
                    .enumerate()
                    .map(|(p, v)| v * (l.position(l.texel(p))[axis] - centre).powi(2))
                    .sum();
                let sigma = psf.sigma();
                assert!(
                    (var.sqrt() - sigma).abs() < 0.01 * sigma,
                    "{kind:?} axis {axis}: {} vs {sigma}",
                    var.sqrt()
                );
            }
            assert!((cx.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn widths_beyond_the_kernel_limit_and_non_positive_ones_are_refused() {
        let l = lattice(LatticeKind::Cc, 4);
        assert!(Psf::new(0.0).is_err());
        assert!(Psf::new(f64::NAN).is_err());
        let e = Psf::new(10.0).unwrap().weights(&l).unwrap_err().to_string();
        assert!(e.contains("limit of 16"), "{e}");
        // A width the kernel holds.
        assert_eq!(Psf::new(0.2).unwrap().weights(&l).unwrap().radius, 4);
    }
}
