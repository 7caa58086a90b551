//! Smooth phantoms with exact projections (issue 25): sums of isotropic
//! Gaussian blobs `A exp(-|x - c|^2 / (2 sigma^2))`. A 3D Gaussian's line
//! integral is a 2D Gaussian of the line's distance from its centre,
//! `A sqrt(2 pi) sigma exp(-dist^2 / (2 sigma^2))`, so the data stay
//! analytic. The smooth, nearly band-limited objects on which the theory
//! behind the paper expects BCC to win.
//!
//! A blob file holds one blob per line: `x0 y0 z0 sigma amplitude`
//! (world units; `#` comments), read by `vkem simulate --phantom
//! blobs:FILE`; `blobs` alone is the built-in set [`Blobs::standard`]. Their
//! projections and samples are those of any test object
//! ([`crate::model::objects::TestObject`]).

use anyhow::{ensure, Context as _, Result};

/// One Gaussian blob.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blob {
    pub centre: [f64; 3],
    pub sigma: f64,
    pub amplitude: f64,
}

/// A sum of blobs.
#[derive(Clone, Debug, PartialEq)]
pub struct Blobs {
    pub blobs: Vec<Blob>,
}

impl Blobs {
    /// The built-in set: five blobs of widths 0.06 to 0.2 inside the unit
    /// ball, one of them cold on a warm one, in [-1, 1]^3.
    pub fn standard() -> Blobs {
        let blob = |centre: [f64; 3], sigma: f64, amplitude: f64| Blob {
            centre,
            sigma,
            amplitude,
        };
        Blobs {
            blobs: vec![
                blob([0.0, 0.0, 0.0], 0.2, 1.0),
                blob([0.25, 0.1, 0.05], 0.08, -0.4),
                blob([-0.35, 0.2, -0.15], 0.1, 0.8),
                blob([0.1, -0.4, 0.25], 0.06, 1.2),
                blob([-0.15, -0.25, -0.35], 0.12, 0.6),
            ],
        }
    }

    /// Parses a blob file (`x0 y0 z0 sigma amplitude` per line).
    pub fn parse(text: &str, name: &str) -> Result<Blobs> {
        let rows = super::number_rows(text, name, 5, "x0 y0 z0 sigma amplitude")?;
        let mut blobs = Vec::with_capacity(rows.len());
        for (line, v) in rows {
            ensure!(
                v[3] > 0.0,
                "{name}:{line}: sigma = {} must be positive",
                v[3]
            );
            blobs.push(Blob {
                centre: [v[0], v[1], v[2]],
                sigma: v[3],
                amplitude: v[4],
            });
        }
        ensure!(!blobs.is_empty(), "{name}: no blob found");
        Ok(Blobs { blobs })
    }

    /// `blobs` (the standard set) or `blobs:FILE`; `None` for any other
    /// phantom name.
    pub fn from_name(name: &str) -> Option<Result<Blobs>> {
        if name == "blobs" {
            return Some(Ok(Blobs::standard()));
        }
        let path = name.strip_prefix("blobs:")?;
        Some(
            std::fs::read_to_string(path)
                .with_context(|| format!("cannot read blob file {path}"))
                .and_then(|text| Blobs::parse(&text, path)),
        )
    }

    /// The density at `p`.
    pub fn density(&self, p: [f64; 3]) -> f64 {
        self.blobs
            .iter()
            .map(|b| {
                let r2: f64 = (0..3).map(|i| (p[i] - b.centre[i]).powi(2)).sum();
                b.amplitude * (-r2 / (2.0 * b.sigma * b.sigma)).exp()
            })
            .sum()
    }

    /// The exact line integral along `p + t d`, `|d| = 1`.
    pub fn line_integral(&self, p: [f64; 3], d: [f64; 3]) -> f64 {
        self.blobs
            .iter()
            .map(|b| {
                let w: [f64; 3] = std::array::from_fn(|i| p[i] - b.centre[i]);
                let along: f64 = (0..3).map(|i| w[i] * d[i]).sum();
                let dist2 = (0..3).map(|i| w[i] * w[i]).sum::<f64>() - along * along;
                b.amplitude
                    * (2.0 * std::f64::consts::PI).sqrt()
                    * b.sigma
                    * (-dist2.max(0.0) / (2.0 * b.sigma * b.sigma)).exp()
            })
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The density integrated along the line by the composite Simpson rule
    /// over [-4, 4] (the blobs are negligible beyond).
    fn quadrature(blobs: &Blobs, p: [f64; 3], d: [f64; 3]) -> f64 {
        let n = 20000;
        let (a, b) = (-4.0, 4.0);
        let h = (b - a) / f64::from(n);
        let f = |t: f64| blobs.density(std::array::from_fn(|i| p[i] + t * d[i]));
        let mut sum = f(a) + f(b);
        for k in 1..n {
            let t = a + h * f64::from(k);
            sum += if k % 2 == 1 { 4.0 } else { 2.0 } * f(t);
        }
        sum * h / 3.0
    }

    #[test]
    fn line_integrals_equal_quadrature_of_the_density() {
        let blobs = Blobs::standard();
        let s = 3f64.sqrt();
        for (p, d) in [
            ([0.0, -2.0, 0.0], [0.0, 1.0, 0.0]),
            ([0.1, 0.05, -0.2], [1.0 / s, 1.0 / s, 1.0 / s]),
            ([-0.3, 0.2, 0.1], [0.6, 0.0, 0.8]),
            ([0.5, 0.5, 0.5], [0.0, 0.0, 1.0]),
        ] {
            let exact = blobs.line_integral(p, d);
            let numeric = quadrature(&blobs, p, d);
            assert!(
                (exact - numeric).abs() <= 1e-9 * (1.0 + exact.abs()),
                "{p:?} {d:?}: {exact} vs {numeric}"
            );
        }
    }

    #[test]
    fn projections_are_the_pixels_rays_and_files_parse() {
        let blobs = Blobs::parse(
            "# x y z sigma A\n0.1 0 0 0.2 1\n0 0.2 -0.1 0.1 -0.5\n",
            "b.txt",
        )
        .unwrap();
        let g = crate::model::geometry::ParallelBeam::unit_square(3, 8);
        let object = crate::model::objects::TestObject::Blobs(blobs.clone());
        let p = object.project(&g, 1);
        // Pixel (a, b) of angle k: its ray through u e_u + v e_z along e_d.
        let (k, a, b) = (1usize, 5u32, 2u32);
        let (s, c) = g.angles[k].sin_cos();
        let (u, v) = (g.u(a), g.v(b));
        let expect = blobs.line_integral([u * c, u * s, v], [-s, c, 0.0]);
        assert_eq!(p[(k * 8 + b as usize) * 8 + a as usize], expect);
        // Through the views of the same orbit: the same integrals.
        let vectors = crate::model::vectors::ViewVectors::of(&g);
        let q = object.project_views(&vectors, 8, 8, 2);
        let r2 = object.project(&g, 2);
        for (x, y) in q.iter().zip(&r2) {
            assert!((x - y).abs() <= 1e-12 * (1.0 + y.abs()));
        }
        let e = Blobs::parse("0 0 0 -1 1\n", "b.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("b.txt:1: sigma = -1"), "{e}");
        assert!(Blobs::from_name("shepp-logan").is_none());
    }
}
