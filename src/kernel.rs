//! Basis functions phi of the projector model (DESIGN section 6) and the
//! choice of back-projector.
//!
//! A kernel is evaluated in lattice index units (spacing 1). The weights
//! are computed in f32 with the operations of `glsl/include/kernel.glsl`,
//! in the same order, so that the forward pass and the matched gather take
//! identical per-sample decisions, as for nearest neighbour.

use crate::lattice::LatticeKind;
use anyhow::{bail, Result};

/// The interpolation kernel of the forward projection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// The indicator of the Voronoi cell (CC cube, BCC truncated octahedron):
    /// the discrete EM model.
    Nearest,
    /// CC: the tensor-product hat, support +-1 spacing, C0.
    Trilinear,
    /// CC: the tensor-product cubic B-spline, support +-2 spacings, C2.
    CubicBspline,
}

impl Kernel {
    /// Command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Nearest => "nn",
            Kernel::Trilinear => "trilinear",
            Kernel::CubicBspline => "cubic",
        }
    }

    /// The kernels available on a lattice.
    pub fn available(lattice: LatticeKind) -> &'static [Kernel] {
        match lattice {
            LatticeKind::Cc => &[Kernel::Nearest, Kernel::Trilinear, Kernel::CubicBspline],
            LatticeKind::Bcc => &[Kernel::Nearest],
        }
    }

    /// Parses a kernel name for a lattice; the error names the valid choices.
    pub fn parse(name: &str, lattice: LatticeKind) -> Result<Kernel> {
        let valid = || {
            Kernel::available(lattice)
                .iter()
                .map(|k| k.name())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let kernel = match name {
            "nn" | "nearest" => Kernel::Nearest,
            "trilinear" => Kernel::Trilinear,
            "cubic" | "tricubic" => Kernel::CubicBspline,
            "linear-box" | "quintic-box" | "quintic-box-prefiltered" | "cubic-prefiltered" => {
                bail!(
                    "kernel {name:?} is not implemented yet; on the {} lattice the kernels are: {}",
                    lattice.name(),
                    valid()
                )
            }
            other => bail!(
                "unknown kernel {other:?}; on the {} lattice the kernels are: {}",
                lattice.name(),
                valid()
            ),
        };
        if !Kernel::available(lattice).contains(&kernel) {
            bail!(
                "kernel {name:?} does not exist on the {} lattice; its kernels are: {}",
                lattice.name(),
                valid()
            );
        }
        Ok(kernel)
    }

    /// Half-width of the support along each axis, in spacings (0 for NN,
    /// whose support is the Voronoi cell).
    pub fn radius(self) -> u32 {
        match self {
            Kernel::Nearest => 0,
            Kernel::Trilinear => 1,
            Kernel::CubicBspline => 2,
        }
    }

    /// The 1D factor of a tensor-product kernel at offset `t` (index units).
    /// Mirrors `kernel_1d` in glsl/include/kernel.glsl.
    pub fn factor(self, t: f32) -> f32 {
        let a = t.abs();
        match self {
            Kernel::Nearest => {
                if a < 0.5 {
                    1.0
                } else {
                    0.0
                }
            }
            Kernel::Trilinear => (1.0 - a).max(0.0),
            Kernel::CubicBspline => {
                if a < 1.0 {
                    // 2/3 - a^2 + a^3/2
                    0.666_666_7 - a * a + 0.5 * (a * a * a)
                } else if a < 2.0 {
                    let b = 2.0 - a;
                    b * b * b * 0.166_666_67
                } else {
                    0.0
                }
            }
        }
    }

    /// The tensor-product weight at offset `d` (index units): the product of
    /// the three 1D factors, left to right.
    pub fn weight(self, d: [f32; 3]) -> f32 {
        self.factor(d[0]) * self.factor(d[1]) * self.factor(d[2])
    }
}

/// The back-projector of a reconstruction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackProjector {
    /// The exact transpose of the forward projector, by gather.
    Matched,
    /// Voxel-driven: bilinear interpolation of the correction image at each
    /// lattice point's projection, weighted by the cell's mean path length
    /// per pixel (cell volume / pixel area). The usual GPU back-projector
    /// (Chidlow and Moeller 2003); not the transpose of any forward kernel.
    VoxelDriven,
}

impl BackProjector {
    /// Command-line name.
    pub fn name(self) -> &'static str {
        match self {
            BackProjector::Matched => "matched",
            BackProjector::VoxelDriven => "voxel",
        }
    }

    /// Parses `matched` or `voxel`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "matched" => Ok(BackProjector::Matched),
            "voxel" | "voxel-driven" => Ok(BackProjector::VoxelDriven),
            other => bail!("unknown back-projector {other:?}; the choices are: matched, voxel"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partition_of_unity_on_the_integer_lattice() {
        for k in [Kernel::Trilinear, Kernel::CubicBspline] {
            let r = k.radius() as i32;
            for i in 0..97 {
                let x = -0.5 + i as f32 / 96.0;
                let sum: f32 = (-r - 1..=r + 1).map(|n| k.factor(x - n as f32)).sum();
                assert!((sum - 1.0).abs() < 2e-6, "{k:?} at {x}: {sum}");
            }
            // In 3D, at a few random offsets.
            for d in [[0.1, 0.7, -0.3], [0.49, -0.01, 0.25]] {
                let mut s = 0.0f64;
                for a in -3..=3 {
                    for b in -3..=3 {
                        for c in -3..=3 {
                            let o = [d[0] - a as f32, d[1] - b as f32, d[2] - c as f32];
                            s += f64::from(k.weight(o));
                        }
                    }
                }
                assert!((s - 1.0).abs() < 5e-6, "{k:?}: {s}");
            }
        }
    }

    #[test]
    fn integral_is_the_cell_volume_and_kernels_are_symmetric() {
        for k in [Kernel::Trilinear, Kernel::CubicBspline] {
            // Midpoint rule on [-3, 3], 1D; the 3D integral is its cube.
            let n = 60_000;
            let h = 6.0 / n as f64;
            let one: f64 = (0..n)
                .map(|i| f64::from(k.factor((-3.0 + (i as f64 + 0.5) * h) as f32)) * h)
                .sum();
            assert!((one.powi(3) - 1.0).abs() < 1e-5, "{k:?}: {one}");
            for t in [0.0f32, 0.3, 0.99, 1.0, 1.5, 1.999, 2.5] {
                assert_eq!(k.factor(t), k.factor(-t));
            }
            assert!(k.factor(k.radius() as f32) == 0.0);
            assert!(k.factor(k.radius() as f32 - 0.01) > 0.0);
        }
    }

    #[test]
    fn kernels_that_do_not_exist_name_the_choices() {
        let e = Kernel::parse("trilinear", LatticeKind::Bcc)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("does not exist on the bcc lattice") && e.contains("nn"),
            "{e}"
        );
        let e = Kernel::parse("quintic-box", LatticeKind::Cc)
            .unwrap_err()
            .to_string();
        assert!(e.contains("nn, trilinear, cubic"), "{e}");
        let e = Kernel::parse("sinc", LatticeKind::Cc)
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown kernel \"sinc\""), "{e}");
        assert!(BackProjector::parse("smear").is_err());
    }
}
