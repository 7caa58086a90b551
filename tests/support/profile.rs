//! A view's detector profile along u and its spread, for the tests of the
//! blurs (the PSF, the collimator response).

use vkem::model::geometry::ParallelBeam;

/// View `view`'s projection (`[M][Nv][Nu]`) summed over its rows: the
/// variance along u of that profile, and its total.
pub fn u_variance(projections: &[f64], geometry: &ParallelBeam, view: usize) -> (f64, f64) {
    let (nu, nv) = (geometry.nu as usize, geometry.nv as usize);
    let mut profile = vec![0.0; nu];
    for v in 0..nv {
        for (a, w) in profile.iter_mut().enumerate() {
            *w += projections[(view * nv + v) * nu + a];
        }
    }
    let u = |a: usize| geometry.u(a as u32);
    let total: f64 = profile.iter().sum();
    let mean = profile
        .iter()
        .enumerate()
        .map(|(a, w)| w * u(a))
        .sum::<f64>()
        / total;
    let variance = profile
        .iter()
        .enumerate()
        .map(|(a, w)| w * (u(a) - mean).powi(2))
        .sum::<f64>()
        / total;
    (variance, total)
}
