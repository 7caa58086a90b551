//! The objects vkem can simulate and judge a reconstruction against, each
//! with exact or precisely integrated projections: ellipsoid phantoms
//! (Shepp-Logan, small spheres, files), sums of Gaussian blobs and the
//! windowed Marschner-Lobb signal. `simulate --phantom` and `experiment
//! --phantom` take any of them by name.

use crate::model::blobs::Blobs;
use crate::model::geometry::ParallelBeam;
use crate::model::lattice::Lattice;
use crate::model::marschner_lobb::MarschnerLobb;
use crate::model::phantom::Phantom;
use anyhow::Result;

/// A test object.
#[derive(Clone, Debug, PartialEq)]
pub enum TestObject {
    Ellipsoids(Phantom),
    Blobs(Blobs),
    MarschnerLobb(MarschnerLobb),
}

impl TestObject {
    /// `shepp-logan`, `small-spheres` (radius 2 pitches `h`), `blobs`,
    /// `blobs:FILE`, `marschner-lobb`, or an ellipsoid file.
    pub fn from_name(name: &str, h: f64) -> Result<TestObject> {
        if name == "marschner-lobb" {
            return Ok(TestObject::MarschnerLobb(MarschnerLobb));
        }
        if let Some(blobs) = Blobs::from_name(name) {
            return blobs.map(TestObject::Blobs);
        }
        Phantom::from_name(name, h)
            .map_err(|e| {
                anyhow::anyhow!("{e:#} (or \"blobs\", \"blobs:FILE\", \"marschner-lobb\")")
            })
            .map(TestObject::Ellipsoids)
    }

    /// The ellipsoids, where the object is made of them (the transmission
    /// and collimator models integrate only those exactly).
    pub fn ellipsoids(&self) -> Option<&Phantom> {
        match self {
            TestObject::Ellipsoids(p) => Some(p),
            _ => None,
        }
    }

    /// The density at `p`.
    pub fn density(&self, p: [f64; 3]) -> f64 {
        match self {
            TestObject::Ellipsoids(e) => e.density(p),
            TestObject::Blobs(b) => b.density(p),
            TestObject::MarschnerLobb(m) => m.density(p),
        }
    }

    /// The line integral along `p + t d`, `|d| = 1`.
    pub fn line_integral(&self, p: [f64; 3], d: [f64; 3]) -> f64 {
        match self {
            TestObject::Ellipsoids(e) => e.line_integral(p, d),
            TestObject::Blobs(b) => b.line_integral(p, d),
            TestObject::MarschnerLobb(m) => m.line_integral(p, d),
        }
    }

    /// Projections on a circular orbit, the mean of r x r rays per pixel.
    pub fn project(&self, geometry: &ParallelBeam, r: u32) -> Vec<f64> {
        crate::model::phantom::pixel_rays(geometry, r, |p, d| self.line_integral(p, d))
    }

    /// Projections on a per-view geometry.
    pub fn project_views(
        &self,
        vectors: &crate::model::vectors::ViewVectors,
        nu: u32,
        nv: u32,
        r: u32,
    ) -> Vec<f64> {
        crate::model::phantom::view_rays(vectors, nu, nv, r, |p, d| self.line_integral(p, d))
    }

    /// Point samples at every stored lattice point.
    pub fn sample(&self, lattice: &Lattice) -> Vec<f64> {
        (0..lattice.len())
            .map(|j| self.density(lattice.position(lattice.texel(j))))
            .collect()
    }

    /// What it is made of, for logs and sidecars.
    pub fn describe(&self) -> String {
        match self {
            TestObject::Ellipsoids(e) => format!("{} ellipsoids", e.ellipsoids.len()),
            TestObject::Blobs(b) => format!("{} Gaussian blobs", b.blobs.len()),
            TestObject::MarschnerLobb(_) => format!(
                "the Marschner-Lobb signal (f_M {}, alpha {}) windowed to a ball of radius {}",
                crate::model::marschner_lobb::F_M,
                crate::model::marschner_lobb::ALPHA,
                crate::model::marschner_lobb::OUTER
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_select_the_object_and_unknown_names_list_them_all() {
        assert!(matches!(
            TestObject::from_name("shepp-logan", 0.1).unwrap(),
            TestObject::Ellipsoids(_)
        ));
        assert!(matches!(
            TestObject::from_name("blobs", 0.1).unwrap(),
            TestObject::Blobs(_)
        ));
        assert!(matches!(
            TestObject::from_name("marschner-lobb", 0.1).unwrap(),
            TestObject::MarschnerLobb(_)
        ));
        let e = TestObject::from_name("nothing-such", 0.1)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("nothing-such") && e.contains("marschner-lobb"),
            "{e}"
        );
        // Projections are the line integrals of the density's own object.
        let g = ParallelBeam::unit_square(2, 6);
        let ml = TestObject::MarschnerLobb(MarschnerLobb);
        let p = ml.project(&g, 1);
        let (s, c) = g.angles[1].sin_cos();
        let (u, v) = (g.u(2), g.v(3));
        assert_eq!(
            p[(6 + 3) * 6 + 2],
            MarschnerLobb.line_integral([u * c, u * s, v], [-s, c, 0.0])
        );
    }
}
