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
    /// CC: the cubic B-spline with its interpolation prefilter: the volume's
    /// values are turned into B-spline coefficients c = P l (P = B^-1, B the
    /// B-spline's sampling matrix (1, 4, 1)/6 per axis, zero outside the
    /// lattice, so P is symmetric) before the forward projection, and the
    /// matched back-projection applies P after the gather. The coefficients
    /// can be negative, so the pair is not a non-negative EM model.
    CubicPrefiltered,
    /// BCC: the linear box spline of the four cube diagonals, support the
    /// rhombic dodecahedron spanned by the 14 nearest points, C0. It is the
    /// piecewise-linear hat `max(0, 1 - y1 - y2)`, y1 >= y2 the two largest
    /// of |d_x|, |d_y|, |d_z| in units of a.
    LinearBox,
}

impl Kernel {
    /// Command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Nearest => "nn",
            Kernel::Trilinear => "trilinear",
            Kernel::CubicBspline => "cubic",
            Kernel::CubicPrefiltered => "cubic-prefiltered",
            Kernel::LinearBox => "linear-box",
        }
    }

    /// The kernels available on a lattice.
    pub fn available(lattice: LatticeKind) -> &'static [Kernel] {
        match lattice {
            LatticeKind::Cc => &[
                Kernel::Nearest,
                Kernel::Trilinear,
                Kernel::CubicBspline,
                Kernel::CubicPrefiltered,
            ],
            LatticeKind::Bcc => &[Kernel::Nearest, Kernel::LinearBox],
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
            "cubic-prefiltered" => Kernel::CubicPrefiltered,
            "linear-box" => Kernel::LinearBox,
            "quintic-box" | "quintic-box-prefiltered" => {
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
            Kernel::Trilinear | Kernel::LinearBox => 1,
            Kernel::CubicBspline | Kernel::CubicPrefiltered => 2,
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
            Kernel::Trilinear | Kernel::LinearBox => (1.0 - a).max(0.0),
            Kernel::CubicBspline | Kernel::CubicPrefiltered => {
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

    /// The weight at offset `d` (index units): for tensor-product kernels the
    /// product of the three 1D factors, left to right. Mirrors
    /// `kernel_weight` in glsl/include/kernel.glsl.
    pub fn weight(self, d: [f32; 3]) -> f32 {
        match self {
            Kernel::LinearBox => {
                let (x, y, z) = (d[0].abs(), d[1].abs(), d[2].abs());
                // The sum of the two largest: all three less the smallest.
                let two = x + y + z - x.min(y.min(z));
                (1.0 - two).max(0.0)
            }
            _ => self.factor(d[0]) * self.factor(d[1]) * self.factor(d[2]),
        }
    }

    /// True when the volume passes through the interpolation prefilter.
    pub fn prefiltered(self) -> bool {
        self == Kernel::CubicPrefiltered
    }

    /// Half-extent of one basis function's support along a unit direction,
    /// in spacings (not for NN, whose support is the Voronoi cell).
    pub fn support_half_extent(self, dir: [f64; 3]) -> f64 {
        let a = dir.map(f64::abs);
        match self {
            // Rhombic dodecahedron: vertices (+-1, 0, 0) and (+-1/2, +-1/2, +-1/2).
            Kernel::LinearBox => a[0].max(a[1]).max(a[2]).max((a[0] + a[1] + a[2]) / 2.0),
            _ => f64::from(self.radius()) * (a[0] + a[1] + a[2]),
        }
    }
}

/// The cubic B-spline's sampling matrix per axis: (1, 4, 1)/6 off and on
/// the diagonal.
const PREFILTER_OFF: f64 = 1.0 / 6.0;
const PREFILTER_DIAGONAL: f64 = 4.0 / 6.0;

/// The Thomas algorithm's factors for a line of `n` points: per index the
/// super-diagonal ratio c'_i and the pivot reciprocal m_i, as the shader
/// uses them (`glsl/prefilter.comp`).
pub fn prefilter_factors(n: u32) -> Vec<[f32; 2]> {
    let mut out = Vec::with_capacity(n as usize);
    let mut c_prev = 0.0f64;
    for i in 0..n {
        let pivot = PREFILTER_DIAGONAL - if i == 0 { 0.0 } else { PREFILTER_OFF * c_prev };
        let c = PREFILTER_OFF / pivot;
        out.push([c as f32, (1.0 / pivot) as f32]);
        c_prev = c;
    }
    out
}

/// Solves B c = v along every line of `axis` of a `dims` array in place (f64
/// twin of `glsl/prefilter.comp`; B the tridiagonal (1, 4, 1)/6 matrix).
pub fn prefilter_axis(values: &mut [f64], dims: [u32; 3], axis: usize) {
    let [nx, ny, nz] = dims.map(|n| n as usize);
    let n = dims[axis] as usize;
    let stride = [1, nx, nx * ny][axis];
    let lines: Vec<usize> = (0..nx * ny * nz)
        .filter(|&i| (i / stride) % n == 0)
        .collect();
    let mut c = vec![0.0; n];
    let mut d = vec![0.0; n];
    for start in lines {
        for i in 0..n {
            let pivot = PREFILTER_DIAGONAL
                - if i == 0 {
                    0.0
                } else {
                    PREFILTER_OFF * c[i - 1]
                };
            c[i] = PREFILTER_OFF / pivot;
            let prev = if i == 0 { 0.0 } else { d[i - 1] };
            d[i] = (values[start + i * stride] - PREFILTER_OFF * prev) / pivot;
        }
        for i in (0..n).rev() {
            let next = if i + 1 < n {
                values[start + (i + 1) * stride]
            } else {
                0.0
            };
            values[start + i * stride] = d[i] - c[i] * next;
        }
    }
}

/// The 3D prefilter P = B^-1 along x, y and z.
pub fn prefilter(values: &mut [f64], dims: [u32; 3]) {
    for axis in 0..3 {
        prefilter_axis(values, dims, axis);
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

    /// Points of the BCC lattice (a = 1) near the origin.
    fn bcc_points() -> Vec<[f32; 3]> {
        let mut v = Vec::new();
        for i in -3..=3 {
            for j in -3..=3 {
                for k in -3..=3 {
                    v.push([i as f32, j as f32, k as f32]);
                    v.push([i as f32 + 0.5, j as f32 + 0.5, k as f32 + 0.5]);
                }
            }
        }
        v
    }

    #[test]
    fn linear_box_spline_is_a_partition_of_unity_on_bcc() {
        let pts = bcc_points();
        let mut uniform = crate::simulate::uniform_stream(0x1234_5678);
        for _ in 0..500 {
            let x = [0, 1, 2].map(|_| (uniform() - 0.5) as f32);
            let sum: f64 = pts
                .iter()
                .map(|p| {
                    f64::from(Kernel::LinearBox.weight([x[0] - p[0], x[1] - p[1], x[2] - p[2]]))
                })
                .sum();
            assert!((sum - 1.0).abs() < 2e-6, "at {x:?}: {sum}");
        }
        // 1 at its own point, 0 at the 14 nearest.
        assert_eq!(Kernel::LinearBox.weight([0.0; 3]), 1.0);
        assert_eq!(Kernel::LinearBox.weight([1.0, 0.0, 0.0]), 0.0);
        assert_eq!(Kernel::LinearBox.weight([0.5, -0.5, 0.5]), 0.0);
    }

    #[test]
    fn linear_box_spline_integrates_to_the_cell_volume_and_is_symmetric() {
        // Midpoint rule on [-1, 1]^3: the BCC cell volume is a^3 / 2.
        let n = 120;
        let h = 2.0 / n as f64;
        let mut sum = 0.0;
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    let d = [i, j, k].map(|m| (-1.0 + (m as f64 + 0.5) * h) as f32);
                    sum += f64::from(Kernel::LinearBox.weight(d)) * h * h * h;
                }
            }
        }
        assert!((sum - 0.5).abs() < 1e-4, "{sum}");
        let d = [0.3f32, -0.1, 0.2];
        let w = Kernel::LinearBox.weight(d);
        for p in [[d[1], d[2], d[0]], [-d[0], d[1], d[2]], [d[2], d[0], -d[1]]] {
            assert_eq!(Kernel::LinearBox.weight(p), w);
        }
    }

    /// The box spline is the density of sum t_n xi_n, t_n uniform on [0, 1],
    /// xi_n the four cube diagonals of BCC (centred), times the cell volume.
    #[test]
    fn linear_box_spline_is_the_density_of_its_directions() {
        let xi = [
            [1.0, 1.0, 1.0],
            [1.0, -1.0, -1.0],
            [-1.0, 1.0, -1.0],
            [-1.0, -1.0, 1.0],
        ];
        let mut uniform = crate::simulate::uniform_stream(0x9e37_79b9);
        let r = 0.08; // half-side of the counting box
        let probes = [
            [0.0, 0.0, 0.0],
            [0.3, 0.1, 0.0],
            [0.5, 0.2, -0.1],
            [0.2, 0.2, 0.2],
        ];
        let mut hits = [0u64; 4];
        let n = 2_000_000;
        for _ in 0..n {
            let mut x = [0.0f64; 3];
            for d in &xi {
                let t = uniform() - 0.5;
                for c in 0..3 {
                    x[c] += t * d[c] * 0.5;
                }
            }
            for (p, h) in probes.iter().zip(hits.iter_mut()) {
                if (0..3).all(|c| (x[c] - p[c]).abs() < r) {
                    *h += 1;
                }
            }
        }
        for (p, h) in probes.iter().zip(hits) {
            let density = h as f64 / n as f64 / (2.0 * r).powi(3);
            // The kernel's average over the same counting box.
            let m = 16;
            let mut avg = 0.0;
            for i in 0..m {
                for j in 0..m {
                    for k in 0..m {
                        let o = [i, j, k].map(|q| -r + 2.0 * r * (q as f64 + 0.5) / m as f64);
                        let d = [p[0] + o[0], p[1] + o[1], p[2] + o[2]].map(|v| v as f32);
                        avg += f64::from(Kernel::LinearBox.weight(d));
                    }
                }
            }
            avg /= (m * m * m) as f64;
            let expect = 0.5 * density;
            assert!(
                (avg - expect).abs() < 0.03,
                "at {p:?}: kernel {avg:.4}, Monte-Carlo {expect:.4}"
            );
        }
    }

    #[test]
    fn prefilter_makes_the_cubic_spline_interpolate() {
        // Coefficients c = P v reproduce v at the points: (c[i-1] + 4 c[i] + c[i+1]) / 6 = v[i].
        let dims = [7u32, 5, 4];
        let n = 7 * 5 * 4;
        let mut u = crate::simulate::uniform_stream(3);
        let v: Vec<f64> = (0..n).map(|_| u()).collect();
        let mut c = v.clone();
        prefilter(&mut c, dims);
        let at = |x: i64, y: i64, z: i64| {
            if x < 0 || y < 0 || z < 0 || x >= 7 || y >= 5 || z >= 4 {
                0.0
            } else {
                c[((z * 5 + y) * 7 + x) as usize]
            }
        };
        let w = [1.0 / 6.0, 4.0 / 6.0, 1.0 / 6.0];
        for z in 0..4i64 {
            for y in 0..5i64 {
                for x in 0..7i64 {
                    let mut f = 0.0;
                    for (a, wa) in w.iter().enumerate() {
                        for (b, wb) in w.iter().enumerate() {
                            for (d, wd) in w.iter().enumerate() {
                                f += wa
                                    * wb
                                    * wd
                                    * at(x + a as i64 - 1, y + b as i64 - 1, z + d as i64 - 1);
                            }
                        }
                    }
                    let i = ((z * 5 + y) * 7 + x) as usize;
                    assert!((f - v[i]).abs() < 1e-12, "{x} {y} {z}: {f} vs {}", v[i]);
                }
            }
        }
        // P is symmetric: <P x, y> = <x, P y>.
        let y: Vec<f64> = (0..n).map(|_| u()).collect();
        let mut py = y.clone();
        prefilter(&mut py, dims);
        let lhs: f64 = c.iter().zip(&y).map(|(a, b)| a * b).sum();
        let rhs: f64 = v.iter().zip(&py).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-12 * lhs.abs());
    }

    #[test]
    fn kernels_that_do_not_exist_name_the_choices() {
        let e = Kernel::parse("trilinear", LatticeKind::Bcc)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("does not exist on the bcc lattice") && e.contains("nn, linear-box"),
            "{e}"
        );
        let e = Kernel::parse("linear-box", LatticeKind::Cc)
            .unwrap_err()
            .to_string();
        assert!(e.contains("does not exist on the cc lattice"), "{e}");
        let e = Kernel::parse("quintic-box", LatticeKind::Cc)
            .unwrap_err()
            .to_string();
        assert!(e.contains("nn, trilinear, cubic, cubic-prefiltered"), "{e}");
        let e = Kernel::parse("sinc", LatticeKind::Cc)
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown kernel \"sinc\""), "{e}");
        assert!(BackProjector::parse("smear").is_err());
    }
}
