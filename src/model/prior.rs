//! Priors for MAP reconstruction, their value and gradient (DESIGN's
//! penalised objective `L(l) - beta R(l)`), in f64: the oracle of the
//! device's prior pass, and of the finite-difference and NumPy checks.
//!
//! `R(l) = 1/2 sum_j sum_{k in N(j)} w_jk phi(l_j, l_k)` over the stored
//! lattice points (a neighbour outside the stored lattice is none: no
//! boundary term), with
//! - quadratic: `phi(a, b) = (a - b)^2 / 2`;
//! - relative difference (Nuyts et al. 2002), with `gamma >= 0` and
//!   `epsilon >= 0`: `phi(a, b) = (a - b)^2 / (a + b + gamma |a - b| +
//!   epsilon)`, 0 where `a = b` (also where the denominator is 0).
//!
//! The neighbourhoods are each lattice's natural ones: on CC the 26
//! points of the 3 x 3 x 3 cube (6 at h, 12 at sqrt 2 h, 8 at sqrt 3 h),
//! on BCC the 14 of the Voronoi cell's faces (8 of the other sub-lattice
//! at sqrt 3 a / 2, 6 of its own at a). The weights are inverse distance
//! relative to the nearest: `w = d_min / d` (1 for the nearest on both).

use crate::model::lattice::{Lattice, LatticeKind};
use anyhow::{ensure, Result};

/// Which penalty.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PriorKind {
    Quadratic,
    RelativeDifference { gamma: f64, epsilon: f64 },
}

/// A penalty and its strength.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prior {
    pub kind: PriorKind,
    pub beta: f64,
}

impl Prior {
    /// Checks the parameters; the message names the one out of range.
    pub fn new(kind: PriorKind, beta: f64) -> Result<Prior> {
        ensure!(
            beta.is_finite() && beta >= 0.0,
            "beta = {beta}: must be finite and non-negative"
        );
        if let PriorKind::RelativeDifference { gamma, epsilon } = kind {
            ensure!(
                gamma.is_finite() && gamma >= 0.0,
                "gamma = {gamma}: must be finite and non-negative"
            );
            ensure!(
                epsilon.is_finite() && epsilon >= 0.0,
                "epsilon = {epsilon}: must be finite and non-negative"
            );
        }
        Ok(Prior { kind, beta })
    }

    /// `phi(a, b)`.
    pub fn potential(&self, a: f64, b: f64) -> f64 {
        let d = a - b;
        match self.kind {
            PriorKind::Quadratic => 0.5 * d * d,
            PriorKind::RelativeDifference { gamma, epsilon } => {
                let den = a + b + gamma * d.abs() + epsilon;
                if d == 0.0 || den <= 0.0 {
                    0.0
                } else {
                    d * (d / den)
                }
            }
        }
    }

    /// `d phi(a, b) / d a`.
    pub fn potential_slope(&self, a: f64, b: f64) -> f64 {
        let d = a - b;
        match self.kind {
            PriorKind::Quadratic => d,
            PriorKind::RelativeDifference { gamma, epsilon } => {
                let den = a + b + gamma * d.abs() + epsilon;
                if d == 0.0 || den <= 0.0 {
                    0.0
                } else {
                    // (2 d D - d^2 (1 + gamma sign d)) / D^2 through r = d / D,
                    // |r| <= 1 for a, b >= 0 (no underflow to 0 / 0; the
                    // shader's form, glsl/prior.comp).
                    let r = d / den;
                    r * (2.0 - r * (1.0 + gamma * d.signum()))
                }
            }
        }
    }
}

/// BSREM's relaxation (De Pierro and Yamagishi 2001; Ahn and Fessler 2003):
/// full iteration k (from 0) steps by `initial / (1 + decay k)`, a
/// sequence that goes to 0 and whose sum diverges, as convergence asks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Relaxation {
    pub initial: f64,
    pub decay: f64,
}

impl Relaxation {
    /// Checks the parameters; the message names the one out of range.
    pub fn new(initial: f64, decay: f64) -> Result<Relaxation> {
        ensure!(
            initial.is_finite() && initial > 0.0 && initial <= 1.0,
            "relaxation = {initial}: must be in (0, 1]"
        );
        ensure!(
            decay.is_finite() && decay >= 0.0,
            "relaxation decay = {decay}: must be finite and non-negative"
        );
        Ok(Relaxation { initial, decay })
    }

    /// The step of full iteration `k` (0-based).
    pub fn at(&self, k: u32) -> f64 {
        self.initial / (1.0 + self.decay * f64::from(k))
    }
}

/// The neighbours of stored texel `t` on `lattice` that are stored: their
/// texel indices and weights `d_min / d`.
pub fn neighbours(lattice: &Lattice, t: [u32; 3]) -> Vec<(usize, f64)> {
    let dims = lattice.dims.map(i64::from);
    let [i, j, k] = t.map(i64::from);
    let mut out = Vec::with_capacity(26);
    let mut push = |x: i64, y: i64, z: i64, w: f64| {
        if (0..dims[0]).contains(&x) && (0..dims[1]).contains(&y) && (0..dims[2]).contains(&z) {
            out.push((lattice.index([x as u32, y as u32, z as u32]), w));
        }
    };
    match lattice.kind {
        LatticeKind::Cc => {
            for dz in -1..=1i64 {
                for dy in -1..=1i64 {
                    for dx in -1..=1i64 {
                        let n = dx * dx + dy * dy + dz * dz;
                        if n > 0 {
                            push(i + dx, j + dy, k + dz, 1.0 / (n as f64).sqrt());
                        }
                    }
                }
            }
        }
        LatticeKind::Bcc => {
            // Storage slice k holds the even sub-lattice (k even, at whole
            // cell positions) or the odd one (k odd, shifted by a/2 along
            // x and y): the 8 nearest are the other sub-lattice's in the
            // slices k +- 1, at x (and y) i - 1, i (even) or i, i + 1 (odd).
            let shift = if k & 1 == 0 { -1 } else { 0 };
            for dz in [-1i64, 1] {
                for dy in [0i64, 1] {
                    for dx in [0i64, 1] {
                        push(i + dx + shift, j + dy + shift, k + dz, 1.0);
                    }
                }
            }
            // The 6 second neighbours, of its own sub-lattice, a away.
            let w = 3f64.sqrt() / 2.0;
            for (dx, dy, dz) in [
                (1, 0, 0),
                (-1, 0, 0),
                (0, 1, 0),
                (0, -1, 0),
                (0, 0, 2),
                (0, 0, -2),
            ] {
                push(i + dx, j + dy, k + dz, w);
            }
        }
    }
    out
}

/// `R(l)`.
pub fn value(prior: &Prior, lattice: &Lattice, l: &[f64]) -> f64 {
    let mut sum = 0.0;
    for (j, &lj) in l.iter().enumerate() {
        for (k, w) in neighbours(lattice, lattice.texel(j)) {
            sum += w * prior.potential(lj, l[k]);
        }
    }
    0.5 * sum
}

/// `grad R(l)`, per stored point: `sum_k w_jk phi_a(l_j, l_k)` (phi is
/// symmetric, so each pair's two terms of the double sum give this).
pub fn gradient(prior: &Prior, lattice: &Lattice, l: &[f64]) -> Vec<f64> {
    (0..l.len())
        .map(|j| {
            neighbours(lattice, lattice.texel(j))
                .iter()
                .map(|&(k, w)| w * prior.potential_slope(l[j], l[k]))
                .sum()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lattices() -> [Lattice; 2] {
        [
            Lattice::centred(LatticeKind::Cc, [5, 4, 6], 0.3).unwrap(),
            Lattice::centred(LatticeKind::Bcc, [4, 5, 8], 0.35).unwrap(),
        ]
    }

    #[test]
    fn neighbours_are_the_lattice_s_nearest_points_at_their_distances() {
        for lattice in lattices() {
            // By brute force over every stored point: those within the
            // neighbourhood's radius (sqrt 3 h on CC, a on BCC).
            let (radius, nearest) = match lattice.kind {
                LatticeKind::Cc => (3f64.sqrt(), 1.0),
                LatticeKind::Bcc => (1.0, 3f64.sqrt() / 2.0),
            };
            let s = lattice.spacing;
            for j in 0..lattice.len() {
                let p = lattice.position(lattice.texel(j));
                let mut expect: Vec<(usize, f64)> = (0..lattice.len())
                    .filter_map(|k| {
                        let q = lattice.position(lattice.texel(k));
                        let d =
                            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
                                .sqrt();
                        (k != j && d <= radius * s * (1.0 + 1e-9)).then_some((k, nearest * s / d))
                    })
                    .collect();
                let mut got = neighbours(&lattice, lattice.texel(j));
                expect.sort_by_key(|e| e.0);
                got.sort_by_key(|e| e.0);
                assert_eq!(got.len(), expect.len(), "{:?} point {j}", lattice.kind);
                for (g, e) in got.iter().zip(&expect) {
                    assert_eq!(g.0, e.0);
                    assert!((g.1 - e.1).abs() < 1e-12, "{g:?} {e:?}");
                }
            }
        }
        // An interior point has the whole neighbourhood.
        let [cc, bcc] = lattices();
        assert_eq!(neighbours(&cc, [2, 2, 2]).len(), 26);
        assert_eq!(neighbours(&bcc, [2, 2, 4]).len(), 14);
        assert_eq!(neighbours(&bcc, [2, 2, 3]).len(), 14);
    }

    #[test]
    fn gradients_equal_central_differences_of_the_value() {
        let priors = [
            Prior::new(PriorKind::Quadratic, 1.0).unwrap(),
            Prior::new(
                PriorKind::RelativeDifference {
                    gamma: 2.0,
                    epsilon: 0.01,
                },
                1.0,
            )
            .unwrap(),
            Prior::new(
                PriorKind::RelativeDifference {
                    gamma: 0.0,
                    epsilon: 0.1,
                },
                1.0,
            )
            .unwrap(),
        ];
        for lattice in lattices() {
            let mut seed = 7u64;
            let l: Vec<f64> = (0..lattice.len())
                .map(|_| {
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    0.1 + (seed >> 11) as f64 / (1u64 << 53) as f64
                })
                .collect();
            for prior in &priors {
                let g = gradient(prior, &lattice, &l);
                for j in (0..lattice.len()).step_by(7) {
                    let h = 1e-6;
                    let mut up = l.clone();
                    let mut down = l.clone();
                    up[j] += h;
                    down[j] -= h;
                    let fd =
                        (value(prior, &lattice, &up) - value(prior, &lattice, &down)) / (2.0 * h);
                    assert!(
                        (fd - g[j]).abs() <= 1e-6 * (1.0 + g[j].abs()),
                        "{:?} {:?} point {j}: gradient {} vs difference {fd}",
                        lattice.kind,
                        prior.kind,
                        g[j]
                    );
                }
            }
        }
    }

    #[test]
    fn a_constant_image_costs_nothing_and_bad_parameters_are_named() {
        let [cc, bcc] = lattices();
        let rdp = Prior::new(
            PriorKind::RelativeDifference {
                gamma: 1.0,
                epsilon: 0.0,
            },
            2.0,
        )
        .unwrap();
        for lattice in [cc, bcc] {
            for c in [0.0, 3.5] {
                let l = vec![c; lattice.len()];
                assert_eq!(value(&rdp, &lattice, &l), 0.0);
                assert!(gradient(&rdp, &lattice, &l).iter().all(|&g| g == 0.0));
            }
        }
        let e = Prior::new(PriorKind::Quadratic, -1.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("beta = -1"), "{e}");
        let e = Prior::new(
            PriorKind::RelativeDifference {
                gamma: 1.0,
                epsilon: f64::NAN,
            },
            1.0,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("epsilon = NaN"), "{e}");
    }
}
