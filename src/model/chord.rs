//! The chord model (DESIGN section 11): nearest neighbour without a step.
//!
//! As the step of the ray-marched nearest-neighbour model tends to zero,
//! its matrix tends to `a_ij = |ray_i ∩ cell_j|`, the length of the ray's
//! chord through the Voronoi cell. Cells are intersections of slabs: the
//! CC cube three (`|d_x|, |d_y|, |d_z| <= h/2`), the BCC truncated
//! octahedron seven (those three at `a/2` and `|±d_x ± d_y ± d_z| <= 3a/4`),
//! so a chord is `max(0, min of the slab exits - max of the slab entries)`.
//!
//! Everything here is the f32 twin of `glsl/include/chord.glsl`: the same
//! operations in the same order, on the same per-angle constants
//! ([`ChordEntry`], uploaded as the chord table), so that the GPU's forward
//! pass, its gather and this CPU reference weigh every (ray, cell) pair
//! with the same number, and the pair stays an exact transpose.
//!
//! Ties: a slab that a ray runs parallel to is an indicator, half open,
//! `-w <= n·d < w`, which on CC is the nearest-neighbour rounding
//! `floor(q + 1/2)` of the slice; so a ray that lies exactly in a face
//! belongs to one cell of the two, not both.

use crate::model::angles::AngleEntry;
use crate::model::lattice::{Lattice, LatticeKind};
use anyhow::{bail, Result};
use bytemuck::{Pod, Zeroable};

/// Which forward model turns the nearest-neighbour basis into a matrix.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Model {
    /// The ray march with step dt (DESIGN section 3): `a_ij = dt` times the
    /// number of samples in the cell. The paper's model; every kernel.
    #[default]
    Sampled,
    /// The exact chord length of each ray through each Voronoi cell
    /// (nearest neighbour only).
    Chord,
}

impl Model {
    /// Command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Model::Sampled => "sampled",
            Model::Chord => "chord",
        }
    }

    /// Parses `sampled` or `chord`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "sampled" => Ok(Model::Sampled),
            "chord" => Ok(Model::Chord),
            other => bail!("unknown model {other:?}; the choices are: sampled, chord"),
        }
    }
}

/// Below this a slab's normal is taken as perpendicular to the ray (the
/// slab becomes an indicator, its reciprocal stored as 0).
const PARALLEL: f32 = 1e-6;

/// Per angle, the slab normals' components along e_u and the reciprocals
/// of their components along e_d (0: parallel to the ray), computed once on
/// the host from the angle table's f32 cos and sin (std430: two vec4).
///
/// The x slab has `n·e_u = cos`, `n·e_d = -sin`; the y slab `sin`, `cos`.
/// BCC's diagonal slabs come in two in-plane families: A, `n = (1, 1, ±1)`,
/// with `n·e_u = cos + sin`, `n·e_d = cos - sin`; B, `n = (1, -1, ±1)`, with
/// `cos - sin` and `-(cos + sin)`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ChordEntry {
    pub inv_x: f32,
    pub inv_y: f32,
    pub along_u_a: f32,
    pub along_u_b: f32,
    pub inv_a: f32,
    pub inv_b: f32,
    pub pad: [f32; 2],
}

fn reciprocal(r: f32) -> f32 {
    if r.abs() < PARALLEL {
        0.0
    } else {
        (1.0 / f64::from(r)) as f32
    }
}

impl ChordEntry {
    /// The entry of one angle.
    pub fn new(e: &AngleEntry) -> Self {
        let (c, s) = (e.cos, e.sin);
        ChordEntry {
            inv_x: reciprocal(-s),
            inv_y: reciprocal(c),
            along_u_a: c + s,
            along_u_b: c - s,
            inv_a: reciprocal(c - s),
            inv_b: reciprocal(-(c + s)),
            pad: [0.0; 2],
        }
    }
}

/// The parameter interval `[lo, hi]` of a ray, narrowed slab by slab.
struct Interval {
    lo: f32,
    hi: f32,
}

impl Interval {
    fn new() -> Self {
        Interval {
            lo: -3.0e38,
            hi: 3.0e38,
        }
    }

    /// Narrows to where `-w <= p + r t < w` (`inv_r = 1 / r`, or 0 when the
    /// ray runs parallel to the slab); false when nothing is left of a
    /// parallel slab.
    fn clip(&mut self, p: f32, inv_r: f32, w: f32) -> bool {
        if inv_r == 0.0 {
            return p >= -w && p < w;
        }
        let t1 = (-w - p) * inv_r;
        let t2 = (w - p) * inv_r;
        self.lo = self.lo.max(t1.min(t2));
        self.hi = self.hi.min(t1.max(t2));
        true
    }

    fn length(&self) -> f32 {
        (self.hi - self.lo).max(0.0)
    }
}

/// The chord of a ray through a CC cell of spacing `spacing`, in the cell's
/// slice, `du` = the ray's u minus the cell centre's (the in-plane square).
pub fn chord_cc(e: &AngleEntry, c: &ChordEntry, spacing: f32, du: f32) -> f32 {
    let half = 0.5 * spacing;
    let mut t = Interval::new();
    if !t.clip(du * e.cos, c.inv_x, half) || !t.clip(du * e.sin, c.inv_y, half) {
        return 0.0;
    }
    t.length()
}

/// The chord of a ray through a BCC cell (truncated octahedron) of cubic
/// side `spacing`, offset `(du, dv)` from the cell centre on the detector.
pub fn chord_bcc(e: &AngleEntry, c: &ChordEntry, spacing: f32, du: f32, dv: f32) -> f32 {
    let half = 0.5 * spacing;
    let diagonal = 0.75 * spacing;
    if !(dv >= -half && dv < half) {
        return 0.0;
    }
    let mut t = Interval::new();
    let pa = du * c.along_u_a;
    let pb = du * c.along_u_b;
    if !t.clip(du * e.cos, c.inv_x, half)
        || !t.clip(du * e.sin, c.inv_y, half)
        || !t.clip(pa + dv, c.inv_a, diagonal)
        || !t.clip(pa - dv, c.inv_a, diagonal)
        || !t.clip(pb + dv, c.inv_b, diagonal)
        || !t.clip(pb - dv, c.inv_b, diagonal)
    {
        return 0.0;
    }
    t.length()
}

/// The slice of a CC ray at height `v`: `floor((v - o_z) / h + 1/2)` in f32
/// (the nearest-neighbour rounding), or `None` outside the lattice.
pub fn cc_slice(origin_z: f32, inv_spacing: f32, nz: u32, v: f32) -> Option<u32> {
    let q = (v - origin_z) * inv_spacing;
    let k = (q + 0.5).floor() as i64;
    (0..i64::from(nz)).contains(&k).then_some(k as u32)
}

/// World position of texel `t` in f32 (`texel_position` in
/// `glsl/include/lattice.glsl`).
pub fn texel_position_f32(
    lattice: &Lattice,
    origin: [f32; 3],
    spacing: f32,
    t: [u32; 3],
) -> [f32; 3] {
    let d = match lattice.kind {
        LatticeKind::Cc => t.map(|v| v as f32),
        LatticeKind::Bcc => {
            let odd = (t[2] & 1) as f32 * 0.5;
            [t[0] as f32 + odd, t[1] as f32 + odd, t[2] as f32 * 0.5]
        }
    };
    [
        origin[0] + spacing * d[0],
        origin[1] + spacing * d[1],
        origin[2] + spacing * d[2],
    ]
}

/// A point's coordinate along e_u, `x cos + y sin` (`point_u` in chord.glsl).
pub fn point_u(e: &AngleEntry, x: [f32; 3]) -> f32 {
    x[0] * e.cos + x[1] * e.sin
}
