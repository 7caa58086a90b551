//! Analytic ellipsoid phantoms with exact parallel-beam line integrals
//! (DESIGN section 7; table in `shared/reference/shepp-logan-3d.md`).
//!
//! Phantom files list one ellipsoid per line, eight numbers separated by
//! spaces or commas: `a b c x0 y0 z0 phi rho` (semi-axes, centre, rotation
//! about z in degrees, additive density), the columns of the Shepp-Logan
//! table. `#` starts a comment; blank lines are skipped.

use crate::model::geometry::ParallelBeam;
use crate::model::lattice::Lattice;
use anyhow::{bail, ensure, Context as _, Result};
use glam::{DMat3, DVec3};
use std::path::Path;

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

    /// `(a, b, c)` of the quadratic `a t^2 + b t + c = 0` whose roots are
    /// where the line `p + t d` meets the ellipsoid (in its unit frame).
    fn line_quadratic(&self, p: [f64; 3], d: [f64; 3]) -> (f64, f64, f64) {
        let m = self.unit_frame();
        let pp = m * (DVec3::from(p) - DVec3::from(self.centre));
        let dd = m * DVec3::from(d);
        (dd.dot(dd), 2.0 * pp.dot(dd), pp.dot(pp) - 1.0)
    }

    /// The parameters `[t0, t1]` of the line `p + t d` inside the
    /// ellipsoid, if it meets it.
    pub fn chord_interval(&self, p: [f64; 3], d: [f64; 3]) -> Option<(f64, f64)> {
        let (a, b, c) = self.line_quadratic(p, d);
        let disc = b * b - 4.0 * a * c;
        (disc > 0.0).then(|| {
            let root = disc.sqrt();
            ((-b - root) / (2.0 * a), (-b + root) / (2.0 * a))
        })
    }

    /// Length of the chord of the line `p + t d` (`|d| = 1`) through the ellipsoid.
    pub fn chord_length(&self, p: [f64; 3], d: [f64; 3]) -> f64 {
        let (a, b, c) = self.line_quadratic(p, d);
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

    /// The small-spheres test: spheres of radius `2 h` and density 1 on a
    /// cubic grid of pitch `6 h` filling [-0.75, 0.75]^3, so that every
    /// sphere lies well inside the domain and none touches another.
    pub fn small_spheres(h: f64) -> Self {
        let pitch = 6.0 * h;
        let n = (1.5 / pitch).floor() as i64;
        let mut ellipsoids = Vec::new();
        for k in -n / 2..=n / 2 {
            for j in -n / 2..=n / 2 {
                for i in -n / 2..=n / 2 {
                    ellipsoids.push(Ellipsoid {
                        semi_axes: [2.0 * h; 3],
                        centre: [i, j, k].map(|c| c as f64 * pitch),
                        phi_degrees: 0.0,
                        density: 1.0,
                    });
                }
            }
        }
        Phantom { ellipsoids }
    }

    /// Parses a phantom file (format in the module documentation).
    pub fn parse(text: &str, name: &str) -> Result<Self> {
        let mut ellipsoids = Vec::new();
        let rows = super::number_rows(text, name, 8, "a b c x0 y0 z0 phi rho")?;
        for (line, v) in rows {
            let at = || format!("{name}:{line}");
            for (k, axis) in ["a", "b", "c"].iter().enumerate() {
                ensure!(
                    v[k] > 0.0,
                    "{}: semi-axis {axis} = {} must be positive",
                    at(),
                    v[k]
                );
            }
            ellipsoids.push(Ellipsoid {
                semi_axes: [v[0], v[1], v[2]],
                centre: [v[3], v[4], v[5]],
                phi_degrees: v[6],
                density: v[7],
            });
        }
        ensure!(!ellipsoids.is_empty(), "{name}: no ellipsoid found");
        Ok(Phantom { ellipsoids })
    }

    /// A built-in phantom by name (`shepp-logan`, `small-spheres`, with `h`
    /// the CC spacing the spheres are sized for) or a phantom file.
    pub fn from_name(name: &str, h: f64) -> Result<Self> {
        match name {
            "shepp-logan" => Ok(Phantom::shepp_logan()),
            "small-spheres" => Ok(Phantom::small_spheres(h)),
            path if Path::new(path).is_file() => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("cannot read phantom file {path}"))?;
                Phantom::parse(&text, path)
            }
            other => bail!(
                "unknown phantom {other:?}: expected \"shepp-logan\", \"small-spheres\" or the path of a phantom file"
            ),
        }
    }

    /// Indices of the ellipsoids that contain `p`, as a bit set.
    fn membership(&self, p: [f64; 3]) -> u128 {
        self.ellipsoids
            .iter()
            .enumerate()
            .filter(|(_, e)| e.contains(p))
            .fold(0, |m, (i, _)| m | (1u128 << i.min(127)))
    }

    /// A homogeneous region for noise measurements: the lattice points whose
    /// whole ball of radius `clearance` lies inside exactly the ellipsoids
    /// `inside` (indices into the list) and no other. The ball is checked at
    /// its centre and on 3 shells in 78 directions (the axes, the cube diagonals
    /// and 64 spread over the sphere), a sampled test that is
    /// conservative for every feature wider than clearance / 8.
    pub fn region_mask(&self, lattice: &Lattice, inside: &[usize], clearance: f64) -> Vec<f32> {
        let want = inside.iter().fold(0u128, |m, &i| m | (1u128 << i.min(127)));
        // Fibonacci-sphere directions, plus the 6 axes and 8 cube diagonals.
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let mut dirs: Vec<DVec3> = (0..64)
            .map(|i| {
                let z = 1.0 - (2.0 * f64::from(i) + 1.0) / 64.0;
                let r = (1.0 - z * z).sqrt();
                let phi = golden * f64::from(i);
                DVec3::new(r * phi.cos(), r * phi.sin(), z)
            })
            .collect();
        for a in [DVec3::X, DVec3::Y, DVec3::Z] {
            dirs.extend([a, -a]);
        }
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    dirs.push(DVec3::new(sx, sy, sz).normalize());
                }
            }
        }
        (0..lattice.len())
            .map(|j| {
                let c = DVec3::from(lattice.position(lattice.texel(j)));
                let ok = self.membership(c.to_array()) == want
                    && [1.0 / 3.0, 2.0 / 3.0, 1.0].iter().all(|&f| {
                        dirs.iter()
                            .all(|d| self.membership((c + *d * (f * clearance)).to_array()) == want)
                    });
                if ok {
                    1.0
                } else {
                    0.0
                }
            })
            .collect()
    }

    /// The brain-matter region of the Shepp-Logan phantom (inside ellipsoid
    /// 2, outside 3 to 10), `clearance` away from every boundary.
    pub fn shepp_logan_brain(lattice: &Lattice, clearance: f64) -> Vec<f32> {
        Phantom::shepp_logan().region_mask(lattice, &[0, 1], clearance)
    }

    /// Largest density anywhere (sum of the positive densities: an upper bound).
    pub fn density_bound(&self) -> f64 {
        self.ellipsoids.iter().map(|e| e.density.max(0.0)).sum()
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

    /// [`Phantom::density`] with each ellipsoid's frame computed once, for
    /// evaluating many points (the same arithmetic, so the same values).
    pub fn density_fn(&self) -> impl Fn([f64; 3]) -> f64 + '_ {
        let frames: Vec<(DMat3, DVec3, f64)> = self
            .ellipsoids
            .iter()
            .map(|e| (e.unit_frame(), DVec3::from(e.centre), e.density))
            .collect();
        move |p: [f64; 3]| {
            frames
                .iter()
                .filter(|(m, c, _)| (*m * (DVec3::from(p) - *c)).length_squared() <= 1.0)
                .map(|(_, _, d)| d)
                .sum()
        }
    }

    /// Line integral along `p + t d`, `|d| = 1`.
    pub fn line_integral(&self, p: [f64; 3], d: [f64; 3]) -> f64 {
        self.ellipsoids
            .iter()
            .map(|e| e.density * e.chord_length(p, d))
            .sum()
    }

    /// The exact attenuated line integral along the ray `p + t d`, photons
    /// travelling along `d` to the detector (DESIGN section 12): `self`
    /// the activity and `mu` the attenuation, both piecewise constant
    /// along the ray between the ends of their ellipsoids' chords, so the
    /// integral is the finite sum over those segments, from the detector
    /// inwards, of `f_k T_k (1 - exp(-mu_k L_k)) / mu_k` (`f_k L_k` where
    /// `mu_k = 0`), `T_k` the transmission of the segments before k.
    pub fn attenuated_line_integral(&self, mu: &Phantom, p: [f64; 3], d: [f64; 3]) -> f64 {
        self.attenuated_slab_integrals(mu, p, d, &[f64::NEG_INFINITY, f64::INFINITY])[0]
    }

    /// [`Phantom::attenuated_line_integral`] split by depth: the part of
    /// the ray at t in each slab `[bounds[s], bounds[s + 1])` (t along `d`
    /// from `p`), each still attenuated by everything between it and the
    /// detector. Exact too: the slab bounds are more segment ends.
    pub fn attenuated_slab_integrals(
        &self,
        mu: &Phantom,
        p: [f64; 3],
        d: [f64; 3],
        bounds: &[f64],
    ) -> Vec<f64> {
        self.attenuated_slab_moments(mu, p, d, bounds)
            .iter()
            .map(|m| m[0])
            .collect()
    }

    /// [`Phantom::attenuated_slab_integrals`] with each slab's first moment
    /// too: `[integral of w, integral of (t - bounds[s]) w]` over slab s, w
    /// the attenuated activity along the ray (both exact).
    pub fn attenuated_slab_moments(
        &self,
        mu: &Phantom,
        p: [f64; 3],
        d: [f64; 3],
        bounds: &[f64],
    ) -> Vec<[f64; 2]> {
        let slabs = bounds.len().saturating_sub(1);
        let mut out = vec![[0.0; 2]; slabs];
        let chords = |ph: &Phantom| -> Vec<(f64, f64, f64)> {
            ph.ellipsoids
                .iter()
                .filter_map(|e| e.chord_interval(p, d).map(|(a, b)| (a, b, e.density)))
                .collect()
        };
        let (activity, attenuation) = (chords(self), chords(mu));
        if activity.is_empty() || slabs == 0 {
            return out;
        }
        let mut ends: Vec<f64> = activity
            .iter()
            .chain(&attenuation)
            .flat_map(|&(a, b, _)| [a, b])
            .collect();
        let (lo, hi) = (
            ends.iter().copied().fold(f64::INFINITY, f64::min),
            ends.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        );
        ends.extend(
            bounds
                .iter()
                .copied()
                .filter(|t| t.is_finite() && *t > lo && *t < hi),
        );
        ends.sort_by(f64::total_cmp);
        let density_at = |chords: &[(f64, f64, f64)], t: f64| -> f64 {
            chords
                .iter()
                .filter(|&&(a, b, _)| a <= t && t <= b)
                .map(|&(_, _, rho)| rho)
                .sum()
        };
        let mut transmission = 1.0;
        // From the detector (largest t) inwards.
        for w in ends.windows(2).rev() {
            let length = w[1] - w[0];
            if length <= 0.0 {
                continue;
            }
            let mid = 0.5 * (w[0] + w[1]);
            let (f, m) = (density_at(&activity, mid), density_at(&attenuation, mid));
            let kept = (-m * length).exp();
            // (1 - e^(-mL)) / m, with its limit L as m -> 0.
            let path = if m * length > 1e-12 {
                -(-m * length).exp_m1() / m
            } else {
                length
            };
            if let Some(s) = (0..slabs).find(|&s| bounds[s] <= mid && mid < bounds[s + 1]) {
                let weight = f * transmission;
                // The integral of (t - w[0]) e^(-m (w[1] - t)) over the
                // segment: L path - (1 - e^(-mL) (1 + mL)) / m^2.
                let ml = m * length;
                let tail = if ml > 1e-3 {
                    (1.0 - (-ml).exp() * (1.0 + ml)) / (m * m)
                } else {
                    length * length * (0.5 - ml / 3.0 + ml * ml / 8.0)
                };
                out[s][0] += weight * path;
                out[s][1] += weight * (length * path - tail + (w[0] - bounds[s]) * path);
            }
            transmission *= kept;
        }
        out
    }

    /// Exact projections through the collimator-detector response of
    /// parallel-hole SPECT (DESIGN section 12), attenuated by `mu` where
    /// given. Each ray's exact attenuated activity is split by depth: its
    /// exact integral and first moment over slabs of e_d between planes
    /// ([`Phantom::attenuated_slab_moments`]) share each slab between its
    /// two bounding planes linearly in depth, and each plane's detector
    /// image is blurred by the discrete Gaussian of `sigma(d)` at its depth
    /// `d = radii[k] - t` (cut at the detector's edge), then summed. The
    /// planes are close enough that the interpolated sigma^2 is within 1%
    /// of sigma(d)^2 (as the reconstruction's, but placed over the
    /// phantom's own reach, from exact integrals rather than lattice
    /// points). `r x r` rays per pixel as [`Phantom::project_supersampled`].
    pub fn project_collimated(
        &self,
        mu: Option<&Phantom>,
        geometry: &ParallelBeam,
        r: u32,
        collimator: crate::model::collimator::Collimator,
        radii: &[f64],
    ) -> Result<Vec<f64>> {
        use crate::model::collimator::AxisKernel;
        let m = geometry.angles.len();
        ensure!(
            radii.len() == 1 || radii.len() == m,
            "--radius: {} radii for {m} angles",
            radii.len()
        );
        let radius = |k: usize| radii[if radii.len() == 1 { 0 } else { k }];
        // The activity's reach from the axis (an ellipsoid turns about z
        // only: its x and y semi-axes bound it in the plane).
        let rho = self
            .ellipsoids
            .iter()
            .map(|e| e.centre[0].hypot(e.centre[1]) + e.semi_axes[0].max(e.semi_axes[1]))
            .fold(0.0f64, f64::max);
        for k in 0..m {
            ensure!(
                radius(k) > rho,
                "--radius: the detector face at {} from the axis (angle {k}) cuts the phantom, \
                 which reaches {rho:.4} from it",
                radius(k)
            );
        }
        let nearest = (0..m)
            .map(|k| radius(k) - rho)
            .fold(f64::INFINITY, f64::min);
        let pitch = geometry.pixel_size[0].min(geometry.pixel_size[1]);
        let widest = crate::model::collimator::widest_plane_spacing(collimator, nearest)
            .map_or(2.0 * rho, |w| w.max(pitch / 2.0));
        let slabs = ((2.0 * rho / widest).ceil() as usize).clamp(1, 512);
        let bounds: Vec<f64> = (0..=slabs)
            .map(|s| -rho + 2.0 * rho * s as f64 / slabs as f64)
            .collect();
        let width = 2.0 * rho / slabs as f64;
        let none = Phantom { ellipsoids: vec![] };
        let mu = mu.unwrap_or(&none);
        let (nu, nv) = (geometry.nu as usize, geometry.nv as usize);
        let [du, dv] = geometry.pixel_size;
        let mut out = Vec::with_capacity(geometry.len());
        for k in 0..m {
            // One view at a time: its planes' images, pixel major.
            let view = ParallelBeam {
                angles: vec![geometry.angles[k]],
                ..geometry.clone()
            };
            let planes = pixel_rays_with(&view, r, slabs + 1, |p, d| {
                let moments = self.attenuated_slab_moments(mu, p, d, &bounds);
                let mut at = vec![0.0; slabs + 1];
                for (s, [m0, m1]) in moments.into_iter().enumerate() {
                    at[s] += m0 - m1 / width;
                    at[s + 1] += m1 / width;
                }
                at
            });
            let mut image = vec![0.0; nu * nv];
            for (plane, &t) in bounds.iter().enumerate() {
                let s2 = collimator.sigma(radius(k) - t).powi(2);
                let kernels = [
                    AxisKernel::of_variance(s2 / (du * du)),
                    AxisKernel::of_variance(s2 / (dv * dv)),
                ];
                let values: Vec<f64> = (0..nu * nv)
                    .map(|i| planes[i * (slabs + 1) + plane])
                    .collect();
                let blurred = crate::model::collimator::blur_image(&values, [nu, nv], &kernels);
                for (sum, x) in image.iter_mut().zip(blurred) {
                    *sum += x;
                }
            }
            out.extend(image);
        }
        Ok(out)
    }

    /// Exact attenuated projections `[M][Nv][Nu]` of the activity `self`
    /// through the attenuation `mu` in `geometry`, each datum the mean of
    /// `r x r` rays through its pixel (as [`Phantom::project_supersampled`]).
    pub fn project_attenuated(&self, mu: &Phantom, geometry: &ParallelBeam, r: u32) -> Vec<f64> {
        pixel_rays(geometry, r, |p, d| self.attenuated_line_integral(mu, p, d))
    }

    /// Exact projections `[M][Nv][Nu]` of the phantom in `geometry`.
    pub fn project(&self, geometry: &ParallelBeam) -> Vec<f64> {
        self.project_supersampled(geometry, 1)
    }

    /// Projections where each datum is the mean of `r x r` exact line
    /// integrals through the pixel, at offsets `((i + 1/2)/r - 1/2)` pitches.
    pub fn project_supersampled(&self, geometry: &ParallelBeam, r: u32) -> Vec<f64> {
        pixel_rays(geometry, r, |p, d| self.line_integral(p, d))
    }

    /// Exact line integrals on a per-view geometry (`vkem simulate
    /// --geometry`): the mean of the r x r rays of every pixel of an `nu` x
    /// `nv` detector, pixel `(a, b)` of view k centred at `centre + (a -
    /// (nu-1)/2) u + (b - (nv-1)/2) v`, its rays along the view's `ray`.
    pub fn project_views(
        &self,
        vectors: &crate::model::vectors::ViewVectors,
        nu: u32,
        nv: u32,
        r: u32,
    ) -> Vec<f64> {
        view_rays(vectors, nu, nv, r, |p, d| self.line_integral(p, d))
    }

    /// Point samples of the density at every stored lattice point.
    pub fn sample(&self, lattice: &Lattice) -> Vec<f64> {
        (0..lattice.len())
            .map(|i| self.density(lattice.position(lattice.texel(i))))
            .collect()
    }
}

/// `ray(p, d)` for the r x r rays of every pixel of a circular orbit
/// (photons along `d`, from `p` on the plane through the axis), averaged
/// per pixel: the projections of any density with exact line integrals.
pub(crate) fn pixel_rays(
    geometry: &ParallelBeam,
    r: u32,
    ray: impl Fn([f64; 3], [f64; 3]) -> f64,
) -> Vec<f64> {
    pixel_rays_with(geometry, r, 1, |p, d| vec![ray(p, d)])
}

/// As [`pixel_rays`] for a ray function of `width` values (pixel
/// major: the pixel's `width` values together).
fn pixel_rays_with(
    geometry: &ParallelBeam,
    r: u32,
    width: usize,
    ray: impl Fn([f64; 3], [f64; 3]) -> Vec<f64>,
) -> Vec<f64> {
    let r = r.max(1);
    let offsets: Vec<f64> = (0..r)
        .map(|i| (f64::from(i) + 0.5) / f64::from(r) - 0.5)
        .collect();
    let [du, dv] = geometry.pixel_size;
    let weight = 1.0 / f64::from(r * r);
    let mut out = Vec::with_capacity(geometry.len() * width);
    for &theta in &geometry.angles {
        let (s, c) = theta.sin_cos();
        let d = [-s, c, 0.0];
        for b in 0..geometry.nv {
            for a in 0..geometry.nu {
                let mut sum = vec![0.0; width];
                for ov in &offsets {
                    let v = geometry.v(b) + ov * dv;
                    for ou in &offsets {
                        let u = geometry.u(a) + ou * du;
                        for (acc, x) in sum.iter_mut().zip(ray([u * c, u * s, v], d)) {
                            *acc += x;
                        }
                    }
                }
                out.extend(sum.iter().map(|x| x * weight));
            }
        }
    }
    out
}

/// `ray(p, d)` for the r x r rays of every pixel of a per-view geometry,
/// averaged per pixel: pixel `(a, b)` of view k centred at `centre + (a -
/// (nu-1)/2) u + (b - (nv-1)/2) v`, its rays along the view's `ray`.
pub(crate) fn view_rays(
    vectors: &crate::model::vectors::ViewVectors,
    nu: u32,
    nv: u32,
    r: u32,
    ray: impl Fn([f64; 3], [f64; 3]) -> f64,
) -> Vec<f64> {
    let r = r.max(1);
    let offsets: Vec<f64> = (0..r)
        .map(|i| (f64::from(i) + 0.5) / f64::from(r) - 0.5)
        .collect();
    let weight = 1.0 / f64::from(r * r);
    let (cu, cv) = ((f64::from(nu) - 1.0) / 2.0, (f64::from(nv) - 1.0) / 2.0);
    let mut out = Vec::with_capacity(vectors.views.len() * (nu * nv) as usize);
    for view in &vectors.views {
        let n = view.ray.iter().map(|x| x * x).sum::<f64>().sqrt();
        let d = view.ray.map(|x| x / n);
        for b in 0..nv {
            for a in 0..nu {
                let mut sum = 0.0;
                for ov in &offsets {
                    let sv = f64::from(b) - cv + ov;
                    for ou in &offsets {
                        let su = f64::from(a) - cu + ou;
                        let p: [f64; 3] = std::array::from_fn(|i| {
                            view.centre[i] + su * view.u[i] + sv * view.v[i]
                        });
                        sum += ray(p, d);
                    }
                }
                out.push(sum * weight);
            }
        }
    }
    out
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
    fn phantom_files_name_their_bad_lines() {
        let ok = Phantom::parse("# test\n0.5 0.4 0.3, 0 0 0, 10 1.0\n\n", "p.txt").unwrap();
        assert_eq!(ok.ellipsoids.len(), 1);
        assert_eq!(ok.ellipsoids[0].phi_degrees, 10.0);
        for (text, expect) in [
            ("0.5 0.4 0.3 0 0 0 10\n", "p.txt:1: expected 8 numbers"),
            ("# c\n0.5 0.4 0.3 0 0 0 10 x\n", "p.txt:2: column 8"),
            ("0.5 0 0.3 0 0 0 10 1\n", "p.txt:1: semi-axis b"),
            ("0.5 0.4 0.3 0 0 0 10 inf\n", "p.txt:1: column 8"),
            ("# nothing\n", "no ellipsoid"),
        ] {
            let e = format!("{:#}", Phantom::parse(text, "p.txt").unwrap_err());
            assert!(e.contains(expect), "{e:?} lacks {expect:?}");
        }
        let e = format!(
            "{:#}",
            Phantom::from_name("no-such-phantom", 0.1).unwrap_err()
        );
        assert!(e.contains("unknown phantom \"no-such-phantom\""), "{e}");
    }

    #[test]
    fn small_spheres_do_not_touch() {
        let p = Phantom::small_spheres(2.0 / 64.0);
        assert!(p.ellipsoids.len() >= 27);
        for (i, a) in p.ellipsoids.iter().enumerate() {
            for b in &p.ellipsoids[i + 1..] {
                let d = DVec3::from(a.centre).distance(DVec3::from(b.centre));
                assert!(d > a.semi_axes[0] + b.semi_axes[0]);
            }
            assert!(a.centre.iter().all(|c| c.abs() + a.semi_axes[0] < 1.0));
        }
    }

    #[test]
    fn brain_region_is_homogeneous_and_clear_of_edges() {
        let lattice =
            Lattice::for_box(crate::model::lattice::LatticeKind::Bcc, 2.0, 2.0, 0.05).unwrap();
        let mask = Phantom::shepp_logan_brain(&lattice, 0.06);
        let p = Phantom::shepp_logan();
        let mut n = 0;
        for (j, &m) in mask.iter().enumerate() {
            let x = lattice.position(lattice.texel(j));
            if m > 0.0 {
                n += 1;
                assert!((p.density(x) - 1.02).abs() < 1e-12);
                // Axis neighbours at the clearance are brain too, and so are
                // points in other directions at three quarters of it.
                for k in 0..3 {
                    for s in [-0.06, 0.06] {
                        let mut y = x;
                        y[k] += s;
                        assert!((p.density(y) - 1.02).abs() < 1e-12, "{x:?} is near an edge");
                    }
                }
                for d in [[0.3, 0.5, 0.812], [-0.7, 0.1, -0.707], [0.2, -0.9, 0.387]] {
                    let d = DVec3::from(d).normalize() * 0.045;
                    let y = (DVec3::from(x) + d).to_array();
                    assert!((p.density(y) - 1.02).abs() < 1e-12, "{x:?} is near an edge");
                }
            }
        }
        assert!(n > 1000, "region of {n} points");
    }

    #[test]
    fn shepp_logan_brain_density() {
        let p = Phantom::shepp_logan();
        assert!((p.density([0.0, -0.3, 0.2]) - 1.02).abs() < 1e-12);
        assert_eq!(p.density([0.95, 0.95, 0.95]), 0.0);
    }
}
