//! Basis functions phi of the projector model (DESIGN section 6) and the
//! choice of back-projector.
//!
//! A kernel is evaluated in lattice index units (spacing 1). The weights
//! are computed in f32 with the operations of `glsl/include/kernel.glsl`,
//! in the same order, so that the forward pass and the matched gather take
//! identical per-sample decisions, as for nearest neighbour.

use crate::model::lattice::LatticeKind;
use anyhow::{bail, Result};

include!(concat!(env!("OUT_DIR"), "/kernels.rs"));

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
    /// BCC: the quintic box spline, each cube diagonal twice (the linear box
    /// spline convolved with itself, times 2), support the rhombic
    /// dodecahedron of twice the size, C2. Evaluated exactly (see
    /// [`quintic_box`]).
    QuinticBox,
    /// BCC: the quintic box spline with its interpolation prefilter. Its
    /// sampling matrix B (values at the lattice points: 2/5 at the point,
    /// 1/20 at the 8 nearest, 1/30 at the 6 second nearest, zero outside the
    /// lattice) has no separable inverse, so P is the Chebyshev polynomial of
    /// degree [`QUINTIC_PREFILTER_STEPS`] in B that approximates B^-1: a
    /// polynomial in a symmetric matrix is symmetric, so the matched pair
    /// stays an exact transpose, and B's spectrum lies in [1/5, 1] so the
    /// interpolation residual is below 1e-7 of the data.
    QuinticBoxPrefiltered,
}

/// How an interpolation prefilter P ~ B^-1 is applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prefilter {
    /// The cubic B-spline on CC: the exact tridiagonal solve along each axis.
    CubicSpline,
    /// The quintic box spline on BCC: Chebyshev iteration on the 15-point
    /// stencil of B.
    QuinticBox,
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
            Kernel::QuinticBox => "quintic-box",
            Kernel::QuinticBoxPrefiltered => "quintic-box-prefiltered",
        }
    }

    /// The kernels available on a lattice: those with a forward shader
    /// variant in build.rs's table (the matched gathers are tested to exist
    /// for each).
    pub fn available(lattice: LatticeKind) -> &'static [Kernel] {
        match lattice {
            LatticeKind::Cc => CC_KERNELS,
            LatticeKind::Bcc => BCC_KERNELS,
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
            "quintic-box" => Kernel::QuinticBox,
            "quintic-box-prefiltered" => Kernel::QuinticBoxPrefiltered,
            other => {
                // A prefilter asked of a kernel that has none.
                if let Some(base) = other.strip_suffix("-prefiltered") {
                    if let Ok(k) = Kernel::parse(base, lattice) {
                        bail!(
                            "kernel {other:?}: {} has no interpolation prefilter (only the \
                             cubic B-spline and the quintic box spline have one); on the {} \
                             lattice the kernels are: {}",
                            k.name(),
                            lattice.name(),
                            valid()
                        );
                    }
                }
                bail!(
                    "unknown kernel {other:?}; on the {} lattice the kernels are: {}",
                    lattice.name(),
                    valid()
                )
            }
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
            Kernel::CubicBspline
            | Kernel::CubicPrefiltered
            | Kernel::QuinticBox
            | Kernel::QuinticBoxPrefiltered => 2,
        }
    }

    /// The 1D factor of a tensor-product kernel at offset `t` (index units).
    /// Mirrors `kernel_1d` in glsl/include/kernel.glsl. Only [`Kernel::weight`]
    /// calls it, and never for a box spline.
    fn factor(self, t: f32) -> f32 {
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
            Kernel::LinearBox | Kernel::QuinticBox | Kernel::QuinticBoxPrefiltered => {
                unreachable!("box splines are not tensor products")
            }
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
            Kernel::QuinticBox | Kernel::QuinticBoxPrefiltered => quintic_box(d),
            _ => self.factor(d[0]) * self.factor(d[1]) * self.factor(d[2]),
        }
    }

    /// The interpolation prefilter the volume passes through, if any.
    pub fn prefilter(self) -> Option<Prefilter> {
        match self {
            Kernel::CubicPrefiltered => Some(Prefilter::CubicSpline),
            Kernel::QuinticBoxPrefiltered => Some(Prefilter::QuinticBox),
            _ => None,
        }
    }

    /// True when the volume passes through an interpolation prefilter.
    pub fn prefiltered(self) -> bool {
        self.prefilter().is_some()
    }

    /// Half-extent of one basis function's support along a unit direction,
    /// in spacings (not for NN, whose support is the Voronoi cell).
    pub fn support_half_extent(self, dir: [f64; 3]) -> f64 {
        let a = dir.map(f64::abs);
        match self {
            // Rhombic dodecahedron: vertices (+-1, 0, 0) and (+-1/2, +-1/2, +-1/2).
            Kernel::LinearBox => a[0].max(a[1]).max(a[2]).max((a[0] + a[1] + a[2]) / 2.0),
            // Twice as large: vertices (+-2, 0, 0) and (+-1, +-1, +-1).
            Kernel::QuinticBox | Kernel::QuinticBoxPrefiltered => {
                2.0 * a[0].max(a[1]).max(a[2]).max((a[0] + a[1] + a[2]) / 2.0)
            }
            _ => f64::from(self.radius()) * (a[0] + a[1] + a[2]),
        }
    }
}

/// The quintic box spline on BCC at offset `d` (units of a), exactly, in f32
/// with the operations of `quintic_box` in glsl/include/kernel.glsl.
///
/// Why this form: the four directions xi_n = (+-1, +-1, +-1)/2 (an even
/// number of minus signs) are the rows of a 3 x 4 matrix with orthonormal
/// rows whose null space is (1, 1, 1, 1). So the density of
/// `sum_n (t_n + t'_n) xi_n` is a line integral over that null space of the
/// 4D product of the hats H of `t_n + t'_n`:
///
/// `phi(d) = integral over s of prod_n H(a_n + s)`, `a_n = xi_n . d`,
///
/// H(u) = 1 - |u - 1| on [0, 2]; the factor 2 of the change of variables
/// and the cell volume 1/2 cancel. With a sorted descending, the integrand
/// is zero outside [-a_3, 2 - a_0] and inside it a product of four linear
/// factors on each of at most five pieces split at 1 - a_n, where factor n
/// falls for n < k on piece k and rises otherwise: a quartic per piece,
/// which three-point Gauss-Legendre integrates exactly.
pub fn quintic_box(d: [f32; 3]) -> f32 {
    let [x, y, z] = d;
    let a = [
        0.5 * (x + y + z),
        0.5 * (x - y - z),
        0.5 * (y - x - z),
        0.5 * (z - x - y),
    ];
    let a = sort_descending(a);
    let lo = -a[3];
    let hi = 2.0 - a[0];
    // Outside the support, or a NaN offset (which clamp would refuse).
    if hi <= lo || hi.is_nan() || lo.is_nan() {
        return 0.0;
    }
    let split = |n: usize| (1.0 - a[n]).clamp(lo, hi);
    let ends = [lo, split(0), split(1), split(2), split(3), hi];
    let mut sum = 0.0;
    for k in 0..5 {
        sum += quintic_piece(k, ends[k], ends[k + 1], a);
    }
    sum
}

/// Sorting network of four values, largest first (the shader's order).
fn sort_descending(a: [f32; 4]) -> [f32; 4] {
    let swap = |p: f32, q: f32| (p.max(q), p.min(q));
    let (a0, a1) = swap(a[0], a[1]);
    let (a2, a3) = swap(a[2], a[3]);
    let (a0, a2) = swap(a0, a2);
    let (a1, a3) = swap(a1, a3);
    let (a1, a2) = swap(a1, a2);
    [a0, a1, a2, a3]
}

/// Three-point Gauss-Legendre nodes (+-sqrt(3/5)) and weights (5/9, 8/9).
const GAUSS_NODE: f32 = 0.774_596_7;
const GAUSS_OUTER: f32 = 0.555_555_6;
const GAUSS_CENTRE: f32 = 0.888_888_9;

/// The integral over [l, h] of piece k of the quintic box spline's integrand.
fn quintic_piece(k: usize, l: f32, h: f32, a: [f32; 4]) -> f32 {
    if h <= l {
        return 0.0;
    }
    let m = 0.5 * (l + h);
    let r = 0.5 * (h - l);
    let f = |s: f32| {
        let factor = |n: usize| if n < k { 2.0 - a[n] - s } else { a[n] + s };
        factor(0) * factor(1) * factor(2) * factor(3)
    };
    let outer = f(m - r * GAUSS_NODE) + f(m + r * GAUSS_NODE);
    r * (GAUSS_OUTER * outer + GAUSS_CENTRE * f(m))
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

/// Applies a kernel's prefilter P to values on its lattice (f64 twin of the
/// GPU passes); a no-op for kernels without one.
pub fn apply_prefilter(kernel: Kernel, values: &mut [f64], dims: [u32; 3]) {
    match kernel.prefilter() {
        Some(Prefilter::CubicSpline) => prefilter(values, dims),
        Some(Prefilter::QuinticBox) => quintic_prefilter(values, dims),
        None => {}
    }
}

/// The quintic box spline at the BCC lattice offsets: the point itself, the
/// 8 nearest (+-1/2, +-1/2, +-1/2) and the 6 second nearest (+-1, 0, 0);
/// it is zero at every other lattice point. Checked against [`quintic_box`]
/// in the tests; glsl/prefilter_bcc.comp uses the same values.
pub const QUINTIC_AT_POINTS: [f64; 3] = [0.4, 0.05, 1.0 / 30.0];

/// Degree of the Chebyshev polynomial P(B) ~ B^-1: with B's spectrum in
/// [1/5, 1] the error after K steps is below 2 / T_K(3/2), 6e-8 for K = 18,
/// the f32 resolution of the data.
pub const QUINTIC_PREFILTER_STEPS: u32 = 18;

/// The Chebyshev iteration's constants: gamma = 2 / (lambda_min +
/// lambda_max) and per step k (1-based) the weight omega_k; x_1 = gamma l and
/// x_{k} = omega_k (x_{k-1} + gamma (l - B x_{k-1})) + (1 - omega_k) x_{k-2}.
pub fn quintic_prefilter_weights() -> (f64, Vec<f64>) {
    let (lo, hi) = (0.2f64, 1.0f64);
    let gamma = 2.0 / (lo + hi);
    let rho2 = ((hi - lo) / (hi + lo)).powi(2);
    let mut omega = vec![1.0];
    for k in 2..=QUINTIC_PREFILTER_STEPS {
        let prev = omega[omega.len() - 1];
        omega.push(if k == 2 {
            2.0 / (2.0 - rho2)
        } else {
            1.0 / (1.0 - rho2 * prev / 4.0)
        });
    }
    (gamma, omega)
}

/// y = B x on interleaved BCC storage, zero outside the lattice.
pub fn quintic_sampling_matrix(x: &[f64], dims: [u32; 3]) -> Vec<f64> {
    let [nx, ny, nz] = dims.map(i64::from);
    let [p0, p1, p2] = QUINTIC_AT_POINTS;
    let at = |i: i64, j: i64, k: i64| {
        if i < 0 || j < 0 || k < 0 || i >= nx || j >= ny || k >= nz {
            0.0
        } else {
            x[((k * ny + j) * nx + i) as usize]
        }
    };
    let mut y = vec![0.0; x.len()];
    for k in 0..nz {
        // The nearest points lie in the adjacent slices, on the far side in
        // x and y: -1 for the even sub-lattice, +1 for the odd one.
        let side = if k % 2 == 0 { -1 } else { 1 };
        for j in 0..ny {
            for i in 0..nx {
                let mut nearest = 0.0;
                for dk in [-1, 1] {
                    for dj in [0, side] {
                        for di in [0, side] {
                            nearest += at(i + di, j + dj, k + dk);
                        }
                    }
                }
                let second = at(i - 1, j, k)
                    + at(i + 1, j, k)
                    + at(i, j - 1, k)
                    + at(i, j + 1, k)
                    + at(i, j, k - 2)
                    + at(i, j, k + 2);
                y[((k * ny + j) * nx + i) as usize] = p0 * at(i, j, k) + p1 * nearest + p2 * second;
            }
        }
    }
    y
}

/// The quintic box spline's prefilter, in place: the Chebyshev polynomial
/// of [`QUINTIC_PREFILTER_STEPS`] in B applied to the values.
pub fn quintic_prefilter(values: &mut [f64], dims: [u32; 3]) {
    let (gamma, omega) = quintic_prefilter_weights();
    let l = values.to_vec();
    let mut older = vec![0.0; l.len()];
    let mut x: Vec<f64> = l.iter().map(|v| gamma * v).collect();
    for &w in &omega[1..] {
        let bx = quintic_sampling_matrix(&x, dims);
        for i in 0..l.len() {
            older[i] = w * (x[i] + gamma * (l[i] - bx[i])) + (1.0 - w) * older[i];
        }
        std::mem::swap(&mut x, &mut older);
    }
    values.copy_from_slice(&x);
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

    const BOX_SPLINES: [Kernel; 2] = [Kernel::LinearBox, Kernel::QuinticBox];

    #[test]
    fn box_splines_are_partitions_of_unity_on_bcc() {
        let pts = bcc_points();
        let mut uniform = crate::model::simulate::uniform_stream(0x1234_5678);
        for k in BOX_SPLINES {
            for _ in 0..500 {
                let x = [0, 1, 2].map(|_| (uniform() - 0.5) as f32);
                let sum: f64 = pts
                    .iter()
                    .map(|p| f64::from(k.weight([x[0] - p[0], x[1] - p[1], x[2] - p[2]])))
                    .sum();
                assert!((sum - 1.0).abs() < 2e-6, "{k:?} at {x:?}: {sum}");
            }
        }
        // The linear one interpolates: 1 at its own point, 0 at the 14 nearest.
        assert_eq!(Kernel::LinearBox.weight([0.0; 3]), 1.0);
        assert_eq!(Kernel::LinearBox.weight([1.0, 0.0, 0.0]), 0.0);
        assert_eq!(Kernel::LinearBox.weight([0.5, -0.5, 0.5]), 0.0);
    }

    #[test]
    fn quintic_box_spline_values_at_the_lattice_points_are_the_prefilter_stencil() {
        let [p0, p1, p2] = QUINTIC_AT_POINTS;
        let near = |d: [f32; 3], v: f64| (f64::from(quintic_box(d)) - v).abs() < 1e-7;
        assert!(near([0.0; 3], p0));
        for d in [[0.5, 0.5, 0.5], [-0.5, 0.5, -0.5], [0.5, -0.5, -0.5]] {
            assert!(near(d, p1), "{d:?}: {}", quintic_box(d));
        }
        for d in [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]] {
            assert!(near(d, p2), "{d:?}: {}", quintic_box(d));
        }
        // Zero at every other lattice point.
        for p in bcc_points() {
            let r2: f32 = p.iter().map(|c| c * c).sum();
            if r2 > 1.01 {
                assert_eq!(quintic_box(p), 0.0, "{p:?}");
            }
        }
    }

    #[test]
    fn box_splines_integrate_to_the_cell_volume_and_are_symmetric() {
        for k in BOX_SPLINES {
            // Midpoint rule on [-r, r]^3: the BCC cell volume is a^3 / 2.
            let r = f64::from(k.radius());
            let n = 100;
            let h = 2.0 * r / n as f64;
            let mut sum = 0.0;
            for i in 0..n {
                for j in 0..n {
                    for m in 0..n {
                        let d = [i, j, m].map(|q| (-r + (q as f64 + 0.5) * h) as f32);
                        sum += f64::from(k.weight(d)) * h * h * h;
                    }
                }
            }
            assert!((sum - 0.5).abs() < 2e-4, "{k:?}: {sum}");
            let mut uniform = crate::model::simulate::uniform_stream(17);
            for _ in 0..200 {
                let d = [0, 1, 2].map(|_| (2.0 * r * (uniform() - 0.5)) as f32);
                let w = k.weight(d);
                for p in [
                    [d[1], d[2], d[0]],
                    [-d[0], d[1], d[2]],
                    [d[2], d[0], -d[1]],
                    [-d[0], -d[1], -d[2]],
                ] {
                    let v = k.weight(p);
                    // To f32 rounding (the kernels are at most 1).
                    assert!((v - w).abs() <= 3e-7, "{k:?} at {d:?}: {w} vs {v}");
                }
            }
        }
    }

    /// A box spline is the density of sum t_n xi_n, t_n uniform on [0, 1]
    /// (centred), xi_n the cube diagonals of BCC: once each for the linear,
    /// twice each for the quintic; the kernel is that density times the
    /// cell volume.
    #[test]
    fn box_splines_are_the_densities_of_their_directions() {
        let xi = [
            [1.0, 1.0, 1.0],
            [1.0, -1.0, -1.0],
            [-1.0, 1.0, -1.0],
            [-1.0, -1.0, 1.0],
        ];
        for (k, repeats) in [(Kernel::LinearBox, 1), (Kernel::QuinticBox, 2)] {
            let mut uniform = crate::model::simulate::uniform_stream(0x9e37_79b9);
            let r = 0.08; // half-side of the counting box
            let probes = [
                [0.0, 0.0, 0.0],
                [0.3, 0.1, 0.0],
                [0.5, 0.2, -0.1],
                [0.2, 0.2, 0.2],
                [0.9, 0.3, 0.1],
            ];
            let mut hits = [0u64; 5];
            let n = 2_000_000;
            for _ in 0..n {
                let mut x = [0.0f64; 3];
                for d in &xi {
                    for _ in 0..repeats {
                        let t = uniform() - 0.5;
                        for c in 0..3 {
                            x[c] += t * d[c] * 0.5;
                        }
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
                        for q in 0..m {
                            let o = [i, j, q].map(|c| -r + 2.0 * r * (c as f64 + 0.5) / m as f64);
                            let d = [p[0] + o[0], p[1] + o[1], p[2] + o[2]].map(|v| v as f32);
                            avg += f64::from(k.weight(d));
                        }
                    }
                }
                avg /= (m * m * m) as f64;
                let expect = 0.5 * density;
                // Binomial standard error of the count, four times over.
                let tol = 4.0 * 0.5 * (h.max(1) as f64).sqrt() / n as f64 / (2.0 * r).powi(3);
                assert!(
                    (avg - expect).abs() < tol.max(2e-3),
                    "{k:?} at {p:?}: kernel {avg:.4}, Monte-Carlo {expect:.4} (tolerance {tol:.4})"
                );
            }
        }
    }

    #[test]
    fn prefilter_makes_the_quintic_box_spline_interpolate() {
        // BCC storage 6 x 5 x 9 (a = 1): texel (i, j, k) sits at
        // (i, j, k / 2) plus (1/2, 1/2, 0) on odd slices.
        let dims = [6u32, 5, 9];
        let n = 6 * 5 * 9;
        let position = |t: usize| {
            let (i, j, k) = (t % 6, (t / 6) % 5, t / 30);
            let odd = 0.5 * (k % 2) as f32;
            [i as f32 + odd, j as f32 + odd, (k / 2) as f32 + odd]
        };
        let mut u = crate::model::simulate::uniform_stream(4);
        let v: Vec<f64> = (0..n).map(|_| u()).collect();
        let mut c = v.clone();
        quintic_prefilter(&mut c, dims);
        // The spline with coefficients c, evaluated at the points with the
        // kernel itself (not the stencil), reproduces v.
        let mut residual = 0.0f64;
        let mut norm = 0.0f64;
        for (i, vi) in v.iter().enumerate() {
            let pi = position(i);
            let f: f64 = c
                .iter()
                .enumerate()
                .map(|(j, cj)| {
                    let pj = position(j);
                    cj * f64::from(quintic_box([pi[0] - pj[0], pi[1] - pj[1], pi[2] - pj[2]]))
                })
                .sum();
            residual += (f - vi).powi(2);
            norm += vi * vi;
        }
        let rel = (residual / norm).sqrt();
        assert!(rel < 1e-6, "interpolation residual {rel:.3e}");
        // P is symmetric: <P x, y> = <x, P y>.
        let y: Vec<f64> = (0..n).map(|_| u()).collect();
        let mut py = y.clone();
        quintic_prefilter(&mut py, dims);
        let lhs: f64 = c.iter().zip(&y).map(|(a, b)| a * b).sum();
        let rhs: f64 = v.iter().zip(&py).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-12 * lhs.abs());
    }

    #[test]
    fn prefilter_makes_the_cubic_spline_interpolate() {
        // Coefficients c = P v reproduce v at the points: (c[i-1] + 4 c[i] + c[i+1]) / 6 = v[i].
        let dims = [7u32, 5, 4];
        let n = 7 * 5 * 4;
        let mut u = crate::model::simulate::uniform_stream(3);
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
            e.contains("does not exist on the bcc lattice")
                && e.contains("nn, linear-box, quintic-box, quintic-box-prefiltered"),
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
        let e = Kernel::parse("trilinear-prefiltered", LatticeKind::Cc)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("trilinear has no interpolation prefilter"),
            "{e}"
        );
        let e = Kernel::parse("linear-box-prefiltered", LatticeKind::Bcc)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("linear-box has no interpolation prefilter")
                && e.contains("quintic-box-prefiltered"),
            "{e}"
        );
        let e = Kernel::parse("sinc", LatticeKind::Cc)
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown kernel \"sinc\""), "{e}");
        assert!(BackProjector::parse("smear").is_err());
    }
}
