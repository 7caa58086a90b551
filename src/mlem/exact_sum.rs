//! Sums that do not depend on their order or grouping: the global sums
//! where slabs meet (the data's mean, the count-matched start, the
//! log-likelihood), so that a problem split over slabs, devices or
//! machines adds its shares to the same bits as the whole problem.
//!
//! [`ExactSum`] keeps the exact sum of the f64 values added as a short
//! list of non-overlapping f64 partials (Shewchuk's adaptive-precision
//! expansion, the algorithm behind Python's `math.fsum`) and rounds it
//! once, correctly, when read. Two sums of any parts of the same values,
//! merged in any order, give the same value to the bit.

use anyhow::{ensure, Result};

/// The exact sum of finite f64 values, correctly rounded when read.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExactSum {
    /// Non-overlapping partials, increasing in magnitude; their exact sum
    /// is the sum of everything added.
    partials: Vec<f64>,
}

impl ExactSum {
    /// Adds `x` (finite) exactly.
    pub fn add(&mut self, mut x: f64) {
        debug_assert!(x.is_finite());
        let mut kept = 0;
        for j in 0..self.partials.len() {
            let mut y = self.partials[j];
            if x.abs() < y.abs() {
                std::mem::swap(&mut x, &mut y);
            }
            // hi + lo == x + y exactly (Fast2Sum, |x| >= |y|).
            let hi = x + y;
            let lo = y - (hi - x);
            if lo != 0.0 {
                self.partials[kept] = lo;
                kept += 1;
            }
            x = hi;
        }
        self.partials.truncate(kept);
        self.partials.push(x);
    }

    /// Adds every value of another sum exactly.
    pub fn merge(&mut self, other: &ExactSum) {
        for &p in &other.partials {
            self.add(p);
        }
    }

    /// The sum, rounded once to the nearest f64 (ties to even).
    pub fn value(&self) -> f64 {
        let p = &self.partials;
        let Some(&top) = p.last() else {
            return 0.0;
        };
        let mut n = p.len() - 1;
        let mut hi = top;
        let mut lo = 0.0;
        while n > 0 {
            let x = hi;
            n -= 1;
            let y = p[n];
            hi = x + y;
            lo = y - (hi - x);
            if lo != 0.0 {
                break;
            }
        }
        // Half-way cases: the partials below decide the direction of the
        // rounding that `hi + lo` made.
        if n > 0 && ((lo < 0.0 && p[n - 1] < 0.0) || (lo > 0.0 && p[n - 1] > 0.0)) {
            let y = lo * 2.0;
            let x = hi + y;
            if y == x - hi {
                hi = x;
            }
        }
        hi
    }

    /// The partials, to carry the sum to another process exactly.
    pub fn partials(&self) -> &[f64] {
        &self.partials
    }

    /// A sum from [`ExactSum::partials`] of another (checked finite).
    pub fn from_partials(partials: &[f64]) -> Result<ExactSum> {
        let mut s = ExactSum::default();
        for &p in partials {
            ensure!(p.is_finite(), "a partial sum {p} is not finite");
            s.add(p);
        }
        Ok(s)
    }
}

impl FromIterator<f64> for ExactSum {
    fn from_iter<I: IntoIterator<Item = f64>>(values: I) -> Self {
        let mut s = ExactSum::default();
        for v in values {
            s.add(v);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values m 2^e with 24-bit m and e in [-30, 30]: their exact sum is
    /// an integer in units of 2^-54, which i128 holds.
    fn values(seed: u64, n: usize) -> Vec<f64> {
        let mut state = seed;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            state >> 33
        };
        (0..n)
            .map(|_| {
                let m = (next() % (1 << 24)) as f64;
                let e = (next() % 61) as i32 - 30;
                let sign = if next() % 3 == 0 { -1.0 } else { 1.0 };
                sign * m * 2f64.powi(e)
            })
            .collect()
    }

    fn brute(values: &[f64]) -> f64 {
        let units: i128 = values.iter().map(|&v| (v * 2f64.powi(54)) as i128).sum();
        // i128 to f64 rounds to nearest, ties to even; the scaling is exact.
        units as f64 * 2f64.powi(-54)
    }

    #[test]
    fn the_sum_is_the_exact_sum_rounded_once() {
        for seed in 1..40 {
            let v = values(seed, 2000);
            let exact: ExactSum = v.iter().copied().collect();
            assert_eq!(exact.value().to_bits(), brute(&v).to_bits(), "seed {seed}");
        }
        // Where a plain f64 sum loses everything.
        let s: ExactSum = [1e16, 1.0, -1e16].into_iter().collect();
        assert_eq!(s.value(), 1.0);
        let s: ExactSum = [1.0, 1e100, 1.0, -1e100].into_iter().collect();
        assert_eq!(s.value(), 2.0);
        assert_eq!(ExactSum::default().value(), 0.0);
    }

    #[test]
    fn parts_merged_in_any_order_give_the_same_bits() {
        let v = values(7, 3001);
        let whole: ExactSum = v.iter().copied().collect();
        for parts in [2, 3, 7, 50] {
            let chunk = v.len().div_ceil(parts);
            let shares: Vec<ExactSum> = v
                .chunks(chunk)
                .map(|c| c.iter().copied().collect())
                .collect();
            let mut backwards = ExactSum::default();
            for s in shares.iter().rev() {
                let carried = ExactSum::from_partials(s.partials()).unwrap();
                backwards.merge(&carried);
            }
            assert_eq!(backwards.value().to_bits(), whole.value().to_bits());
        }
        assert!(ExactSum::from_partials(&[1.0, f64::NAN]).is_err());
    }
}
