//! Figures of merit against a ground truth (RMSE, PSNR, the region's
//! variance) from the sums the metrics pass computes, their f64 host oracle,
//! and the data scale MLEM works in.

/// The ground truth's figures of merit for one estimate.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Figures {
    pub rmse: f64,
    pub psnr_db: f64,
    /// Sample variance of the estimate in the region (its truth is constant there).
    pub region_variance: Option<f64>,
    /// RMSE over the region only (away from the edges that dominate `rmse`).
    pub region_rmse: Option<f64>,
}

/// RMSE, PSNR and region variance from the sums the metrics pass computes:
/// sum of squared errors over `n` points, largest truth value, region size,
/// and the sum and sum of squares of the error over the region.
pub(crate) fn figures_from_sums(
    sq: f64,
    n: f64,
    max: f64,
    inside: u64,
    rsum: f64,
    rsq: f64,
) -> Figures {
    let rmse = (sq / n).sqrt();
    let region_variance = (inside >= 2).then(|| {
        let m = inside as f64;
        ((rsq - rsum * rsum / m) / (m - 1.0)).max(0.0)
    });
    Figures {
        rmse,
        psnr_db: 20.0 * (max / rmse).log10(),
        region_variance,
        region_rmse: (inside >= 1).then(|| (rsq / inside as f64).sqrt()),
    }
}

/// The figures of merit computed on the host (f64): the oracle of the
/// metrics pass and the figures of the start estimate.
pub fn host_figures(volume: &[f32], truth: &[f32], region: Option<&[f32]>) -> Figures {
    let mut sums = [0.0f64; 3];
    let mut inside = 0u64;
    for (i, (&l, &t)) in volume.iter().zip(truth).enumerate() {
        let d = f64::from(l) - f64::from(t);
        sums[0] += d * d;
        if region.is_some_and(|r| r[i] > 0.0) {
            inside += 1;
            sums[1] += d;
            sums[2] += d * d;
        }
    }
    let max = truth.iter().fold(0.0f32, |m, &v| m.max(v));
    figures_from_sums(
        sums[0],
        volume.len() as f64,
        f64::from(max),
        inside,
        sums[1],
        sums[2],
    )
}

/// The power of two nearest the mean of the positive values (1 when there
/// are none): dividing by it is exact in f32.
pub fn data_scale(measured: &[f32]) -> f32 {
    let (sum, n) = data_sum(measured);
    data_scale_of(&sum, n)
}

/// The exact sum and the count of the positive values of (a share of) the
/// data, for [`data_scale_of`]: shares of a split problem add to the
/// whole data's.
pub fn data_sum(measured: &[f32]) -> (super::ExactSum, u64) {
    let mut sum = super::ExactSum::default();
    let mut n = 0u64;
    for &v in measured.iter().filter(|&&v| v > 0.0) {
        sum.add(f64::from(v));
        n += 1;
    }
    (sum, n)
}

/// [`data_scale`] from the exact sum and count of the positive values.
pub fn data_scale_of(sum: &super::ExactSum, n: u64) -> f32 {
    if n == 0 {
        return 1.0;
    }
    let exponent = (sum.value() / n as f64).log2().round().clamp(-120.0, 120.0);
    2f32.powi(exponent as i32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_by_hand() {
        // Errors (1, -1, 2, 0): MSE 6/4, RMSE sqrt(1.5); max truth 4.
        let truth = [1.0, 2.0, 3.0, 4.0];
        let volume = [2.0, 1.0, 5.0, 4.0];
        let region = [0.0, 1.0, 1.0, 1.0];
        let f = host_figures(&volume, &truth, Some(&region));
        assert!((f.rmse - 1.5f64.sqrt()).abs() < 1e-15);
        assert!((f.psnr_db - 20.0 * (4.0 / 1.5f64.sqrt()).log10()).abs() < 1e-12);
        // Region errors (-1, 2, 0): mean 1/3, sample variance ((16 + 25 + 1) / 9) / 2 = 7/3.
        assert!((f.region_variance.unwrap() - 7.0 / 3.0).abs() < 1e-12);
        assert!((f.region_rmse.unwrap() - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert_eq!(host_figures(&volume, &truth, None).region_variance, None);
        // One point is no variance.
        let one = [0.0, 0.0, 1.0, 0.0];
        assert_eq!(
            host_figures(&volume, &truth, Some(&one)).region_variance,
            None
        );
    }
}
