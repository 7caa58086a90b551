//! The Gaussian post-filter of a reconstruction, on either lattice
//! (issue 25): `out(p) = sum_q g(p - q) l(q) / W` over the stored points
//! `q`, `g` the isotropic Gaussian of the asked FWHM and `W` its sum over
//! the whole infinite lattice, so a constant stays that constant away from
//! the edges, and nothing beyond the stored points is invented (the
//! outside counts as 0, the emission-tomography convention: the support's
//! edge holds no activity).
//!
//! On CC the sum is three passes of 1D kernels. BCC is two CC
//! sub-lattices, stored as slices a/2 apart, the odd ones shifted by
//! (a/2, a/2); a point's neighbours on its own sub-lattice lie at whole
//! multiples of a in x and y, on the other one at half-odd multiples. So
//! each stored slice is filtered in x and y twice, with the kernel sampled
//! at whole and at half-shifted offsets, and the slices are then summed in
//! z with each pair taking the version their parities call for: the exact
//! sum, at the cost of about two CC filters.

use crate::model::lattice::{Lattice, LatticeKind};
use anyhow::{ensure, Result};

/// The Gaussian's reach: the mass beyond 6 sigma is 2e-9 of the whole.
const REACH_SIGMAS: f64 = 6.0;

/// The filtered volume (storage order), in f64 and returned as f32.
pub fn gaussian(lattice: &Lattice, volume: &[f32], fwhm: f64) -> Result<Vec<f32>> {
    ensure!(
        fwhm.is_finite() && fwhm > 0.0,
        "post-filter FWHM {fwhm}: must be a positive length"
    );
    ensure!(
        volume.len() == lattice.len(),
        "post-filter: {} values for a lattice of {} points",
        volume.len(),
        lattice.len()
    );
    let sigma = fwhm / (8.0 * std::f64::consts::LN_2).sqrt();
    let g = |d: f64| (-d * d / (2.0 * sigma * sigma)).exp();
    let a = lattice.spacing;
    let [nx, ny, nz] = lattice.dims.map(|n| n as usize);
    let values: Vec<f64> = volume.iter().map(|&v| f64::from(v)).collect();
    // A 1D kernel at offsets (m + shift) a, m = -r..=r.
    let reach = (REACH_SIGMAS * sigma / a).ceil() as i64 + 1;
    let kernel = |shift: f64| -> Vec<f64> {
        (-reach..=reach)
            .map(|m| g((m as f64 + shift) * a))
            .collect()
    };
    let out = match lattice.kind {
        LatticeKind::Cc => {
            let k = kernel(0.0);
            let total: f64 = k.iter().sum::<f64>().powi(3);
            let mut v = convolve_axis(&values, [nx, ny, nz], 0, &k, reach);
            v = convolve_axis(&v, [nx, ny, nz], 1, &k, reach);
            v = convolve_axis(&v, [nx, ny, nz], 2, &k, reach);
            v.iter().map(|x| x / total).collect::<Vec<f64>>()
        }
        LatticeKind::Bcc => {
            // Within a slice: the whole-offset version, for consumers of the
            // same parity, and the half-shifted one for the other parity.
            // An even slice's odd consumer sits a/2 further along x and y,
            // so it sees offsets (m - 1/2) a; an odd slice's even consumer
            // sees (m + 1/2) a.
            let whole = kernel(0.0);
            let (minus, plus) = (kernel(-0.5), kernel(0.5));
            let slice = nx * ny;
            let filter_2d = |k: &[f64], z: usize| -> Vec<f64> {
                let s = &values[z * slice..(z + 1) * slice];
                let v = convolve_axis(s, [nx, ny, 1], 0, k, reach);
                convolve_axis(&v, [nx, ny, 1], 1, k, reach)
            };
            let same: Vec<Vec<f64>> = (0..nz).map(|z| filter_2d(&whole, z)).collect();
            let other: Vec<Vec<f64>> = (0..nz)
                .map(|z| filter_2d(if z % 2 == 0 { &minus } else { &plus }, z))
                .collect();
            // The weight over the infinite lattice: sum over the slice
            // offsets of g_z times the in-slice sums (the half-shifted sum is
            // the same for both signs).
            let s0: f64 = whole.iter().sum::<f64>().powi(2);
            let sh: f64 = plus.iter().sum::<f64>().powi(2);
            let zreach = 2 * reach;
            let total: f64 = (-zreach..=zreach)
                .map(|dk| g(dk as f64 * a / 2.0) * if dk % 2 == 0 { s0 } else { sh })
                .sum();
            let mut out = vec![0.0; values.len()];
            for z in 0..nz {
                let lo = (z as i64 - zreach).max(0) as usize;
                let hi = ((z as i64 + zreach) as usize).min(nz - 1);
                let dst = &mut out[z * slice..(z + 1) * slice];
                for zz in lo..=hi {
                    let w = g((zz as f64 - z as f64) * a / 2.0) / total;
                    let src = if (zz + z) % 2 == 0 {
                        &same[zz]
                    } else {
                        &other[zz]
                    };
                    for (o, s) in dst.iter_mut().zip(src) {
                        *o += w * s;
                    }
                }
            }
            out
        }
    };
    Ok(out.iter().map(|&v| v as f32).collect())
}

/// `out[i] = sum_m k[m + r] v[i + m]` along one axis of an x-fastest
/// `dims` array, 0 beyond its ends.
fn convolve_axis(v: &[f64], dims: [usize; 3], axis: usize, k: &[f64], r: i64) -> Vec<f64> {
    let stride = [1, dims[0], dims[0] * dims[1]][axis];
    let n = dims[axis] as i64;
    let mut out = vec![0.0; v.len()];
    for (i, o) in out.iter_mut().enumerate() {
        let along = ((i / stride) % dims[axis]) as i64;
        let lo = (-r).max(-along);
        let hi = r.min(n - 1 - along);
        let base = i as i64 - along * stride as i64;
        *o = (lo..=hi)
            .map(|m| k[(m + r) as usize] * v[(base + (along + m) * stride as i64) as usize])
            .sum();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The filter by its definition: every pair of stored points, with the
    /// weight over a lattice far larger than the kernel for W.
    fn brute_force(lattice: &Lattice, volume: &[f32], fwhm: f64) -> Vec<f64> {
        let sigma = fwhm / (8.0 * std::f64::consts::LN_2).sqrt();
        let g = |p: [f64; 3], q: [f64; 3]| {
            let d2: f64 = (0..3).map(|c| (p[c] - q[c]).powi(2)).sum();
            (-d2 / (2.0 * sigma * sigma)).exp()
        };
        let big = Lattice::centred(lattice.kind, [40, 40, 80], lattice.spacing).unwrap();
        let centre = big.position(big.texel(big.index([20, 20, 40])));
        let total: f64 = (0..big.len())
            .map(|j| g(centre, big.position(big.texel(j))))
            .sum();
        (0..lattice.len())
            .map(|i| {
                let p = lattice.position(lattice.texel(i));
                (0..lattice.len())
                    .map(|j| g(p, lattice.position(lattice.texel(j))) * f64::from(volume[j]))
                    .sum::<f64>()
                    / total
            })
            .collect()
    }

    #[test]
    fn the_passes_equal_the_sum_over_every_pair_on_both_lattices() {
        for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
            let l = Lattice::centred(kind, [7, 6, 10], 0.2).unwrap();
            let volume: Vec<f32> = (0..l.len())
                .map(|j| ((j * 7919) % 13) as f32 / 13.0)
                .collect();
            for fwhm in [0.15, 0.5] {
                let fast = gaussian(&l, &volume, fwhm).unwrap();
                let slow = brute_force(&l, &volume, fwhm);
                for (j, (a, b)) in fast.iter().zip(&slow).enumerate() {
                    assert!(
                        (f64::from(*a) - b).abs() < 2e-6,
                        "{kind:?} fwhm {fwhm} point {j}: {a} vs {b}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_constant_stays_constant_inside_and_bad_widths_are_refused() {
        for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
            let l = Lattice::centred(kind, [24, 24, 48], 0.1).unwrap();
            let f = gaussian(&l, &vec![2.0; l.len()], 0.2).unwrap();
            let centre = f[l.index([12, 12, 24])];
            assert!((centre - 2.0).abs() < 1e-6, "{kind:?}: {centre}");
            // On a face, the half of the kernel beyond it falls outside
            // (a little under half: the points on the face count whole).
            let face = f[l.index([0, 12, 24])];
            assert!(face > 1.0 && face < 1.6, "{kind:?}: {face}");
        }
        let l = Lattice::centred(LatticeKind::Cc, [4, 4, 4], 0.1).unwrap();
        for bad in [0.0, -1.0, f64::NAN] {
            let e = gaussian(&l, &[0.0; 64], bad).unwrap_err().to_string();
            assert!(e.contains("FWHM"), "{e}");
        }
        assert!(gaussian(&l, &[0.0; 3], 0.1).is_err());
    }
}
