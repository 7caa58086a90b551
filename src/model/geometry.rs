//! Parallel-beam geometry and the ray-sample grid (DESIGN sections 1 and 3).
//!
//! Projection `k` at angle `theta_k` has detector axes
//! `e_u = (cos t, sin t, 0)`, `e_v = (0, 0, 1)` and ray direction
//! `e_d = (-sin t, cos t, 0)`. Ray `(k, a, b)` carries samples
//! `x_s = u_a e_u + v_b e_v + t_s e_d` with `t_s = -R + (s + 1/2) dt` on a grid
//! that is global per angle. Everything a pass needs to place a sample is in
//! [`SamplingConstants`] (uploaded verbatim as the shaders' uniform block) and
//! the per-angle table [`AngleEntry`]; the f32 arithmetic of
//! [`Sampling::sample_coords`] is the one of `glsl/include/sampling.glsl`.

pub use crate::model::angles::{AngleEntry, ViewEntry};
use crate::model::chord::{self, ChordEntry, Model};
use crate::model::kernel::Kernel;
use crate::model::lattice::{Lattice, LatticeF32, LatticeKind};
use anyhow::{ensure, Result};
use bytemuck::{Pod, Zeroable};

/// Largest number of values in one projection set (2^31, 8 GiB of f32).
pub const MAX_DATA: u64 = 1 << 31;

/// Largest sample index for which `float(s)` is exact.
const MAX_SAMPLES_PER_RAY: u64 = 1 << 24;

/// A parallel-beam acquisition: angles and a flat detector.
#[derive(Clone, Debug, PartialEq)]
pub struct ParallelBeam {
    /// Projection angles in radians.
    pub angles: Vec<f64>,
    /// Detector columns (u).
    pub nu: u32,
    /// Detector rows (v, along the rotation axis z).
    pub nv: u32,
    /// Pixel pitch along u and v.
    pub pixel_size: [f64; 2],
    /// Detector centre offset `[u_off, v_off]` (centre of rotation).
    pub center_offset: [f64; 2],
}

impl ParallelBeam {
    /// `m` angles evenly spread over 360 degrees, `theta_k = 2 pi k / m`.
    pub fn full_circle(m: u32) -> Vec<f64> {
        (0..m)
            .map(|k| 2.0 * std::f64::consts::PI * f64::from(k) / f64::from(m))
            .collect()
    }

    /// The standard test acquisition: `m` angles over 360 degrees on an
    /// `n` x `n` detector covering [-1, 1]^2 (pitch 2/n), no offset.
    pub fn unit_square(m: u32, n: u32) -> Self {
        let pitch = 2.0 / f64::from(n);
        ParallelBeam {
            angles: Self::full_circle(m),
            nu: n,
            nv: n,
            pixel_size: [pitch, pitch],
            center_offset: [0.0, 0.0],
        }
    }

    /// Checks every field; the message names the offending field and value.
    pub fn validate(&self) -> Result<()> {
        ensure!(
            !self.angles.is_empty(),
            "angles: at least one angle is needed"
        );
        if let Some((k, a)) = self.angles.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            anyhow::bail!("angles[{k}] = {a} is not a finite number");
        }
        ensure!(
            self.nu > 0 && self.nv > 0,
            "detector shape must be positive, got Nv = {}, Nu = {}",
            self.nv,
            self.nu
        );
        for (name, v) in [("du", self.pixel_size[0]), ("dv", self.pixel_size[1])] {
            ensure!(
                v.is_finite() && v > 0.0,
                "pixel_size {name} must be positive and finite, got {v}"
            );
        }
        for (name, v) in [("u", self.center_offset[0]), ("v", self.center_offset[1])] {
            ensure!(
                v.is_finite(),
                "center_offset {name} must be finite, got {v}"
            );
        }
        let values = self.angles.len() as u64 * u64::from(self.nu) * u64::from(self.nv);
        ensure!(
            values <= MAX_DATA,
            "{} angles of {} x {} pixels are {values} values, beyond the limit of {MAX_DATA}",
            self.angles.len(),
            self.nu,
            self.nv
        );
        Ok(())
    }

    /// Number of detector pixels in one projection.
    pub fn pixels_per_view(&self) -> usize {
        self.nu as usize * self.nv as usize
    }

    /// Number of values in the whole projection stack `[M, Nv, Nu]`.
    pub fn len(&self) -> usize {
        self.angles.len() * self.pixels_per_view()
    }

    /// True when there is no datum (never for a validated geometry).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Centre of detector column `a` along u.
    pub fn u(&self, a: u32) -> f64 {
        (f64::from(a) - (f64::from(self.nu) - 1.0) / 2.0) * self.pixel_size[0]
            + self.center_offset[0]
    }

    /// Centre of detector row `b` along v.
    pub fn v(&self, b: u32) -> f64 {
        (f64::from(b) - (f64::from(self.nv) - 1.0) / 2.0) * self.pixel_size[1]
            + self.center_offset[1]
    }

    /// World width and height of the detector, `(Nu du, Nv dv)`.
    pub fn extent(&self) -> (f64, f64) {
        (
            f64::from(self.nu) * self.pixel_size[0],
            f64::from(self.nv) * self.pixel_size[1],
        )
    }
}

/// Uniform block shared by every pass (std140: scalars only, 16-byte rows).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SamplingConstants {
    pub nu: u32,
    pub nv: u32,
    pub n_angles: u32,
    pub n_samples: u32,

    pub nx: u32,
    pub ny: u32,
    pub nz: u32,
    /// Rays per pixel along each detector axis (r: r x r rays per pixel).
    pub rays: u32,

    pub du: f32,
    pub dv: f32,
    pub u0: f32,
    pub v0: f32,

    pub dt: f32,
    pub t0: f32,
    pub inv_du: f32,
    pub inv_dv: f32,

    pub inv_dt: f32,
    /// Slack added to every conservative bound (clip boxes, footprints).
    pub margin: f32,
    /// Half-extent of a cell along z (e_v).
    pub cell_half_v: f32,
    pub spacing: f32,

    pub origin_x: f32,
    pub origin_y: f32,
    pub origin_z: f32,
    pub inv_spacing: f32,

    pub box_lo_x: f32,
    pub box_lo_y: f32,
    pub box_lo_z: f32,
    /// Sub-ray pitch along u, du / r.
    pub sub_du: f32,

    pub box_hi_x: f32,
    pub box_hi_y: f32,
    pub box_hi_z: f32,
    /// Sub-ray pitch along v, dv / r.
    pub sub_dv: f32,

    /// A slab (src/engine/slabs.rs): the whole problem's detector row and
    /// storage slice of the engine's row 0 and slice 0. Every position is
    /// computed from these global indices, so that a slab's f32 values are
    /// the whole problem's to the bit; storage indices are the slab's own
    /// (0 for the whole problem).
    pub row_offset: u32,
    pub slice_offset: u32,
    /// The slab's own rows `[owned_row_lo, owned_row_hi)` and storage
    /// slices `[owned_slice_lo, owned_slice_hi)`, in its storage indices:
    /// only theirs count in the log-likelihood, the projection total, the
    /// safety counts and the figures of merit (every row and slice for the
    /// whole problem).
    pub owned_row_lo: u32,
    pub owned_row_hi: u32,
    pub owned_slice_lo: u32,
    pub owned_slice_hi: u32,
    pub slab_pad0: u32,
    pub slab_pad1: u32,
}

/// A geometry, a lattice and a step: everything that places ray samples.
#[derive(Clone, Debug)]
pub struct Sampling {
    pub geometry: ParallelBeam,
    pub lattice: Lattice,
    pub dt: f64,
    /// The forward projector's basis function.
    pub kernel: Kernel,
    /// How the basis becomes a matrix: sampled with step `dt`, or the
    /// exact chords of the nearest-neighbour cells ([`Sampling::with_model`]).
    pub model: Model,
    pub constants: SamplingConstants,
    pub angle_table: Vec<AngleEntry>,
    /// Per angle, the chord model's slab constants (uploaded for every
    /// model; only the chord passes read them).
    pub chord_table: Vec<ChordEntry>,
    /// Per-view geometry ([`Sampling::with_views`]): each view's frame,
    /// which then places every sample instead of the angle table's circular
    /// orbit. `None` for the circular orbit.
    pub views: Option<Vec<ViewEntry>>,
    pub(crate) lookup: LatticeF32,
}

/// The point at t = 0 of the ray through `(u, v)` of view `w`, in f32 as
/// `view_ray_origin` in glsl/include/sampling.glsl: each sample of the ray
/// is this plus `t` times the ray.
fn view_ray_origin(w: &ViewEntry, u: f32, v: f32) -> [f32; 3] {
    std::array::from_fn(|i| w.origin[i] + u * w.u_axis[i] + v * w.v_axis[i])
}

/// The margin and the global sample grid `(margin, n_samples, t0)` of rays
/// that must cover a domain of `radius` about the origin with step `dt`.
fn ray_grid(radius: f64, spacing: f64, dt: f64) -> Result<(f64, u64, f64)> {
    let margin = 1e-3 * spacing + 1e-5 * radius;
    let r = radius + 2.0 * margin;
    let n_samples = (2.0 * r / dt).ceil() as u64;
    ensure!(
        n_samples <= MAX_SAMPLES_PER_RAY,
        "step dt = {dt} needs {n_samples} samples per ray over a domain of radius {radius:.4} (limit {MAX_SAMPLES_PER_RAY})"
    );
    Ok((margin, n_samples, -r + dt / 2.0))
}

impl Sampling {
    /// The pairs of opposite angles `(k, k')` (theta' = theta + pi) whose rays
    /// the chord model weighs alike, to the bit: the angle table's f32 cos and
    /// sin of k' are exactly those of k negated, and the detector is mirrored
    /// about the axis (every sub-ray's u of pixel a is exactly minus that of
    /// the mirrored sub-ray of pixel Nu - 1 - a). Then a cell's chord for pixel
    /// a at k' is its chord for pixel Nu - 1 - a at k (every slab's offset and
    /// parameter interval only change sign), so one projection serves both
    /// angles. Empty when the detector is not mirrored; each angle is in one
    /// pair at most, the first its lower index.
    pub fn opposite_angle_pairs(&self) -> Vec<(usize, usize)> {
        let sampling = self;
        if sampling.views.is_some() {
            return Vec::new();
        }
        let g = &sampling.geometry;
        let r = sampling.constants.rays;
        for a in 0..g.nu {
            let mine = sampling.sub_rays(a, 0);
            let theirs = sampling.sub_rays(g.nu - 1 - a, 0);
            // Sub-ray i of one is sub-ray r - 1 - i of the other along u.
            for i in 0..r as usize {
                // Exact equality (an offset of +0 and -0 give the same chords).
                if mine[i].0 != -theirs[r as usize - 1 - i].0 {
                    return Vec::new();
                }
            }
        }
        let table = &sampling.angle_table;
        let mut taken = vec![false; table.len()];
        let mut pairs = Vec::new();
        for k in 0..table.len() {
            if taken[k] {
                continue;
            }
            let partner = (k + 1..table.len()).find(|&j| {
                // Exact equality: +0 and -0 give the same chords.
                !taken[j] && table[j].cos == -table[k].cos && table[j].sin == -table[k].sin
            });
            if let Some(j) = partner {
                taken[k] = true;
                taken[j] = true;
                pairs.push((k, j));
            }
        }
        pairs
    }

    /// Builds the sample grid; `dt` is the step along each ray in world units.
    pub fn new(geometry: ParallelBeam, lattice: Lattice, dt: f64) -> Result<Self> {
        Self::with_kernel(geometry, lattice, dt, Kernel::Nearest)
    }

    /// As [`Sampling::new`], for the forward projector's kernel: rays are
    /// clipped to the kernel's support and the gather's footprints bound it.
    pub fn with_kernel(
        geometry: ParallelBeam,
        lattice: Lattice,
        dt: f64,
        kernel: Kernel,
    ) -> Result<Self> {
        if !Kernel::available(lattice.kind).contains(&kernel) {
            anyhow::bail!(
                "kernel {} does not exist on the {} lattice",
                kernel.name(),
                lattice.kind.name()
            );
        }
        geometry.validate()?;
        ensure!(
            dt.is_finite() && dt > 0.0,
            "step dt must be positive and finite, got {dt}"
        );
        let (lo, hi) = support_box(&lattice, kernel);
        let half_extent = |d: [f64; 3]| support_half_extent(&lattice, kernel, d);
        let radius = [
            (lo[0], lo[1]),
            (lo[0], hi[1]),
            (hi[0], lo[1]),
            (hi[0], hi[1]),
        ]
        .iter()
        .map(|&(x, y)| x.hypot(y))
        .fold(0.0, f64::max);
        let (margin, n_samples, t0) = ray_grid(radius, lattice.spacing, dt)?;
        let angle_table = geometry
            .angles
            .iter()
            .map(|&theta| {
                // The f64 sine of pi and cosine of pi/2 are 1e-16, not 0:
                // snapping such values makes the axis directions exact, and
                // opposite angles' entries exact negatives of each other
                // (Sampling::opposite_angle_pairs).
                let snap = |v: f64| if v.abs() < 1e-12 { 0.0 } else { v };
                let (s, c) = theta.sin_cos();
                let (s, c) = (snap(s), snap(c));
                AngleEntry {
                    cos: c as f32,
                    sin: s as f32,
                    cell_half_u: half_extent([c, s, 0.0]) as f32,
                    cell_half_t: half_extent([-s, c, 0.0]) as f32,
                }
            })
            .collect::<Vec<AngleEntry>>();
        let chord_table = angle_table.iter().map(ChordEntry::new).collect();
        let f = |v: f64| v as f32;
        let [du, dv] = geometry.pixel_size;
        let lookup = lattice.f32_constants();
        let constants = SamplingConstants {
            nu: geometry.nu,
            nv: geometry.nv,
            n_angles: geometry.angles.len() as u32,
            n_samples: n_samples as u32,
            nx: lattice.dims[0],
            ny: lattice.dims[1],
            nz: lattice.dims[2],
            du: f(du),
            dv: f(dv),
            u0: f(geometry.u(0)),
            v0: f(geometry.v(0)),
            dt: f(dt),
            t0: f(t0),
            inv_du: f(1.0 / du),
            inv_dv: f(1.0 / dv),
            inv_dt: f(1.0 / dt),
            margin: f(margin),
            cell_half_v: f(half_extent([0.0, 0.0, 1.0])),
            spacing: f(lattice.spacing),
            origin_x: lookup.origin[0],
            origin_y: lookup.origin[1],
            origin_z: lookup.origin[2],
            inv_spacing: lookup.inv_spacing,
            box_lo_x: f(lo[0]),
            box_lo_y: f(lo[1]),
            box_lo_z: f(lo[2]),
            box_hi_x: f(hi[0]),
            box_hi_y: f(hi[1]),
            box_hi_z: f(hi[2]),
            rays: 1,
            sub_du: f(du),
            sub_dv: f(dv),
            row_offset: 0,
            slice_offset: 0,
            owned_row_lo: 0,
            owned_row_hi: geometry.nv,
            owned_slice_lo: 0,
            owned_slice_hi: lattice.dims[2],
            slab_pad0: 0,
            slab_pad1: 0,
        };
        Ok(Sampling {
            geometry,
            lattice,
            dt,
            kernel,
            model: Model::Sampled,
            constants,
            angle_table,
            chord_table,
            views: None,
            lookup,
        })
    }

    /// The same problem on a per-view geometry: every view's frame from
    /// `vectors` (ASTRA's `parallel3d_vec`, [`crate::model::vectors`]) on
    /// this geometry's detector, and rays long enough for the support box
    /// seen from any direction. The angle table stays the nominal orbit's,
    /// which only orders and names the views. The sampled model only: the
    /// chord model's cell walk is written for rays in planes z = v.
    pub fn with_views(mut self, vectors: &crate::model::vectors::ViewVectors) -> Result<Self> {
        ensure!(
            self.model == Model::Sampled,
            "per-view geometry runs the sampled model, not the chord model (its cell walk is \
             written for rays that stay in a plane z = v)"
        );
        let (lo, hi) = support_box(&self.lattice, self.kernel);
        let mut radius = 0.0f64;
        for x in [lo[0], hi[0]] {
            for y in [lo[1], hi[1]] {
                for z in [lo[2], hi[2]] {
                    radius = radius.max((x * x + y * y + z * z).sqrt());
                }
            }
        }
        let (margin, n_samples, t0) = ray_grid(radius, self.lattice.spacing, self.dt)?;
        let (lattice, kernel) = (&self.lattice, self.kernel);
        let frames = vectors.frames(
            &self.geometry,
            |d| support_half_extent(lattice, kernel, d),
            margin,
        )?;
        self.constants.margin = margin as f32;
        self.constants.n_samples = n_samples as u32;
        self.constants.t0 = t0 as f32;
        self.views = Some(frames);
        Ok(self)
    }

    /// The same problem under another forward model. The chord model is
    /// nearest neighbour's exact limit, so it needs that kernel; its
    /// matrix does not depend on `dt`.
    pub fn with_model(mut self, model: Model) -> Result<Self> {
        ensure!(
            model == Model::Sampled || self.views.is_none(),
            "the chord model runs a circular orbit only, not a per-view geometry"
        );
        ensure!(
            model == Model::Sampled || self.kernel == Kernel::Nearest,
            "the chord model exists for the nearest-neighbour kernel (nn) only, not {}",
            self.kernel.name()
        );
        self.model = model;
        Ok(self)
    }

    /// Each datum becomes the mean of `r x r` rays through its pixel.
    pub fn with_rays_per_pixel(mut self, r: u32) -> Result<Self> {
        ensure!(
            (1..=16).contains(&r),
            "rays per pixel must be 1 to 16 along each axis, got {r}"
        );
        let [du, dv] = self.geometry.pixel_size;
        self.constants.rays = r;
        self.constants.sub_du = (du / f64::from(r)) as f32;
        self.constants.sub_dv = (dv / f64::from(r)) as f32;
        Ok(self)
    }

    /// Number of samples on every ray's global grid.
    pub fn samples_per_ray(&self) -> u32 {
        self.constants.n_samples
    }

    /// Detector coordinates `(u, v)` of pixel `(a, b)` in f32.
    pub fn pixel_uv(&self, a: u32, b: u32) -> (f32, f32) {
        let c = &self.constants;
        (a as f32 * c.du + c.u0, b as f32 * c.dv + c.v0)
    }

    /// Lattice index coordinates of sample `s` on the ray through `(u, v)`
    /// at angle `k`, in f32 with the operation order of the shaders.
    pub fn sample_coords(&self, k: usize, u: f32, v: f32, s: u32) -> [f32; 3] {
        let c = &self.constants;
        let t = s as f32 * c.dt + c.t0;
        if let Some(views) = &self.views {
            // view_sample_coords in glsl/include/sampling.glsl.
            let w = &views[k];
            let o = view_ray_origin(w, u, v);
            let x: [f32; 3] = std::array::from_fn(|i| o[i] + t * w.ray[i]);
            return crate::model::lattice::index_coords(&self.lookup, x);
        }
        let e = &self.angle_table[k];
        let x = u * e.cos - t * e.sin;
        let y = u * e.sin + t * e.cos;
        crate::model::lattice::index_coords(&self.lookup, [x, y, v])
    }

    /// Conservative range of samples `[lo, hi]` of ray `(k, u, v)` that can
    /// fall inside the lattice's support box; `None` when the ray misses it.
    /// Mirrors `ray_sample_range` in `glsl/include/sampling.glsl`.
    pub fn ray_sample_range(&self, k: usize, u: f32, v: f32) -> Option<(u32, u32)> {
        let c = &self.constants;
        if let Some(views) = &self.views {
            return self.view_sample_range(&views[k], u, v);
        }
        let e = &self.angle_table[k];
        let m = c.margin;
        if v < c.box_lo_z - m || v > c.box_hi_z + m {
            return None;
        }
        let mut t_in = f32::NEG_INFINITY;
        let mut t_out = f32::INFINITY;
        // x(t) = u cos - t sin
        let px = u * e.cos;
        if e.sin.abs() > 1e-6 {
            let t1 = (px - (c.box_hi_x + m)) / e.sin;
            let t2 = (px - (c.box_lo_x - m)) / e.sin;
            t_in = t_in.max(t1.min(t2));
            t_out = t_out.min(t1.max(t2));
        } else if px < c.box_lo_x - m || px > c.box_hi_x + m {
            return None;
        }
        // y(t) = u sin + t cos
        let py = u * e.sin;
        if e.cos.abs() > 1e-6 {
            let t1 = (c.box_lo_y - m - py) / e.cos;
            let t2 = (c.box_hi_y + m - py) / e.cos;
            t_in = t_in.max(t1.min(t2));
            t_out = t_out.min(t1.max(t2));
        } else if py < c.box_lo_y - m || py > c.box_hi_y + m {
            return None;
        }
        self.samples_between(t_in, t_out)
    }

    /// The samples `[lo, hi]` of the global grid that cover `[t_in,
    /// t_out]`, conservatively; `None` when none does (`samples_between` in
    /// glsl/include/sampling.glsl).
    fn samples_between(&self, t_in: f32, t_out: f32) -> Option<(u32, u32)> {
        let c = &self.constants;
        if t_in > t_out {
            return None;
        }
        let lo = ((t_in - c.t0) * c.inv_dt).floor().max(0.0);
        let hi = ((t_out - c.t0) * c.inv_dt)
            .ceil()
            .min(c.n_samples as f32 - 1.0);
        (lo <= hi).then_some((lo as u32, hi as u32))
    }

    /// [`Sampling::ray_sample_range`] of a per-view geometry: the ray
    /// through `(u, v)` of view `w` clipped to the support box on all three
    /// axes. Mirrors `view_sample_range` in `glsl/include/sampling.glsl`.
    fn view_sample_range(&self, w: &ViewEntry, u: f32, v: f32) -> Option<(u32, u32)> {
        let c = &self.constants;
        let m = c.margin;
        let lo = [c.box_lo_x - m, c.box_lo_y - m, c.box_lo_z - m];
        let hi = [c.box_hi_x + m, c.box_hi_y + m, c.box_hi_z + m];
        let mut t_in = f32::NEG_INFINITY;
        let mut t_out = f32::INFINITY;
        let origin = view_ray_origin(w, u, v);
        for i in 0..3 {
            let o = origin[i];
            let d = w.ray[i];
            if d.abs() > 1e-6 {
                let t1 = (lo[i] - o) / d;
                let t2 = (hi[i] - o) / d;
                t_in = t_in.max(t1.min(t2));
                t_out = t_out.min(t1.max(t2));
            } else if o < lo[i] || o > hi[i] {
                return None;
            }
        }
        self.samples_between(t_in, t_out)
    }

    /// Calls `visit(texel_index, a_ij)` for the matrix entries of row
    /// `(k, a, b)`: for the sampled model `dt` times each sample's weight
    /// (a cell met by n samples is visited n times), for the chord model
    /// each cell's chord; both shared among the r x r sub-rays.
    pub fn for_each_matrix_entry(
        &self,
        k: usize,
        a: u32,
        b: u32,
        mut visit: impl FnMut(usize, f64),
    ) {
        match self.model {
            Model::Sampled => {
                self.for_each_sample_weight(k, a, b, |j, w| visit(j, self.dt * f64::from(w)))
            }
            Model::Chord => {
                let share = 1.0 / f64::from(self.constants.rays * self.constants.rays);
                for (u, v) in self.sub_rays(a, b) {
                    self.for_each_chord(k, u, v, |j, w| visit(j, share * f64::from(w)));
                }
            }
        }
    }

    /// Every non-zero chord of the ray through `(u, v)` at angle `k`, by
    /// brute force over the slices the ray's height can meet (an oracle
    /// independent of the shaders' cell traversal).
    fn for_each_chord(&self, k: usize, u: f32, v: f32, mut visit: impl FnMut(usize, f32)) {
        let c = &self.constants;
        let (e, ce) = (&self.angle_table[k], &self.chord_table[k]);
        let origin = [c.origin_x, c.origin_y, c.origin_z];
        let [nx, ny, nz] = self.lattice.dims;
        let slices: Vec<u32> = match self.lattice.kind {
            LatticeKind::Cc => chord::cc_slice(c.origin_z, c.inv_spacing, nz, v)
                .into_iter()
                .collect(),
            LatticeKind::Bcc => (0..nz)
                .filter(|&kz| {
                    let z =
                        chord::texel_position_f32(&self.lattice, origin, c.spacing, [0, 0, kz])[2];
                    (v - z).abs() <= 0.51 * c.spacing
                })
                .collect(),
        };
        for kz in slices {
            for j in 0..ny {
                for i in 0..nx {
                    let t = [i, j, kz];
                    let x = chord::texel_position_f32(&self.lattice, origin, c.spacing, t);
                    let du = u - chord::point_u(e, x);
                    let w = match self.lattice.kind {
                        LatticeKind::Cc => chord::chord_cc(e, ce, c.spacing, du),
                        LatticeKind::Bcc => chord::chord_bcc(e, ce, c.spacing, du, v - x[2]),
                    };
                    if w > 0.0 {
                        visit(self.lattice.index(t), w);
                    }
                }
            }
        }
    }

    /// Calls `visit(texel_index, weight)` for every sample of every sub-ray
    /// of pixel `(a, b)` at angle `k` and every lattice point whose basis
    /// function is non-zero there, the weight shared among the r x r
    /// sub-rays: the discrete model's row `i` is `dt` times the sum.
    pub fn for_each_sample_weight(
        &self,
        k: usize,
        a: u32,
        b: u32,
        mut visit: impl FnMut(usize, f32),
    ) {
        let share = 1.0 / (self.constants.rays * self.constants.rays) as f32;
        for (u, v) in self.sub_rays(a, b) {
            if self.kernel == Kernel::Nearest {
                self.for_each_cell_on_ray(k, u, v, |j| visit(j, share));
            } else {
                self.for_each_weight_on_ray(k, u, v, |j, w| visit(j, w * share));
            }
        }
    }

    /// The centres `(u, v)` of the r x r sub-rays of pixel `(a, b)`, in f32
    /// as the shaders compute them (r = 1: the pixel centre, exactly).
    pub fn sub_rays(&self, a: u32, b: u32) -> Vec<(f32, f32)> {
        let c = &self.constants;
        let (u, v) = self.pixel_uv(a, b);
        let offset = |i: u32, sub: f32, pitch: f32| (i as f32 + 0.5) * sub - 0.5 * pitch;
        let mut out = Vec::with_capacity((c.rays * c.rays) as usize);
        for j in 0..c.rays {
            for i in 0..c.rays {
                out.push((u + offset(i, c.sub_du, c.du), v + offset(j, c.sub_dv, c.dv)));
            }
        }
        out
    }

    /// Kernel weights of every sample of the ray through `(u, v)` at angle `k`.
    fn for_each_weight_on_ray(&self, k: usize, u: f32, v: f32, mut visit: impl FnMut(usize, f32)) {
        let Some((lo, hi)) = self.ray_sample_range(k, u, v) else {
            return;
        };
        let r = self.kernel.radius() as i64;
        let dims = self.lattice.dims.map(i64::from);
        // Sub-lattices: CC has one; BCC's odd one is shifted by 1/2 and
        // stored in the odd slices.
        let shifts: &[f32] = match self.lattice.kind {
            LatticeKind::Cc => &[0.0],
            LatticeKind::Bcc => &[0.0, 0.5],
        };
        for s in lo..=hi {
            let q = self.sample_coords(k, u, v, s);
            for (odd, &shift) in shifts.iter().enumerate() {
                let base = q.map(|x| (x - shift).floor() as i64 - (r - 1));
                for tz in base[2]..base[2] + 2 * r {
                    for ty in base[1]..base[1] + 2 * r {
                        for tx in base[0]..base[0] + 2 * r {
                            let p = [tx as f32 + shift, ty as f32 + shift, tz as f32 + shift];
                            let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                            let t = match self.lattice.kind {
                                LatticeKind::Cc => [tx, ty, tz],
                                LatticeKind::Bcc => [tx, ty, 2 * tz + odd as i64],
                            };
                            if (0..3).any(|c| t[c] < 0 || t[c] >= dims[c]) {
                                continue;
                            }
                            let w = self.kernel.weight(d);
                            if w != 0.0 {
                                visit(self.lattice.index(t.map(|x| x as u32)), w);
                            }
                        }
                    }
                }
            }
        }
    }

    /// Calls `visit(texel_index)` for every sample of the ray through `(u, v)`
    /// at angle `k` whose nearest lattice point is stored, one call per
    /// sample (a cell met by n samples is visited n times).
    fn for_each_cell_on_ray(&self, k: usize, u: f32, v: f32, mut visit: impl FnMut(usize)) {
        let Some((lo, hi)) = self.ray_sample_range(k, u, v) else {
            return;
        };
        for s in lo..=hi {
            if let Some(t) = self.lattice.nearest_texel(self.sample_coords(k, u, v, s)) {
                visit(self.lattice.index(t));
            }
        }
    }
}

/// Box holding the support of `sum_j l_j phi(x - x_j)`: the Voronoi cells
/// for nearest neighbour, else the points' box grown by the kernel radius.
fn support_box(lattice: &Lattice, kernel: Kernel) -> ([f64; 3], [f64; 3]) {
    if kernel == Kernel::Nearest {
        return lattice.support_box();
    }
    let r = f64::from(kernel.radius()) * lattice.spacing;
    // The points' box: corner texels of the first and last two slices
    // (both BCC sub-lattices).
    let [nx, ny, nz] = lattice.dims;
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for k in [0, 1, nz.saturating_sub(2), nz - 1] {
        for j in [0, ny - 1] {
            for i in [0, nx - 1] {
                let p = lattice.position([i, j, k.min(nz - 1)]);
                for c in 0..3 {
                    lo[c] = lo[c].min(p[c]);
                    hi[c] = hi[c].max(p[c]);
                }
            }
        }
    }
    (lo.map(|v| v - r), hi.map(|v| v + r))
}

/// Half-extent along `dir` of one basis function's support.
fn support_half_extent(lattice: &Lattice, kernel: Kernel, dir: [f64; 3]) -> f64 {
    match kernel {
        Kernel::Nearest => lattice.cell_half_extent(dir),
        _ => kernel.support_half_extent(dir) * lattice.spacing,
    }
}
