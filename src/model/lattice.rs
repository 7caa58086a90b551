//! Sampling lattices (DESIGN section 2) and the 3D image that stores them.
//!
//! A CC lattice of spacing `h` is stored texel for texel. A BCC lattice of
//! cubic cell side `a` is stored interleaved: texel `(i, j, k)` holds the point
//! `o + a * (i + (k & 1)/2, j + (k & 1)/2, k/2)`, so slices are `a/2` apart and
//! every odd slice is shifted by `a/2` in x and y.
//!
//! The nearest-neighbour lookup [`Lattice::nearest_texel`] is the decision
//! every pass takes for every sample. It is computed in f32 with exactly the
//! operations of `glsl/include/lattice.glsl`, in the same order, so the CPU
//! reference and the shaders assign every sample to the same cell.

use anyhow::{bail, ensure, Result};

/// Largest number of stored points of a lattice (2^31, 8 GiB of f32).
pub const MAX_POINTS: u64 = 1 << 31;

/// Which lattice the volume is sampled on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LatticeKind {
    /// Cartesian cubic lattice, spacing `h`.
    Cc,
    /// Body-centred cubic lattice, cubic cell side `a`, stored interleaved.
    Bcc,
}

impl LatticeKind {
    /// Name used on the command line and in sidecars.
    pub fn name(self) -> &'static str {
        match self {
            LatticeKind::Cc => "cc",
            LatticeKind::Bcc => "bcc",
        }
    }

    /// The spacing that compares fairly with a CC lattice of spacing `h`
    /// (DESIGN section 2): `h` for CC; for BCC the same number of samples,
    /// a = 2^(1/3) h, or with `fewer` the 29% sparser a = sqrt(2) h.
    pub fn comparable_spacing(self, h: f64, fewer: bool) -> f64 {
        match (self, fewer) {
            (LatticeKind::Cc, _) => h,
            (LatticeKind::Bcc, false) => h * 2f64.cbrt(),
            (LatticeKind::Bcc, true) => h * 2f64.sqrt(),
        }
    }

    /// Parses `cc` or `bcc`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "cc" => Ok(LatticeKind::Cc),
            "bcc" => Ok(LatticeKind::Bcc),
            other => bail!("unknown lattice {other:?}: expected \"cc\" or \"bcc\""),
        }
    }
}

/// A finite lattice and its storage: kind, storage dimensions, spacing and
/// the world position of texel (0, 0, 0).
#[derive(Clone, Debug, PartialEq)]
pub struct Lattice {
    pub kind: LatticeKind,
    /// Storage texels `[nx, ny, nz]`; for BCC `nz` counts interleaved slices.
    pub dims: [u32; 3],
    /// `h` for CC, `a` for BCC.
    pub spacing: f64,
    /// World position of texel (0, 0, 0).
    pub origin: [f64; 3],
}

/// The world-space inputs of the f32 lookup, rounded once on the host.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatticeF32 {
    pub origin: [f32; 3],
    pub inv_spacing: f32,
}

impl Lattice {
    /// A lattice of the given storage size whose points are centred on the
    /// world origin.
    pub fn centred(kind: LatticeKind, dims: [u32; 3], spacing: f64) -> Result<Self> {
        ensure!(
            dims.iter().all(|&n| n > 0),
            "lattice dimensions must be positive, got {dims:?}"
        );
        ensure!(
            spacing.is_finite() && spacing > 0.0,
            "lattice spacing must be a positive finite number, got {spacing}"
        );
        let points: u64 = dims.iter().map(|&n| u64::from(n)).product();
        ensure!(
            points <= MAX_POINTS,
            "a lattice of {dims:?} texels has {points} points, beyond the limit of {MAX_POINTS}"
        );
        let [nx, ny, nz] = dims.map(f64::from);
        let origin = match kind {
            LatticeKind::Cc => [nx, ny, nz].map(|n| -(n - 1.0) * spacing / 2.0),
            LatticeKind::Bcc => {
                // Odd slices (present when nz > 1) reach half a cell further in x and y.
                let shift = if dims[2] > 1 { 0.5 } else { 0.0 };
                [
                    -(nx - 1.0 + shift) * spacing / 2.0,
                    -(ny - 1.0 + shift) * spacing / 2.0,
                    -(nz - 1.0) * spacing / 4.0,
                ]
            }
        };
        Ok(Lattice {
            kind,
            dims,
            spacing,
            origin,
        })
    }

    /// The lattice that fills the box `[-w/2, w/2]^2 x [-hz/2, hz/2]` with
    /// points at the given spacing, centred.
    pub fn for_box(kind: LatticeKind, width: f64, height: f64, spacing: f64) -> Result<Self> {
        ensure!(
            width > 0.0 && height > 0.0 && width.is_finite() && height.is_finite(),
            "box must have positive finite size, got {width} x {height}"
        );
        ensure!(
            spacing.is_finite() && spacing > 0.0,
            "lattice spacing must be a positive finite number, got {spacing}"
        );
        let count = |len: f64, per: f64| -> Result<u32> {
            let n = (len / per).round().max(1.0);
            ensure!(
                n <= 65_536.0,
                "a box of {len} at spacing {per} needs {n} lattice points along one axis (limit 65536)"
            );
            Ok(n as u32)
        };
        let dims = match kind {
            LatticeKind::Cc => [
                count(width, spacing)?,
                count(width, spacing)?,
                count(height, spacing)?,
            ],
            LatticeKind::Bcc => [
                count(width, spacing)?,
                count(width, spacing)?,
                count(height, spacing / 2.0)?,
            ],
        };
        Lattice::centred(kind, dims, spacing)
    }

    /// Number of stored points.
    pub fn len(&self) -> usize {
        self.dims.iter().map(|&n| n as usize).product()
    }

    /// True when the lattice has no points (never for a validated lattice).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Linear storage index of texel `(i, j, k)`, x fastest.
    pub fn index(&self, t: [u32; 3]) -> usize {
        let [nx, ny, _] = self.dims.map(|n| n as usize);
        (t[2] as usize * ny + t[1] as usize) * nx + t[0] as usize
    }

    /// Texel coordinates of a linear storage index.
    pub fn texel(&self, index: usize) -> [u32; 3] {
        let [nx, ny, _] = self.dims.map(|n| n as usize);
        [
            (index % nx) as u32,
            ((index / nx) % ny) as u32,
            (index / (nx * ny)) as u32,
        ]
    }

    /// Texel offset from the origin in units of the spacing.
    pub fn texel_offset(&self, t: [u32; 3]) -> [f64; 3] {
        match self.kind {
            LatticeKind::Cc => t.map(f64::from),
            LatticeKind::Bcc => {
                let odd = f64::from(t[2] & 1) * 0.5;
                [
                    f64::from(t[0]) + odd,
                    f64::from(t[1]) + odd,
                    f64::from(t[2]) * 0.5,
                ]
            }
        }
    }

    /// World position of texel `t`.
    pub fn position(&self, t: [u32; 3]) -> [f64; 3] {
        let d = self.texel_offset(t);
        [0, 1, 2].map(|c| self.origin[c] + self.spacing * d[c])
    }

    /// Volume of one Voronoi cell (the weight of a point in an integral).
    pub fn cell_volume(&self) -> f64 {
        match self.kind {
            LatticeKind::Cc => self.spacing.powi(3),
            LatticeKind::Bcc => self.spacing.powi(3) / 2.0,
        }
    }

    /// Axis-aligned box that contains the union of all Voronoi cells:
    /// `([xmin, ymin, zmin], [xmax, ymax, zmax])`.
    pub fn support_box(&self) -> ([f64; 3], [f64; 3]) {
        let s = self.spacing;
        let [nx, ny, nz] = self.dims.map(f64::from);
        let o = self.origin;
        match self.kind {
            LatticeKind::Cc => (
                [o[0] - s / 2.0, o[1] - s / 2.0, o[2] - s / 2.0],
                [
                    o[0] + (nx - 0.5) * s,
                    o[1] + (ny - 0.5) * s,
                    o[2] + (nz - 0.5) * s,
                ],
            ),
            LatticeKind::Bcc => {
                let shift = if self.dims[2] > 1 { 0.5 } else { 0.0 };
                (
                    [o[0] - s / 2.0, o[1] - s / 2.0, o[2] - s / 2.0],
                    [
                        o[0] + (nx - 0.5 + shift) * s,
                        o[1] + (ny - 0.5 + shift) * s,
                        o[2] + (nz - 1.0) * s / 2.0 + s / 2.0,
                    ],
                )
            }
        }
    }

    /// Half-extent of the Voronoi cell along a unit direction (its support
    /// function), used to bound the samples a cell can own.
    pub fn cell_half_extent(&self, dir: [f64; 3]) -> f64 {
        let mut m = dir.map(f64::abs);
        m.sort_by(|a, b| b.total_cmp(a));
        match self.kind {
            // Cube of side h: h/2 (|dx| + |dy| + |dz|).
            LatticeKind::Cc => self.spacing / 2.0 * (m[0] + m[1] + m[2]),
            // Truncated octahedron: vertices are the permutations of (a/2, a/4, 0).
            LatticeKind::Bcc => self.spacing * (m[0] / 2.0 + m[1] / 4.0),
        }
    }

    /// The f32 constants of the lookup.
    pub fn f32_constants(&self) -> LatticeF32 {
        LatticeF32 {
            origin: self.origin.map(|o| o as f32),
            inv_spacing: (1.0 / self.spacing) as f32,
        }
    }

    /// Nearest stored texel of a point given in lattice index coordinates
    /// `q = (x - origin) * inv_spacing` (f32). `None` when the nearest lattice
    /// point is not stored. Mirrors `nearest_texel` in `glsl/include/lattice.glsl`.
    pub fn nearest_texel(&self, q: [f32; 3]) -> Option<[u32; 3]> {
        let t = match self.kind {
            LatticeKind::Cc => nearest_cc(q),
            LatticeKind::Bcc => nearest_bcc(q),
        };
        let inside = (0..3).all(|c| t[c] >= 0 && (t[c] as i64) < i64::from(self.dims[c]));
        inside.then(|| t.map(|v| v as u32))
    }
}

/// Round-to-nearest on the integer lattice: `floor(q + 0.5)`.
fn nearest_cc(q: [f32; 3]) -> [i32; 3] {
    q.map(|v| (v + 0.5).floor() as i32)
}

/// Nearest BCC point in interleaved texel coordinates: the closer of the
/// nearest even point `round(q)` and the nearest odd point `floor(q) + 1/2`;
/// an exact tie goes to the even sub-lattice.
fn nearest_bcc(q: [f32; 3]) -> [i32; 3] {
    let even = q.map(|v| (v + 0.5).floor());
    let odd = q.map(|v| v.floor());
    let de = [q[0] - even[0], q[1] - even[1], q[2] - even[2]];
    let dodd = [
        q[0] - odd[0] - 0.5,
        q[1] - odd[1] - 0.5,
        q[2] - odd[2] - 0.5,
    ];
    // Sums in a fixed left-to-right order: the shader does the same.
    let d2e = de[0] * de[0] + de[1] * de[1] + de[2] * de[2];
    let d2o = dodd[0] * dodd[0] + dodd[1] * dodd[1] + dodd[2] * dodd[2];
    if d2e <= d2o {
        [even[0] as i32, even[1] as i32, 2 * even[2] as i32]
    } else {
        [odd[0] as i32, odd[1] as i32, 2 * odd[2] as i32 + 1]
    }
}

/// Lattice index coordinates of a world point, in f32 as the shaders compute them.
pub fn index_coords(c: &LatticeF32, p: [f32; 3]) -> [f32; 3] {
    [
        (p[0] - c.origin[0]) * c.inv_spacing,
        (p[1] - c.origin[1]) * c.inv_spacing,
        (p[2] - c.origin[2]) * c.inv_spacing,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bcc_sizes_match_design() {
        let h = 2.0 / 128.0;
        let eq = Lattice::for_box(
            LatticeKind::Bcc,
            2.0,
            2.0,
            LatticeKind::Bcc.comparable_spacing(h, false),
        )
        .unwrap();
        assert_eq!(eq.dims, [102, 102, 203]);
        let fewer = Lattice::for_box(
            LatticeKind::Bcc,
            2.0,
            2.0,
            LatticeKind::Bcc.comparable_spacing(h, true),
        )
        .unwrap();
        assert_eq!(fewer.dims, [91, 91, 181]);
    }

    #[test]
    fn centred_lattices_are_symmetric() {
        for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
            let l = Lattice::centred(kind, [5, 4, 7], 0.3).unwrap();
            let (lo, hi) = l.support_box();
            for c in 0..3 {
                assert!(
                    (lo[c] + hi[c]).abs() < 1e-12,
                    "{kind:?} axis {c}: {lo:?} {hi:?}"
                );
            }
        }
    }

    #[test]
    fn support_function_of_cells() {
        let l = Lattice::centred(LatticeKind::Bcc, [2, 2, 2], 1.0).unwrap();
        assert!((l.cell_half_extent([1.0, 0.0, 0.0]) - 0.5).abs() < 1e-15);
        let d = 1.0 / 3f64.sqrt();
        // Along a cube diagonal the hexagonal face sits at 3a/4 / sqrt(3).
        assert!((l.cell_half_extent([d, d, d]) - 0.75 * d).abs() < 1e-15);
        let c = Lattice::centred(LatticeKind::Cc, [2, 2, 2], 1.0).unwrap();
        assert!((c.cell_half_extent([d, d, d]) - 1.5 * d).abs() < 1e-15);
    }
}
