//! The Marschner-Lobb test signal (Marschner and Lobb 1994), the
//! volume-rendering community's band-limited benchmark of reconstruction
//! filters, for the tomography on both lattices (issue 25):
//!
//! `ml(x, y, z) = (1 - sin(pi z / 2) + alpha (1 + cos(2 pi f_M cos(pi r /
//! 2)))) / (2 (1 + alpha))`, `r = sqrt(x^2 + y^2)`, with `f_M = 6` and
//! `alpha = 1/4`: its radial ripple is nearly band-limited to `f_M pi / 2
//! ~ 9.4` cycles per unit, isotropically in the xy plane.
//!
//! The original is cut off by the cube [-1, 1]^3, whose faces would be the
//! sharpest feature of the object; here it is windowed to a ball instead,
//! by `w(rho) = 1` for `rho <= 0.7`, `cos^2(pi/2 (rho - 0.7) / 0.25)` up to
//! `rho = 0.95` and 0 beyond (`rho = |x|`), so the object is smooth
//! (its first derivative continuous) and fits the reconstruction box.
//!
//! Its line integrals have no closed form; they are integrated by the
//! composite 8-point Gauss-Legendre rule on panels no longer than 0.05
//! (half the ripple's shortest wavelength), split where the line crosses
//! the window's two spheres so that every panel's integrand is analytic:
//! the rule is then accurate to
//! about 1e-13 of the integral (the test compares it with a Simpson rule
//! of 600 000 intervals).

/// The ripple's frequency and weight, as in the original.
pub const F_M: f64 = 6.0;
pub const ALPHA: f64 = 0.25;
/// The window: flat inside `INNER`, zero beyond `OUTER`.
pub const INNER: f64 = 0.7;
pub const OUTER: f64 = 0.95;
/// The longest Gauss-Legendre panel: half the ripple's shortest wavelength
/// (1 / 9.4), so 8 points per panel resolve it with room to spare.
const PANEL: f64 = 0.05;

/// The windowed Marschner-Lobb signal.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct MarschnerLobb;

impl MarschnerLobb {
    /// The density at `p`.
    pub fn density(&self, p: [f64; 3]) -> f64 {
        let rho2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
        if rho2 >= OUTER * OUTER {
            return 0.0;
        }
        use std::f64::consts::PI;
        let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
        let ripple = (2.0 * PI * F_M * (PI * r / 2.0).cos()).cos();
        let ml = (1.0 - (PI * p[2] / 2.0).sin() + ALPHA * (1.0 + ripple)) / (2.0 * (1.0 + ALPHA));
        ml * window(rho2.sqrt())
    }

    /// The line integral along `p + t d`, `|d| = 1`.
    pub fn line_integral(&self, p: [f64; 3], d: [f64; 3]) -> f64 {
        let Some((t0, t1)) = sphere_chord(p, d, OUTER) else {
            return 0.0;
        };
        // Breakpoints where the line crosses the inner sphere.
        let mut cuts = vec![t0];
        if let Some((a, b)) = sphere_chord(p, d, INNER) {
            cuts.extend([a, b]);
        }
        cuts.push(t1);
        // The rule's nodes, found once (every ray of a projection uses them).
        static RULE: std::sync::OnceLock<([f64; 8], [f64; 8])> = std::sync::OnceLock::new();
        let (nodes, weights) = RULE.get_or_init(gauss_legendre_8);
        let mut sum = 0.0;
        for w in cuts.windows(2) {
            let (a, b) = (w[0], w[1]);
            if b <= a {
                continue;
            }
            let panels = ((b - a) / PANEL).ceil().max(1.0) as usize;
            let h = (b - a) / panels as f64;
            for k in 0..panels {
                let mid = a + h * (k as f64 + 0.5);
                for (x, wt) in nodes.iter().zip(weights) {
                    let t = mid + 0.5 * h * x;
                    sum += 0.5 * h * wt * self.density(std::array::from_fn(|i| p[i] + t * d[i]));
                }
            }
        }
        sum
    }
}

/// The window's value at radius `rho`.
fn window(rho: f64) -> f64 {
    if rho <= INNER {
        1.0
    } else if rho >= OUTER {
        0.0
    } else {
        let c = (std::f64::consts::FRAC_PI_2 * (rho - INNER) / (OUTER - INNER)).cos();
        c * c
    }
}

/// The parameters `t0 < t1` where the line `p + t d` (`|d| = 1`) meets the
/// sphere of radius `radius` about the origin, if it does.
fn sphere_chord(p: [f64; 3], d: [f64; 3], radius: f64) -> Option<(f64, f64)> {
    let b: f64 = (0..3).map(|i| p[i] * d[i]).sum();
    let c: f64 = (0..3).map(|i| p[i] * p[i]).sum::<f64>() - radius * radius;
    let disc = b * b - c;
    (disc > 0.0).then(|| {
        let s = disc.sqrt();
        (-b - s, -b + s)
    })
}

/// The 8-point Gauss-Legendre nodes and weights on [-1, 1], from Newton's
/// iteration on the Legendre polynomial P_8 (to machine precision).
fn gauss_legendre_8() -> ([f64; 8], [f64; 8]) {
    const N: usize = 8;
    let mut nodes = [0.0; N];
    let mut weights = [0.0; N];
    for i in 0..N {
        // Chebyshev-like first guess of the i-th root.
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (N as f64 + 0.5)).cos();
        let mut derivative = 0.0;
        for _ in 0..100 {
            // P_n(x) by the three-term recurrence, and P_n'(x).
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=N {
                let k = k as f64;
                let p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k;
                p0 = p1;
                p1 = p2;
            }
            derivative = N as f64 * (x * p1 - p0) / (x * x - 1.0);
            let step = p1 / derivative;
            x -= step;
            if step.abs() < 1e-16 {
                break;
            }
        }
        nodes[i] = x;
        weights[i] = 2.0 / ((1.0 - x * x) * derivative * derivative);
    }
    (nodes, weights)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rule_integrates_polynomials_of_degree_15_exactly() {
        let (x, w) = gauss_legendre_8();
        assert!((w.iter().sum::<f64>() - 2.0).abs() < 1e-14);
        for degree in 0..16 {
            let exact = if degree % 2 == 1 {
                0.0
            } else {
                2.0 / (degree as f64 + 1.0)
            };
            let rule: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(degree)).sum();
            assert!((rule - exact).abs() < 1e-14, "degree {degree}: {rule}");
        }
    }

    /// The density by the composite Simpson rule on 600 000 intervals
    /// over t in [-2.5, 2.5] (every test line's chord of the ball).
    fn simpson(p: [f64; 3], d: [f64; 3]) -> f64 {
        let n = 600_000;
        let (a, b) = (-2.5, 2.5);
        let h = (b - a) / n as f64;
        let f = |t: f64| MarschnerLobb.density(std::array::from_fn(|i| p[i] + t * d[i]));
        let mut sum = f(a) + f(b);
        for k in 1..n {
            sum += if k % 2 == 1 { 4.0 } else { 2.0 } * f(a + h * k as f64);
        }
        sum * h / 3.0
    }

    #[test]
    fn line_integrals_equal_a_fine_quadrature_of_the_density() {
        let s = 3f64.sqrt();
        for (p, d) in [
            ([0.0, -1.2, 0.0], [0.0, 1.0, 0.0]),
            ([0.1, 0.05, -0.2], [1.0 / s, 1.0 / s, 1.0 / s]),
            ([-0.3, 0.2, 0.1], [0.6, 0.0, 0.8]),
            ([0.5, 0.4, 0.0], [0.0, 0.0, 1.0]),
            ([0.0, 0.8, 0.1], [1.0, 0.0, 0.0]),
        ] {
            let rule = MarschnerLobb.line_integral(p, d);
            let reference = simpson(p, d);
            assert!(
                (rule - reference).abs() <= 1e-9 * reference.abs().max(1e-3),
                "{p:?} {d:?}: {rule} vs {reference}"
            );
        }
        // A line that misses the ball.
        assert_eq!(
            MarschnerLobb.line_integral([0.0, 0.96, 0.0], [1.0, 0.0, 0.0]),
            0.0
        );
    }

    #[test]
    fn the_signal_is_the_original_inside_the_window() {
        // At the origin: (1 - 0 + alpha (1 + cos(2 pi f_M))) / (2 (1 + alpha)) = 0.6.
        assert!((MarschnerLobb.density([0.0; 3]) - 0.6).abs() < 1e-15);
        // On the z axis at z = 0.5: (1 - sin(pi/4) + 2 alpha) / (2 (1 + alpha)).
        let expect = (1.0 - (std::f64::consts::PI / 4.0).sin() + 2.0 * ALPHA) / (2.5);
        assert!((MarschnerLobb.density([0.0, 0.0, 0.5]) - expect).abs() < 1e-15);
        assert_eq!(MarschnerLobb.density([0.0, 0.0, 0.95]), 0.0);
        assert!((window(0.825) - 0.5).abs() < 1e-15);
    }
}
