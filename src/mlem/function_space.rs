//! Errors that do not depend on the lattice (issue 13): each
//! reconstruction judged as the function it stands for, Σ_j l_j φ_j with
//! the kernel it used (the Voronoi cell's indicator for nearest
//! neighbour), against the continuous phantom, on one grid that is the
//! same for every lattice; and the same after both are smoothed by one
//! Gaussian (the error at the scale a lattice of that density can
//! represent). Plus the contrast recovery and background noise of
//! emission tomography's standard figure.
//!
//! The integrals are sums over a grid of cubes, one stratified point per
//! cube (the smoothed one at the cubes' centres); the grid is
//! refined (its spacing halved) until the figure changes by less than the
//! asked tolerance, and the last change is reported with it, as the bound
//! on its estimation error.

use crate::model::lattice::Lattice;

/// A box `[lo, hi]` in world coordinates.
pub type WorldBox = ([f64; 3], [f64; 3]);

/// A figure estimated on successively finer grids.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    pub value: f64,
    /// The grid spacing of the last evaluation.
    pub grid_spacing: f64,
    /// `|last - previous| / |last|`: the estimate's stated error bound
    /// (infinite when only one grid was evaluated).
    pub change: f64,
}

/// The nearest-neighbour function of `volume` on `lattice` at world
/// position `x`: the value of the point whose Voronoi cell holds `x` (0
/// where that point is not stored), found as the engine finds it (f32).
pub fn nearest_neighbour_value(lattice: &Lattice, volume: &[f32], x: [f64; 3]) -> f64 {
    let inv = 1.0 / lattice.spacing;
    let q = [0, 1, 2].map(|c| ((x[c] - lattice.origin[c]) * inv) as f32);
    lattice
        .nearest_texel(q)
        .map_or(0.0, |t| f64::from(volume[lattice.index(t)]))
}

/// Cube counts and sides that tile `b` with cubes of side about `h`.
fn tiling(b: &WorldBox, h: f64) -> ([usize; 3], [f64; 3]) {
    let n = [0, 1, 2].map(|c| (((b.1[c] - b.0[c]) / h).ceil() as usize).max(1));
    let side = [0, 1, 2].map(|c| (b.1[c] - b.0[c]) / n[c] as f64);
    (n, side)
}

/// `f - g` at one point in each cube of side about `h` tiling `b`, x
/// fastest. `jittered`: a point drawn uniformly in the cube from a hash
/// of its index (stratified sampling; the same points for every lattice),
/// which unlike the cubes' centres does not line up with one lattice's
/// cell faces, so no lattice's edges are resolved better than another's.
/// Otherwise the centres: a regular grid, for the convolution.
fn difference_field(
    b: &WorldBox,
    h: f64,
    jittered: bool,
    f: &impl Fn([f64; 3]) -> f64,
    g: &impl Fn([f64; 3]) -> f64,
) -> ([usize; 3], [f64; 3], Vec<f64>) {
    let (n, side) = tiling(b, h);
    let mut out = Vec::with_capacity(n[0] * n[1] * n[2]);
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let cube = (i + n[0] * (j + n[1] * k)) as u64;
                let u = if jittered { jitter(cube) } else { [0.5; 3] };
                let x = [
                    b.0[0] + (i as f64 + u[0]) * side[0],
                    b.0[1] + (j as f64 + u[1]) * side[1],
                    b.0[2] + (k as f64 + u[2]) * side[2],
                ];
                out.push(f(x) - g(x));
            }
        }
    }
    (n, side, out)
}

/// Three numbers in [0, 1) from a cube's index (SplitMix64).
fn jitter(cube: u64) -> [f64; 3] {
    let mut state = cube.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5DEE_CE66_D1CE_4E5B;
    [0, 1, 2].map(|_| {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    })
}

/// The L2 distance of `f` and `g` over `b`, divided by the square root
/// of `b`'s volume (a root mean square), by stratified sampling of the
/// cubes of side about `h`.
pub fn rms_difference(
    b: &WorldBox,
    h: f64,
    f: &impl Fn([f64; 3]) -> f64,
    g: &impl Fn([f64; 3]) -> f64,
) -> f64 {
    let (_, _, d) = difference_field(b, h, true, f, g);
    (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt()
}

/// As [`rms_difference`], after both functions are convolved with the
/// Gaussian of standard deviation `sigma` (separable, truncated at 4
/// sigma and normalised on the grid; outside `b` both are taken as 0).
/// The convolution is linear, so the difference is smoothed.
pub fn smoothed_rms_difference(
    b: &WorldBox,
    h: f64,
    sigma: f64,
    f: &impl Fn([f64; 3]) -> f64,
    g: &impl Fn([f64; 3]) -> f64,
) -> f64 {
    // The cubes' centres: the smoothing needs a regular grid, and the
    // smoothed functions have no edges to alias.
    let (n, side, mut d) = difference_field(b, h, false, f, g);
    let mut line = Vec::new();
    for axis in 0..3 {
        let reach = (4.0 * sigma / side[axis]).ceil() as i64;
        let weights: Vec<f64> = (-reach..=reach)
            .map(|t| (-0.5 * (t as f64 * side[axis] / sigma).powi(2)).exp())
            .collect();
        let total: f64 = weights.iter().sum();
        let weights: Vec<f64> = weights.iter().map(|w| w / total).collect();
        let stride = match axis {
            0 => 1,
            1 => n[0],
            _ => n[0] * n[1],
        };
        let len = n[axis];
        let lines: Vec<usize> = (0..d.len()).filter(|&s| (s / stride) % len == 0).collect();
        for start in lines {
            line.clear();
            line.extend((0..len).map(|t| d[start + t * stride]));
            for t in 0..len {
                let mut acc = 0.0;
                for (w, &weight) in weights.iter().enumerate() {
                    let u = t as i64 + w as i64 - reach;
                    if (0..len as i64).contains(&u) {
                        acc += weight * line[u as usize];
                    }
                }
                d[start + t * stride] = acc;
            }
        }
    }
    (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt()
}

/// Evaluates `figure(h)` from `h0`, halving `h` until two successive
/// values differ by less than `tolerance` relative to the last, or the
/// next grid would pass `max_cubes` cubes of `b`.
pub fn refine(
    b: &WorldBox,
    h0: f64,
    tolerance: f64,
    max_cubes: usize,
    figure: impl Fn(f64) -> f64,
) -> Estimate {
    let cubes = |h: f64| tiling(b, h).0.iter().product::<usize>();
    let mut h = h0;
    let mut value = figure(h);
    let mut change = f64::INFINITY;
    while cubes(h / 2.0) <= max_cubes {
        h /= 2.0;
        let next = figure(h);
        change = if next == value {
            0.0
        } else {
            (next - value).abs() / next.abs().max(f64::MIN_POSITIVE)
        };
        value = next;
        if change < tolerance {
            break;
        }
    }
    Estimate {
        value,
        grid_spacing: h,
        change,
    }
}

/// The function-space RMSE of a nearest-neighbour reconstruction against
/// the phantom over `b`, and the same smoothed by a Gaussian of `sigma`,
/// each refined to `tolerance` from a grid of half the lattice spacing.
pub fn function_space_errors(
    lattice: &Lattice,
    volume: &[f32],
    density: &dyn Fn([f64; 3]) -> f64,
    b: &WorldBox,
    sigma: f64,
    tolerance: f64,
    max_cubes: usize,
) -> (Estimate, Estimate) {
    let f = |x: [f64; 3]| nearest_neighbour_value(lattice, volume, x);
    let g = density;
    let h0 = lattice.spacing / 2.0;
    let plain = refine(b, h0, tolerance, max_cubes, |h| {
        rms_difference(b, h, &f, &g)
    });
    let smooth = refine(b, h0.min(sigma / 2.0), tolerance, max_cubes, |h| {
        smoothed_rms_difference(b, h, sigma, &f, &g)
    });
    (plain, smooth)
}

/// Contrast recovery and background noise of one reconstruction on its
/// lattice points: the mean over the points inside `hot`, and the mean
/// and the spread over the points of the `background` mask (non-zero
/// inside), against the object's own values there. The spread is the
/// noise: in a homogeneous background the values' own standard deviation;
/// where the background is not homogeneous (a smooth object has no flat
/// region) the standard deviation of the difference from `reference`, the
/// same reconstruction of noiseless data at the same iteration, which
/// leaves the noise and removes the object's own variation and the bias.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContrastNoise {
    /// `(hot / background - 1) / (true hot / true background - 1)`: 1 when
    /// the contrast is fully recovered.
    pub contrast_recovery: f64,
    /// The background's standard deviation over its mean.
    pub background_relative_sd: f64,
    pub hot_points: usize,
    pub background_points: usize,
}

pub fn contrast_noise(
    lattice: &Lattice,
    volume: &[f32],
    density: &dyn Fn([f64; 3]) -> f64,
    hot: &dyn Fn([f64; 3]) -> bool,
    background: &[f32],
    reference: Option<&[f32]>,
) -> Option<ContrastNoise> {
    let (mut hot_sum, mut hot_true, mut hot_n) = (0.0, 0.0, 0usize);
    // Each background point's value and its noise-free counterpart.
    let mut bg = Vec::new();
    let mut bg_true = 0.0;
    for (j, &v) in volume.iter().enumerate() {
        let x = lattice.position(lattice.texel(j));
        if hot(x) {
            hot_sum += f64::from(v);
            hot_true += density(x);
            hot_n += 1;
        } else if background[j] != 0.0 {
            bg.push((f64::from(v), reference.map(|r| f64::from(r[j]))));
            bg_true += density(x);
        }
    }
    if hot_n == 0 || bg.len() < 2 {
        return None;
    }
    let n = bg.len() as f64;
    let bg_mean = bg.iter().map(|b| b.0).sum::<f64>() / n;
    // The fluctuation: about the mean, or about the noiseless value.
    let spread: Vec<f64> = bg.iter().map(|&(v, r)| r.map_or(v, |r| v - r)).collect();
    let spread_mean = spread.iter().sum::<f64>() / n;
    let bg_sd = (spread
        .iter()
        .map(|v| (v - spread_mean).powi(2))
        .sum::<f64>()
        / (n - 1.0))
        .sqrt();
    let (hot_mean, hot_true, bg_true) =
        (hot_sum / hot_n as f64, hot_true / hot_n as f64, bg_true / n);
    Some(ContrastNoise {
        contrast_recovery: (hot_mean / bg_mean - 1.0) / (hot_true / bg_true - 1.0),
        background_relative_sd: bg_sd / bg_mean,
        hot_points: hot_n,
        background_points: bg.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::lattice::LatticeKind;
    use crate::model::phantom::{Ellipsoid, Phantom};

    fn lattice(kind: LatticeKind) -> Lattice {
        Lattice::centred(kind, [8, 8, 16], 0.25).unwrap()
    }

    /// A box the stored points' cells cover whole (one spacing inside).
    fn interior(l: &Lattice) -> WorldBox {
        let (lo, hi) = l.support_box();
        let s = l.spacing;
        (lo.map(|v| v + s), hi.map(|v| v - s))
    }

    #[test]
    fn a_constant_volume_against_a_constant_phantom_has_no_error() {
        let constant = Phantom::single(Ellipsoid {
            semi_axes: [100.0; 3],
            centre: [0.0; 3],
            phi_degrees: 0.0,
            density: 2.5,
        });
        for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
            let l = lattice(kind);
            let volume = vec![2.5f32; l.len()];
            let b = interior(&l);
            let (plain, smooth) =
                function_space_errors(&l, &volume, &constant.density_fn(), &b, 0.25, 0.01, 1 << 20);
            assert_eq!(plain.value, 0.0, "{kind:?}");
            // Smoothing mixes in the zeros outside the box at its edges,
            // for both functions alike: their difference stays 0.
            assert_eq!(smooth.value, 0.0, "{kind:?}");
        }
    }

    #[test]
    fn a_single_cell_has_its_analytic_l2_norm() {
        let empty = Phantom { ellipsoids: vec![] };
        for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
            let l = lattice(kind);
            let mut volume = vec![0.0f32; l.len()];
            // A point well inside.
            let j = l.index([4, 4, 8]);
            volume[j] = 1.0;
            let b = interior(&l);
            let box_volume: f64 = (0..3).map(|c| b.1[c] - b.0[c]).product();
            // ||1_cell||^2 = the cell's volume.
            let exact = (l.cell_volume() / box_volume).sqrt();
            let f = |x: [f64; 3]| nearest_neighbour_value(&l, &volume, x);
            let g = empty.density_fn();
            let e = refine(&b, l.spacing / 2.0, 0.002, 1 << 24, |h| {
                rms_difference(&b, h, &f, &g)
            });
            let rel = (e.value - exact).abs() / exact;
            assert!(
                rel < 0.01,
                "{kind:?}: {} vs {exact} ({rel:.2e}, {e:?})",
                e.value
            );
            assert!(
                e.change < 0.01,
                "{kind:?}: the refinement did not settle: {e:?}"
            );
        }
    }

    #[test]
    fn a_perfect_reconstruction_recovers_all_contrast_without_noise() {
        let hot = Ellipsoid {
            semi_axes: [0.4; 3],
            centre: [0.3, 0.0, 0.0],
            phi_degrees: 0.0,
            density: 3.0,
        };
        let background = Ellipsoid {
            semi_axes: [0.9; 3],
            centre: [0.0; 3],
            phi_degrees: 0.0,
            density: 1.0,
        };
        let phantom = Phantom {
            ellipsoids: vec![background, hot],
        };
        for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
            let l = lattice(kind);
            let truth: Vec<f32> = phantom.sample(&l).iter().map(|&v| v as f32).collect();
            let mask: Vec<f32> = (0..l.len())
                .map(|j| {
                    let x = l.position(l.texel(j));
                    f32::from(u8::from(background.contains(x) && !hot.contains(x)))
                })
                .collect();
            let density = phantom.density_fn();
            let inside = |x: [f64; 3]| hot.contains(x);
            let c = contrast_noise(&l, &truth, &density, &inside, &mask, None).unwrap();
            assert!((c.contrast_recovery - 1.0).abs() < 1e-12, "{kind:?}: {c:?}");
            assert_eq!(c.background_relative_sd, 0.0, "{kind:?}");
            // Against a reference, only the difference counts: a volume
            // that is the reference plus a constant has no noise, and one
            // plus +-d alternating has d over the mean.
            let shifted: Vec<f32> = truth.iter().map(|v| v + 0.25).collect();
            let c = contrast_noise(&l, &shifted, &density, &inside, &mask, Some(&truth)).unwrap();
            assert!(c.background_relative_sd < 1e-7, "{kind:?}: {c:?}");
            let mut k = 0usize;
            let wobbly: Vec<f32> = truth
                .iter()
                .zip(&mask)
                .map(|(v, &m)| {
                    k += usize::from(m != 0.0);
                    if m != 0.0 && k % 2 == 0 {
                        v + 0.1
                    } else if m != 0.0 {
                        v - 0.1
                    } else {
                        *v
                    }
                })
                .collect();
            let c = contrast_noise(&l, &wobbly, &density, &inside, &mask, Some(&truth)).unwrap();
            let n = c.background_points as f64;
            let expect = 0.1 * (n / (n - 1.0)).sqrt();
            assert!(
                (c.background_relative_sd - expect).abs() < 1e-3 * expect,
                "{kind:?}: {c:?} against {expect}"
            );
            // Half the contrast: CRC 1/2.
            let half: Vec<f32> = truth
                .iter()
                .map(|&v| if v > 2.0 { 2.5 } else { v })
                .collect();
            let c = contrast_noise(&l, &half, &density, &inside, &mask, None).unwrap();
            assert!((c.contrast_recovery - 0.5).abs() < 1e-6, "{kind:?}: {c:?}");
        }
    }
}
