//! Analytic ellipsoid phantoms with exact parallel-beam line integrals
//! (DESIGN section 7; table in `shared/reference/shepp-logan-3d.md`).

use crate::geometry::ParallelBeam;
use crate::lattice::Lattice;
use glam::{DMat3, DVec3};

/// One ellipsoid: semi-axes along its own axes, centre, rotation about z
/// (degrees, counter-clockwise) and an additive density.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ellipsoid {
    pub semi_axes: [f64; 3],
    pub centre: [f64; 3],
    pub phi_degrees: f64,
    pub density: f64,
}

impl Ellipsoid {
    /// Rz(-phi) S^-1, the map into the frame where the ellipsoid is the unit sphere.
    fn unit_frame(&self) -> DMat3 {
        let scale = DMat3::from_diagonal(DVec3::from(self.semi_axes).recip());
        scale * DMat3::from_rotation_z(-self.phi_degrees.to_radians())
    }

    /// True when `p` lies inside or on the ellipsoid.
    pub fn contains(&self, p: [f64; 3]) -> bool {
        let q = self.unit_frame() * (DVec3::from(p) - DVec3::from(self.centre));
        q.length_squared() <= 1.0
    }

    /// Length of the chord of the line `p + t d` (`|d| = 1`) through the ellipsoid.
    pub fn chord_length(&self, p: [f64; 3], d: [f64; 3]) -> f64 {
        let m = self.unit_frame();
        let pp = m * (DVec3::from(p) - DVec3::from(self.centre));
        let dd = m * DVec3::from(d);
        let a = dd.dot(dd);
        let b = 2.0 * pp.dot(dd);
        let c = pp.dot(pp) - 1.0;
        (b * b - 4.0 * a * c).max(0.0).sqrt() / a
    }
}

/// A sum of ellipsoids.
#[derive(Clone, Debug, PartialEq)]
pub struct Phantom {
    pub ellipsoids: Vec<Ellipsoid>,
}

impl Phantom {
    /// The 3D Shepp-Logan head phantom (Kak & Slaney, with errata) in [-1, 1]^3.
    pub fn shepp_logan() -> Self {
        #[rustfmt::skip]
        const TABLE: [[f64; 8]; 10] = [
            // a       b      c      x0     y0      z0     phi    rho
            [0.6900, 0.920, 0.900,  0.00,  0.000,  0.000,   0.0,  2.00],
            [0.6624, 0.874, 0.880,  0.00,  0.000,  0.000,   0.0, -0.98],
            [0.4100, 0.160, 0.210, -0.22,  0.000, -0.250, 108.0, -0.02],
            [0.3100, 0.110, 0.220,  0.22,  0.000, -0.250,  72.0, -0.02],
            [0.2100, 0.250, 0.500,  0.00,  0.350, -0.250,   0.0,  0.02],
            [0.0460, 0.046, 0.046,  0.00,  0.100, -0.250,   0.0,  0.02],
            [0.0460, 0.023, 0.020, -0.08, -0.650, -0.250,   0.0,  0.01],
            [0.0460, 0.023, 0.020,  0.06, -0.650, -0.250,  90.0,  0.01],
            [0.0560, 0.040, 0.100,  0.06, -0.105,  0.625,  90.0,  0.02],
            [0.0560, 0.056, 0.100,  0.00,  0.100,  0.625,   0.0, -0.02],
        ];
        Phantom {
            ellipsoids: TABLE
                .iter()
                .map(|r| Ellipsoid {
                    semi_axes: [r[0], r[1], r[2]],
                    centre: [r[3], r[4], r[5]],
                    phi_degrees: r[6],
                    density: r[7],
                })
                .collect(),
        }
    }

    /// One ellipsoid of constant density.
    pub fn single(e: Ellipsoid) -> Self {
        Phantom {
            ellipsoids: vec![e],
        }
    }

    /// Density at a point.
    pub fn density(&self, p: [f64; 3]) -> f64 {
        self.ellipsoids
            .iter()
            .filter(|e| e.contains(p))
            .map(|e| e.density)
            .sum()
    }

    /// Line integral along `p + t d`, `|d| = 1`.
    pub fn line_integral(&self, p: [f64; 3], d: [f64; 3]) -> f64 {
        self.ellipsoids
            .iter()
            .map(|e| e.density * e.chord_length(p, d))
            .sum()
    }

    /// Exact projections `[M][Nv][Nu]` of the phantom in `geometry`.
    pub fn project(&self, geometry: &ParallelBeam) -> Vec<f64> {
        let mut out = Vec::with_capacity(geometry.len());
        for &theta in &geometry.angles {
            let (s, c) = theta.sin_cos();
            let d = [-s, c, 0.0];
            for b in 0..geometry.nv {
                let v = geometry.v(b);
                for a in 0..geometry.nu {
                    let u = geometry.u(a);
                    out.push(self.line_integral([u * c, u * s, v], d));
                }
            }
        }
        out
    }

    /// Point samples of the density at every stored lattice point.
    pub fn sample(&self, lattice: &Lattice) -> Vec<f64> {
        (0..lattice.len())
            .map(|i| self.density(lattice.position(lattice.texel(i))))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chord_of_a_sphere() {
        let e = Ellipsoid {
            semi_axes: [0.5; 3],
            centre: [0.0; 3],
            phi_degrees: 0.0,
            density: 1.0,
        };
        // Line at distance 0.3 from the centre: chord 2 sqrt(0.25 - 0.09) = 0.8.
        let l = e.chord_length([0.3, -5.0, 0.0], [0.0, 1.0, 0.0]);
        assert!((l - 0.8).abs() < 1e-14, "{l}");
        assert_eq!(e.chord_length([0.6, 0.0, 0.0], [0.0, 1.0, 0.0]), 0.0);
    }

    #[test]
    fn shepp_logan_brain_density() {
        let p = Phantom::shepp_logan();
        assert!((p.density([0.0, -0.3, 0.2]) - 1.02).abs() < 1e-12);
        assert_eq!(p.density([0.95, 0.95, 0.95]), 0.0);
    }
}
