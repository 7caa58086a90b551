//! Analytic projections against brute-force integration along the same rays.

use crate::rng::Rng;
use vkem::model::geometry::ParallelBeam;
use vkem::model::phantom::{Ellipsoid, Phantom};

/// Length of the part of the line `p + t d`, |t| <= 2, inside `e`, found
/// without the chord formula: scan the indicator on a fine grid, then locate
/// each change of inside/outside by bisection.
fn brute_force_chord(e: &Ellipsoid, p: [f64; 3], d: [f64; 3]) -> f64 {
    let at = |t: f64| e.contains([p[0] + t * d[0], p[1] + t * d[1], p[2] + t * d[2]]);
    let n = 20_000;
    let t = |i: usize| -2.0 + 4.0 * i as f64 / n as f64;
    let mut length = 0.0;
    let mut entered: Option<f64> = if at(t(0)) { Some(t(0)) } else { None };
    for i in 0..n {
        let (a, b) = (t(i), t(i + 1));
        if at(a) != at(b) {
            let (mut lo, mut hi) = (a, b);
            for _ in 0..80 {
                let mid = 0.5 * (lo + hi);
                if at(mid) == at(a) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let crossing = 0.5 * (lo + hi);
            match entered.take() {
                Some(start) => length += crossing - start,
                None => entered = Some(crossing),
            }
        }
    }
    if let Some(start) = entered {
        length += t(n) - start;
    }
    length
}

#[test]
fn analytic_projections_match_brute_force_integration() {
    let phantom = Phantom::shepp_logan();
    let geometry = ParallelBeam {
        angles: vec![0.0, 0.7, 1.9, 3.3],
        nu: 7,
        nv: 5,
        pixel_size: [0.23, 0.31],
        center_offset: [0.02, -0.01],
    };
    let analytic = phantom.project(&geometry);
    let mut rng = Rng::new(1);
    let mut i = 0;
    let mut checked = 0;
    for &theta in &geometry.angles {
        let (s, c) = theta.sin_cos();
        for b in 0..geometry.nv {
            for a in 0..geometry.nu {
                // Check a random third of the rays (brute force is slow).
                if rng.uniform() < 0.35 {
                    let (u, v) = (geometry.u(a), geometry.v(b));
                    let p = [u * c, u * s, v];
                    let d = [-s, c, 0.0];
                    let brute: f64 = phantom
                        .ellipsoids
                        .iter()
                        .map(|e| e.density * brute_force_chord(e, p, d))
                        .sum();
                    let scale = brute.abs().max(1e-3);
                    assert!(
                        (analytic[i] - brute).abs() <= 1e-6 * scale,
                        "ray {i}: analytic {} vs brute force {brute}",
                        analytic[i]
                    );
                    checked += 1;
                }
                i += 1;
            }
        }
    }
    assert!(checked > 20);
}

#[test]
fn supersampled_projection_is_the_mean_of_its_rays() {
    let e = Ellipsoid {
        semi_axes: [0.5, 0.4, 0.3],
        centre: [0.1, 0.0, -0.05],
        phi_degrees: 30.0,
        density: 2.0,
    };
    let phantom = Phantom::single(e);
    let g = ParallelBeam {
        angles: vec![0.4],
        nu: 3,
        nv: 2,
        pixel_size: [0.2, 0.3],
        center_offset: [0.0, 0.0],
    };
    let r2 = phantom.project_supersampled(&g, 2);
    // Pixel (a = 1, b = 0): rays at u = +-0.05, v = v(0) +- 0.075.
    let (s, c) = 0.4f64.sin_cos();
    let mut sum = 0.0;
    for du in [-0.05, 0.05] {
        for dv in [-0.075, 0.075] {
            let u = g.u(1) + du;
            sum += phantom.line_integral([u * c, u * s, g.v(0) + dv], [-s, c, 0.0]);
        }
    }
    assert!((r2[1] - sum / 4.0).abs() < 1e-14);
    assert_eq!(phantom.project_supersampled(&g, 1), phantom.project(&g));
}

/// The attenuated line integral of activity `f` through `mu`, brute force:
/// a midpoint sum along |t| <= 2 in 200 000 steps, the transmission to the
/// detector (t -> +inf) accumulated on the way, from `contains` alone.
fn brute_force_attenuated(f: &Phantom, mu: &Phantom, p: [f64; 3], d: [f64; 3]) -> f64 {
    let density = |ph: &Phantom, t: f64| -> f64 {
        let x = [p[0] + t * d[0], p[1] + t * d[1], p[2] + t * d[2]];
        ph.ellipsoids
            .iter()
            .filter(|e| e.contains(x))
            .map(|e| e.density)
            .sum()
    };
    let n = 200_000;
    let h = 4.0 / n as f64;
    let (mut sum, mut line) = (0.0, 0.0);
    for i in (0..n).rev() {
        let t = -2.0 + (i as f64 + 0.5) * h;
        let m = density(mu, t);
        // The transmission from the step's midpoint onwards.
        sum += density(f, t) * (-(line + 0.5 * m * h)).exp() * h;
        line += m * h;
    }
    sum
}

fn sphere(radius: f64, centre: [f64; 3], density: f64) -> Ellipsoid {
    Ellipsoid {
        semi_axes: [radius; 3],
        centre,
        phi_degrees: 0.0,
        density,
    }
}

/// A uniform sphere of activity f0 and attenuation mu: every ray at
/// distance s from its centre gives f0 (1 - exp(-mu L)) / mu, L = 2
/// sqrt(R^2 - s^2), the cylinder's formula on the chord; mu = 0 gives the
/// plain line integral.
#[test]
fn an_attenuating_sphere_gives_the_analytic_profile() {
    let (f0, mu0, r) = (2.0, 1.5, 0.7);
    let activity = Phantom::single(sphere(r, [0.0; 3], f0));
    let water = Phantom::single(sphere(r, [0.0; 3], mu0));
    let air = Phantom::single(sphere(r, [0.0; 3], 0.0));
    let mut rng = Rng::new(3);
    for _ in 0..200 {
        let theta = 2.0 * std::f64::consts::PI * rng.uniform();
        let (u, v) = (1.4 * rng.uniform() - 0.7, 0.6 * rng.uniform() - 0.3);
        let (s, c) = theta.sin_cos();
        let (p, d) = ([u * c, u * s, v], [-s, c, 0.0]);
        let chord = 2.0 * (r * r - u * u - v * v).max(0.0).sqrt();
        let want = f0 * (1.0 - (-mu0 * chord).exp()) / mu0;
        let got = activity.attenuated_line_integral(&water, p, d);
        assert!(
            (got - want).abs() <= 1e-12 * want.max(1.0),
            "{got} vs {want}"
        );
        let plain = activity.attenuated_line_integral(&air, p, d);
        assert!((plain - activity.line_integral(p, d)).abs() <= 1e-12);
    }
}

/// Overlapping, nested and disjoint ellipsoids of activity and mu (the
/// Shepp-Logan head as activity, three tilted bodies as mu) against brute
/// force along random rays.
#[test]
fn attenuated_line_integrals_match_brute_force() {
    let activity = Phantom::shepp_logan();
    let mu = Phantom {
        ellipsoids: vec![
            Ellipsoid {
                semi_axes: [0.8, 0.9, 0.9],
                centre: [0.0, 0.0, 0.0],
                phi_degrees: 10.0,
                density: 1.2,
            },
            Ellipsoid {
                semi_axes: [0.2, 0.35, 0.5],
                centre: [0.3, -0.2, 0.1],
                phi_degrees: -30.0,
                density: 1.8,
            },
            sphere(0.15, [-0.5, 0.4, 0.0], 0.4),
        ],
    };
    let mut rng = Rng::new(11);
    for _ in 0..20 {
        let theta = 2.0 * std::f64::consts::PI * rng.uniform();
        let (u, v) = (1.6 * rng.uniform() - 0.8, 1.2 * rng.uniform() - 0.6);
        let (s, c) = theta.sin_cos();
        let (p, d) = ([u * c, u * s, v], [-s, c, 0.0]);
        let got = activity.attenuated_line_integral(&mu, p, d);
        let want = brute_force_attenuated(&activity, &mu, p, d);
        assert!(
            (got - want).abs() <= 1e-4 * want.abs().max(1e-2),
            "{got} vs {want}"
        );
    }
}

/// The depth slabs of a ray add up to its whole attenuated integral, and a
/// small ball's collimated projection spreads by sigma(d)^2 at its depth
/// (the variance of its blurred profile along u less the unblurred one's).
#[test]
fn collimated_projections_split_by_depth_and_spread_by_sigma_of_depth() {
    use vkem::model::collimator::Collimator;
    let f = Phantom::single(sphere(0.05, [0.0, 0.4, 0.0], 1.0));
    let mu = Phantom::single(sphere(0.8, [0.0, 0.0, 0.0], 1.5));
    let (p, d) = ([0.01, 0.0, 0.0], [0.0, 1.0, 0.0]);
    let bounds: Vec<f64> = (0..=16).map(|s| -0.8 + 0.1 * f64::from(s)).collect();
    let slabs = f.attenuated_slab_integrals(&mu, p, d, &bounds);
    let whole = f.attenuated_line_integral(&mu, p, d);
    assert!((slabs.iter().sum::<f64>() - whole).abs() <= 1e-12 * whole);
    // The first moments: against a midpoint sum of the attenuated activity
    // (the ball's chord lies in slabs 11 and 12, t in [0.35, 0.45]).
    let moments = f.attenuated_slab_moments(&mu, p, d, &bounds);
    for s in [11usize, 12] {
        let n = 20_000;
        let (lo, hi) = (bounds[s], bounds[s + 1]);
        let (mut m0, mut m1) = (0.0, 0.0);
        for i in 0..n {
            let t = lo + (hi - lo) * (i as f64 + 0.5) / n as f64;
            let x = [p[0] + t * d[0], p[1] + t * d[1], p[2]];
            if f.ellipsoids[0].contains(x) {
                // Through the mu ball from t to its far side at the
                // detector (|x| <= 0.8 along the ray).
                let exit = (0.64 - x[0] * x[0]).sqrt();
                let w = (-1.5 * (exit - t)).exp() * (hi - lo) / n as f64;
                m0 += w;
                m1 += w * (t - lo);
            }
        }
        assert!(
            (moments[s][0] - m0).abs() <= 1e-3 * m0.max(1e-9),
            "slab {s}: {m0}"
        );
        assert!(
            (moments[s][1] - m1).abs() <= 2e-3 * m1.max(1e-9),
            "slab {s}: {m1}"
        );
    }
    let geometry = ParallelBeam {
        angles: vec![0.0],
        nu: 200,
        nv: 4,
        pixel_size: [0.005, 0.05],
        center_offset: [0.0, 0.0],
    };
    let c = Collimator::new(0.01, 0.05).unwrap();
    let radius = 1.5;
    let blurred = f
        .project_collimated(None, &geometry, 1, c, &[radius])
        .unwrap();
    let plain = f.project(&geometry);
    let variance = |p: &[f64]| crate::profile::u_variance(p, &geometry, 0).0;
    // The ball's centre sits 0.4 along e_d: depth 1.1; its own depth
    // spread (radius 0.05) varies sigma^2 by under 1%.
    let sigma = c.sigma(radius - 0.4);
    let grown = (variance(&blurred) - variance(&plain)).sqrt();
    assert!((grown - sigma).abs() <= 0.01 * sigma, "{grown} vs {sigma}");
    // A face inside the phantom is refused.
    assert!(f.project_collimated(None, &geometry, 1, c, &[0.3]).is_err());
}
