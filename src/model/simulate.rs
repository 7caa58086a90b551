//! Simulated emission data (DESIGN section 7): Poisson noise at a given
//! count scale or a target PSNR, reproducible from a seed.
//!
//! The noisy datum is `Poisson(n p) / n`, so its mean is `p` and its
//! variance `p / n`. PSNR is `20 log10(max p / RMSE(noisy - p))` over the
//! whole projection set (the paper's noise sets are 32.9 dB and 22.9 dB).

use anyhow::{ensure, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson};

/// Largest expected count of one datum: beyond it f64 Poisson sampling and
/// the f32 data lose their meaning.
pub const MAX_MEAN_COUNT: f64 = 1e12;

/// A stream of values uniform in [0, 1) from `seed`.
pub fn uniform_stream(seed: u64) -> impl FnMut() -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = rand_distr::Uniform::new(0.0, 1.0).expect("0 < 1");
    move || d.sample(&mut rng)
}

/// `n` values uniform in `[lo, hi)` from `seed` (test vectors, dot-product
/// checks).
pub fn uniform_values(n: usize, lo: f32, hi: f32, seed: u64) -> Vec<f32> {
    let mut u = uniform_stream(seed);
    (0..n).map(|_| lo + (hi - lo) * u() as f32).collect()
}

/// PSNR (dB) of `noisy` against `clean`; infinite when they are equal.
pub fn psnr(clean: &[f64], noisy: &[f64]) -> f64 {
    let max = clean.iter().copied().fold(0.0, f64::max);
    let mse = clean
        .iter()
        .zip(noisy)
        .map(|(c, n)| (c - n).powi(2))
        .sum::<f64>()
        / clean.len() as f64;
    20.0 * (max / mse.sqrt()).log10()
}

/// `Poisson(n p) / n` for every datum, from `seed`.
pub fn poisson_noise(clean: &[f64], n: f64, seed: u64) -> Result<Vec<f64>> {
    ensure!(
        n.is_finite() && n > 0.0,
        "the count scale n must be positive and finite, got {n}"
    );
    let max = clean.iter().copied().fold(0.0, f64::max);
    ensure!(
        n * max <= MAX_MEAN_COUNT,
        "count scale n = {n:.3e} gives a largest expected count of {:.3e}, beyond the limit {MAX_MEAN_COUNT:.0e}",
        n * max
    );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    clean
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            ensure!(
                p.is_finite() && p >= 0.0,
                "clean datum {i} = {p} cannot carry Poisson noise"
            );
            if p == 0.0 {
                return Ok(0.0);
            }
            let d = Poisson::new(n * p).map_err(|e| anyhow::anyhow!("Poisson({}): {e}", n * p))?;
            Ok(d.sample(&mut rng) / n)
        })
        .collect()
}

/// Noise at a target PSNR: the count scale `n` and the noisy data, and the
/// PSNR realised. `n` starts from `E[MSE] = mean(p) / n` and is refined on
/// the realised noise (same seed) until it is within 0.01 dB of the target.
pub fn noise_for_psnr(clean: &[f64], target_db: f64, seed: u64) -> Result<(f64, Vec<f64>, f64)> {
    ensure!(
        target_db.is_finite(),
        "target PSNR must be a finite number of dB, got {target_db}"
    );
    let max = clean.iter().copied().fold(0.0, f64::max);
    let mean = clean.iter().sum::<f64>() / clean.len().max(1) as f64;
    ensure!(
        max > 0.0,
        "the projections are all zero: no Poisson noise level has a PSNR"
    );
    let target_mse = (max / 10f64.powf(target_db / 20.0)).powi(2);
    let mut n = mean / target_mse;
    ensure!(
        n * max <= MAX_MEAN_COUNT,
        "a PSNR of {target_db} dB needs a count scale of {n:.3e}, a largest expected count of \
         {:.3e}, beyond the limit {MAX_MEAN_COUNT:.0e}; ask for a lower PSNR",
        n * max
    );
    // Below about one expected count in the brightest datum the data are
    // mostly zeros and the PSNR is no longer governed by n.
    ensure!(
        n * max >= 1.0,
        "a PSNR of {target_db} dB needs fewer than one expected count in the brightest datum \
         (n max p = {:.3e}); ask for a higher PSNR",
        n * max
    );
    let mut best = (n, poisson_noise(clean, n, seed)?);
    let mut realised = psnr(clean, &best.1);
    for _ in 0..12 {
        if (realised - target_db).abs() < 0.01 {
            break;
        }
        // MSE scales as 1/n: correct by the realised error.
        n *= 10f64.powf((target_db - realised) / 10.0);
        let noisy = poisson_noise(clean, n, seed)?;
        let r = psnr(clean, &noisy);
        if (r - target_db).abs() < (realised - target_db).abs() {
            best = (n, noisy);
            realised = r;
        }
    }
    Ok((best.0, best.1, realised))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poisson_mean_and_variance_match_theory() {
        for &(p, n) in &[(0.7, 3.0), (2.0, 50.0), (1.5, 4000.0)] {
            let m = 200_000;
            let data = poisson_noise(&vec![p; m], n, 9).unwrap();
            let mean = data.iter().sum::<f64>() / m as f64;
            let var = data.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (m - 1) as f64;
            // Five standard errors: sqrt(var/m) for the mean; for the sample
            // variance var sqrt(2/(m-1) + kurtosis/m), a Poisson(l) excess
            // kurtosis being 1/l.
            let theory_var = p / n;
            let lambda = n * p;
            let se_var = theory_var * (2.0 / (m - 1) as f64 + 1.0 / (lambda * m as f64)).sqrt();
            assert!(
                (mean - p).abs() < 5.0 * (theory_var / m as f64).sqrt(),
                "mean {mean} vs {p}"
            );
            assert!(
                (var - theory_var).abs() < 5.0 * se_var,
                "variance {var} vs {theory_var} at n p = {}",
                n * p
            );
            // Every datum is a count divided by n.
            assert!(data
                .iter()
                .all(|d| ((d * n) - (d * n).round()).abs() < 1e-6));
        }
    }

    #[test]
    fn target_psnr_is_reached() {
        let clean: Vec<f64> = (0..20_000)
            .map(|i| 1.0 + ((i as f64) * 0.01).sin())
            .collect();
        for target in [32.9, 22.9] {
            let (n, noisy, realised) = noise_for_psnr(&clean, target, 1).unwrap();
            assert!(
                (realised - target).abs() <= 0.1,
                "target {target}, realised {realised}"
            );
            assert!((psnr(&clean, &noisy) - realised).abs() < 1e-12);
            assert!(n > 0.0);
        }
    }

    #[test]
    fn same_seed_same_noise() {
        let clean = vec![1.0; 100];
        assert_eq!(
            poisson_noise(&clean, 10.0, 5).unwrap(),
            poisson_noise(&clean, 10.0, 5).unwrap()
        );
        assert_ne!(
            poisson_noise(&clean, 10.0, 5).unwrap(),
            poisson_noise(&clean, 10.0, 6).unwrap()
        );
    }

    #[test]
    fn impossible_targets_are_refused() {
        let clean = vec![1.0; 100];
        for (target, expect) in [
            (f64::NAN, "finite"),
            (400.0, "beyond the limit"),
            (-30.0, "fewer than one expected count"),
        ] {
            let e = noise_for_psnr(&clean, target, 1).unwrap_err().to_string();
            assert!(e.contains(expect), "{target}: {e}");
        }
        let e = noise_for_psnr(&[0.0; 10], 30.0, 1).unwrap_err().to_string();
        assert!(e.contains("all zero"), "{e}");
        assert!(poisson_noise(&clean, -1.0, 1).is_err());
    }
}
