//! Per-view geometry as vectors: for each view the 12 numbers of ASTRA's
//! `parallel3d_vec`, the ray direction, the detector's centre, and the
//! steps from one pixel to the next along a row (u) and along a column
//! (v). Pixel `(a, b)` of view k is centred at
//! `centre + (a - (Nu-1)/2) u + (b - (Nv-1)/2) v`, and its ray runs along
//! `ray`, the direction photons travel towards the detector.
//!
//! vkem's own geometry is one such set: view k at angle theta has `ray =
//! e_d = (-sin theta, cos theta, 0)`, `u = du e_u = du (cos theta, sin
//! theta, 0)`, `v = (0, 0, dv)` and `centre = u_off e_u + v_off e_v` (any
//! multiple of e_d may be added: parallel rays do not see it). ASTRA's own
//! conversion of its angle theta has the same u and v and `ray = (sin
//! theta, -cos theta, 0)`, vkem's -e_d: the same line integrals, so such a
//! set is taken at ASTRA's theta, with its rays said to be reversed; the
//! side the detector is on matters for attenuation and the collimator,
//! which then refuse the set.
//!
//! [`ViewVectors::circular`] recognises the sets that are a circular orbit
//! about z with one centre offset, which the engine runs with all its
//! forms and skips; it names the first view that departs and how. Any
//! other set (per-view shifts, a tilted axis, rays out of the plane, a
//! slanted detector) runs on its views' frames ([`ViewVectors::frames`],
//! [`crate::model::geometry::Sampling::with_views`]), with the per-ray
//! forward pass and the per-point gathers.

use crate::model::angles::ViewEntry;
use crate::model::geometry::ParallelBeam;
use anyhow::{anyhow, bail, ensure, Context as _, Result};
use std::path::Path;

/// One view: ray direction, detector centre, pixel steps along u and v.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    pub ray: [f64; 3],
    pub centre: [f64; 3],
    pub u: [f64; 3],
    pub v: [f64; 3],
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

impl View {
    /// From ASTRA's row order: ray, centre, u, v.
    pub fn from_row(row: &[f64; 12]) -> View {
        let part = |i: usize| [row[i], row[i + 1], row[i + 2]];
        View {
            ray: part(0),
            centre: part(3),
            u: part(6),
            v: part(9),
        }
    }

    pub fn to_row(&self) -> [f64; 12] {
        let mut r = [0.0; 12];
        for (i, p) in [self.ray, self.centre, self.u, self.v].iter().enumerate() {
            r[3 * i..3 * i + 3].copy_from_slice(p);
        }
        r
    }
}

/// What [`ViewVectors::circular`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct Circular {
    pub geometry: ParallelBeam,
    /// Every ray runs along -e_d (ASTRA's convention), not vkem's +e_d.
    pub rays_reversed: bool,
}

/// What a set of vectors runs as ([`ViewVectors::resolve`]).
#[derive(Clone, Debug, PartialEq)]
pub enum Resolved {
    /// A circular orbit about z with one centre offset: the engine's own
    /// geometry, with every form and skip.
    Circular(Circular),
    /// Any other set: its nominal orbit ([`ViewVectors::nominal`]), whose
    /// views the sampling then takes, and why it is not a circular orbit.
    PerView { geometry: ParallelBeam, why: String },
}

/// A set of per-view vectors.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewVectors {
    pub views: Vec<View>,
}

impl ViewVectors {
    /// vkem's geometry as vectors.
    pub fn of(geometry: &ParallelBeam) -> ViewVectors {
        let [du, dv] = geometry.pixel_size;
        let [uo, vo] = geometry.center_offset;
        ViewVectors {
            views: geometry
                .angles
                .iter()
                .map(|&theta| {
                    let (s, c) = theta.sin_cos();
                    View {
                        ray: [-s, c, 0.0],
                        centre: [uo * c, uo * s, vo],
                        u: [du * c, du * s, 0.0],
                        v: [0.0, 0.0, dv],
                    }
                })
                .collect(),
        }
    }

    /// Parses a text file of one view per line, 12 numbers (ASTRA's
    /// order), separated by spaces, tabs or commas; `#` starts a comment.
    pub fn parse(file: &Path, text: &str) -> Result<ViewVectors> {
        let what = "a view: ray, detector centre, u, v as in ASTRA's parallel3d_vec";
        let views: Vec<View> =
            crate::model::number_rows(text, &file.display().to_string(), 12, what)?
                .into_iter()
                .map(|(_, row)| View::from_row(&row.try_into().expect("12 numbers")))
                .collect();
        ensure!(!views.is_empty(), "{}: no views", file.display());
        Ok(ViewVectors { views })
    }

    pub fn read(file: &Path) -> Result<ViewVectors> {
        let text = std::fs::read_to_string(file)
            .with_context(|| format!("cannot read {}", file.display()))?;
        ViewVectors::parse(file, &text)
    }

    /// The circular geometry these vectors describe, on a detector of `nu`
    /// x `nv` pixels: every view's ray and u in the xy-plane at right
    /// angles, v = (0, 0, dv), the same du, dv and centre offset for every
    /// view (to 1e-9 relative), theta the angle of u; the rays all along
    /// vkem's e_d or all against it. Otherwise an error naming the first
    /// view that departs and how.
    pub fn circular(&self, nu: u32, nv: u32) -> Result<Circular> {
        let first = &self.views[0];
        let du = norm(first.u);
        let dv = norm(first.v);
        ensure!(
            du > 0.0 && dv > 0.0,
            "view 0: the pixel steps u = {:?} and v = {:?} must not be zero",
            first.u,
            first.v
        );
        let tol = 1e-9;
        let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= tol * scale.max(1e-300);
        let mut angles = Vec::with_capacity(self.views.len());
        let mut offset = None;
        let mut reversed = None;
        for (k, view) in self.views.iter().enumerate() {
            let r = norm(view.ray);
            let why = |what: String| -> anyhow::Error { anyhow!("view {k}: {what}") };
            if r == 0.0 {
                bail!("view {k}: the ray direction {:?} is zero", view.ray);
            }
            if !close(view.ray[2], 0.0, r) || !close(view.u[2], 0.0, du) {
                return Err(why(format!(
                    "the ray {:?} or the row step u {:?} leaves the xy-plane (a tilted axis or \
                     an out-of-plane ray)",
                    view.ray, view.u
                )));
            }
            if !close(view.v[0], 0.0, dv) || !close(view.v[1], 0.0, dv) || !close(view.v[2], dv, dv)
            {
                return Err(why(format!(
                    "the column step v {:?} is not (0, 0, {dv}) as in view 0 (a tilted \
                     detector or another pitch)",
                    view.v
                )));
            }
            if !close(norm(view.u), du, du) {
                return Err(why(format!(
                    "the row step u {:?} is {} long, view 0's {du}",
                    view.u,
                    norm(view.u)
                )));
            }
            let d = [view.ray[0] / r, view.ray[1] / r];
            let e = [view.u[0] / du, view.u[1] / du];
            // vkem's e_u is e_d turned clockwise by 90 degrees: (d_y, -d_x);
            // ASTRA's rays are the other way.
            let along = close(e[0], d[1], 1.0) && close(e[1], -d[0], 1.0);
            let against = close(e[0], -d[1], 1.0) && close(e[1], d[0], 1.0);
            if !(along || against) {
                return Err(why(format!(
                    "the row step u {:?} is not at right angles to the ray {:?} in the xy-plane",
                    view.u, view.ray
                )));
            }
            match reversed {
                None => reversed = Some(against),
                Some(r0) if r0 != against => {
                    return Err(why(format!(
                        "its ray {:?} runs {} e_d, view 0's {} (the detector changes side)",
                        view.ray,
                        if against { "against" } else { "along" },
                        if r0 { "against" } else { "along" }
                    )))
                }
                Some(_) => {}
            }
            let theta = e[1].atan2(e[0]).rem_euclid(std::f64::consts::TAU);
            let (s, c) = theta.sin_cos();
            let this = [view.centre[0] * c + view.centre[1] * s, view.centre[2]];
            match offset {
                None => offset = Some(this),
                Some(o) => {
                    let [o0, o1]: [f64; 2] = o;
                    if !close(this[0], o0, du) || !close(this[1], o1, dv) {
                        return Err(why(format!(
                            "the detector centre {:?} sits at (u, v) = ({}, {}) from the axis, \
                             view 0's at ({o0}, {o1}) (a per-view shift)",
                            view.centre, this[0], this[1]
                        )));
                    }
                }
            }
            angles.push(theta);
        }
        let geometry = ParallelBeam {
            angles,
            nu,
            nv,
            pixel_size: [du, dv],
            center_offset: offset.expect("one view at least"),
        };
        geometry.validate()?;
        Ok(Circular {
            geometry,
            rays_reversed: reversed.expect("one view at least"),
        })
    }
}

fn scaled(a: [f64; 3], k: f64) -> [f64; 3] {
    a.map(|x| x * k)
}

fn minus(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `a` without its component along the unit vector `d`.
fn across(a: [f64; 3], d: [f64; 3]) -> [f64; 3] {
    minus(a, scaled(d, dot(a, d)))
}

impl ViewVectors {
    /// The geometry these vectors run as on a detector of `nu` x `nv`
    /// pixels: their circular orbit where they are one, else their nominal
    /// orbit with the reason (the first view that departs, and how).
    pub fn resolve(&self, nu: u32, nv: u32) -> Result<Resolved> {
        Ok(match self.circular(nu, nv) {
            Ok(found) => Resolved::Circular(found),
            Err(why) => Resolved::PerView {
                geometry: self.nominal(nu, nv)?,
                why: format!("{why:#}"),
            },
        })
    }

    /// The nominal circular geometry of a per-view set on a detector of
    /// `nu` x `nv` pixels: view 0's pitches, no centre offset, and as each
    /// view's angle that of its row step across the ray in the xy-plane.
    /// The engine places every sample from the views' frames
    /// ([`ViewVectors::frames`]); the angles only order the subsets and
    /// name the views.
    pub fn nominal(&self, nu: u32, nv: u32) -> Result<ParallelBeam> {
        let first = &self.views[0];
        let mut angles = Vec::with_capacity(self.views.len());
        for (k, view) in self.views.iter().enumerate() {
            let r = norm(view.ray);
            ensure!(
                r > 0.0 && r.is_finite(),
                "view {k}: the ray direction {:?} is zero or not finite",
                view.ray
            );
            let u = across(view.u, scaled(view.ray, 1.0 / r));
            angles.push(u[1].atan2(u[0]).rem_euclid(std::f64::consts::TAU));
        }
        let geometry = ParallelBeam {
            angles,
            nu,
            nv,
            pixel_size: [norm(first.u), norm(first.v)],
            center_offset: [0.0, 0.0],
        };
        geometry
            .validate()
            .context("view 0's pixel steps give the detector's pitch")?;
        Ok(geometry)
    }

    /// Each view's frame for the engine ([`ViewEntry`]) on `geometry`'s
    /// detector (its pitches and centre offset place the pixels' (u, v)):
    /// the axes and the origin taken across the ray (parallel rays do not
    /// see a shift along them), the duals of the axes in that plane, and
    /// the reach of a basis function whose support has the half-extent
    /// `half_extent(n)` along each unit vector n, grown by `margin` per
    /// world axis. An error names the first view whose pixel steps are
    /// parallel seen along its ray, or whose numbers are not finite.
    pub fn frames(
        &self,
        geometry: &ParallelBeam,
        half_extent: impl Fn([f64; 3]) -> f64,
        margin: f64,
    ) -> Result<Vec<ViewEntry>> {
        ensure!(
            self.views.len() == geometry.angles.len(),
            "{} views for {} projections",
            self.views.len(),
            geometry.angles.len()
        );
        let [du, dv] = geometry.pixel_size;
        let [u_off, v_off] = geometry.center_offset;
        let f = |a: [f64; 3]| a.map(|x| x as f32);
        // The reach of the support along a dual vector w: its half-extent
        // along w / |w| times |w|, and the margin on each world axis.
        let reach = |w: [f64; 3]| {
            let n = norm(w);
            n * half_extent(scaled(w, 1.0 / n)) + margin * w.iter().map(|x| x.abs()).sum::<f64>()
        };
        let mut out = Vec::with_capacity(self.views.len());
        for (k, view) in self.views.iter().enumerate() {
            let numbers = view.to_row();
            if let Some(x) = numbers.iter().find(|x| !x.is_finite()) {
                bail!("view {k}: {x} is not a finite number");
            }
            let r = norm(view.ray);
            ensure!(
                r > 0.0,
                "view {k}: the ray direction {:?} is zero",
                view.ray
            );
            let d = scaled(view.ray, 1.0 / r);
            let u = scaled(across(view.u, d), 1.0 / du);
            let v = scaled(across(view.v, d), 1.0 / dv);
            let (uu, uv, vv) = (dot(u, u), dot(u, v), dot(v, v));
            let det = uu * vv - uv * uv;
            ensure!(
                det > 1e-9 * uu * vv && uu > 0.0 && vv > 0.0,
                "view {k}: its pixel steps u {:?} and v {:?} are parallel (or zero) seen along                  its ray {:?}: the detector is seen edge-on",
                view.u,
                view.v,
                view.ray
            );
            let u_dual = scaled(minus(scaled(u, vv), scaled(v, uv)), 1.0 / det);
            let v_dual = scaled(minus(scaled(v, uu), scaled(u, uv)), 1.0 / det);
            let origin = minus(
                minus(across(view.centre, d), scaled(u, u_off)),
                scaled(v, v_off),
            );
            let [ox, oy, oz] = f(origin);
            let [ux, uy, uz] = f(u);
            let [vx, vy, vz] = f(v);
            out.push(ViewEntry {
                origin: [ox, oy, oz],
                reach_u: reach(u_dual) as f32,
                u_axis: [ux, uy, uz],
                reach_v: reach(v_dual) as f32,
                v_axis: [vx, vy, vz],
                reach_t: reach(d) as f32,
                ray: f(d),
                inv_area: (1.0 / norm(cross(u, v))) as f32,
                u_dual: f(u_dual),
                pad0: 0.0,
                v_dual: f(v_dual),
                pad1: 0.0,
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vkem_s_own_geometry_comes_back_from_its_vectors() {
        let mut g = ParallelBeam::unit_square(7, 12);
        g.nv = 5;
        g.pixel_size = [0.17, 0.23];
        g.center_offset = [0.031, -0.4];
        let vectors = ViewVectors::of(&g);
        let found = vectors.circular(g.nu, g.nv).unwrap();
        assert!(!found.rays_reversed);
        let back = found.geometry;
        assert_eq!((back.nu, back.nv), (g.nu, g.nv));
        for (a, b) in back.angles.iter().zip(&g.angles) {
            let d = (a - b).rem_euclid(std::f64::consts::TAU);
            assert!(d.min(std::f64::consts::TAU - d) < 1e-14, "{a} {b}");
        }
        assert!((back.pixel_size[0] - 0.17).abs() < 1e-15);
        assert!((back.center_offset[0] - 0.031).abs() < 1e-15);
        assert!((back.center_offset[1] + 0.4).abs() < 1e-15);
        // A component along the ray moves nothing.
        let mut along = vectors.clone();
        for v in &mut along.views {
            for i in 0..3 {
                v.centre[i] += 5.0 * v.ray[i];
            }
        }
        assert_eq!(
            along.circular(g.nu, g.nv).unwrap().geometry.center_offset[1],
            -0.4
        );
        // ASTRA's conversion of the same angles: rays reversed, same angles.
        let mut astra = vectors.clone();
        for v in &mut astra.views {
            v.ray = v.ray.map(|x| -x);
        }
        let found = astra.circular(g.nu, g.nv).unwrap();
        assert!(found.rays_reversed);
        assert_eq!(found.geometry, back);
        // Through text, in ASTRA's order.
        let text: String = vectors
            .views
            .iter()
            .map(|v| {
                let row = v.to_row().map(|x| format!("{x:e}"));
                row.join(" ") + "\n"
            })
            .collect();
        let parsed =
            ViewVectors::parse(Path::new("g.txt"), &format!("# ray d u v\n{text}")).unwrap();
        assert_eq!(parsed, vectors);
    }

    #[test]
    fn frames_put_every_pixel_on_its_ray_and_invert_their_axes() {
        let mut g = ParallelBeam::unit_square(5, 10);
        g.nv = 6;
        g.pixel_size = [0.2, 0.25];
        g.center_offset = [0.03, -0.05];
        // The circular orbit's own frames: e_u, e_z, e_d, at the origin.
        let frames = ViewVectors::of(&g).frames(&g, |_| 0.1, 0.0).unwrap();
        for (w, theta) in frames.iter().zip(&g.angles) {
            let (s, c) = theta.sin_cos();
            for (i, x) in [c, s, 0.0].iter().enumerate() {
                assert!(
                    (w.u_axis[i] as f64 - x).abs() < 1e-6 && (w.u_dual[i] as f64 - x).abs() < 1e-6
                );
            }
            assert!((w.v_axis[2] - 1.0).abs() < 1e-6 && (w.ray[0] as f64 + s).abs() < 1e-6);
            assert!(w.origin.iter().all(|x| x.abs() < 1e-7), "{:?}", w.origin);
            assert!((w.reach_u - 0.1).abs() < 1e-7 && (w.inv_area - 1.0).abs() < 1e-6);
        }
        // A slanted, rolled, tilted view shifted along its ray.
        let view = View {
            ray: [0.3, 0.9, 0.25],
            centre: [0.1, -0.2, 0.3],
            u: [0.19, -0.05, 0.02],
            v: [0.03, 0.01, 0.24],
        };
        let set = ViewVectors { views: vec![view] };
        let mut one = g.clone();
        one.angles = vec![0.0];
        let [w] = set
            .frames(&one, |n| n[0].abs() + 2.0 * n[2].abs(), 0.0)
            .unwrap()[..]
        else {
            panic!()
        };
        let f = |a: [f32; 3]| a.map(f64::from);
        let (o, u, v, d) = (f(w.origin), f(w.u_axis), f(w.v_axis), f(w.ray));
        let (ud, vd) = (f(w.u_dual), f(w.v_dual));
        for (x, y, want) in [
            (ud, u, 1.0),
            (ud, v, 0.0),
            (vd, u, 0.0),
            (vd, v, 1.0),
            (u, d, 0.0),
        ] {
            assert!((dot(x, y) - want).abs() < 1e-6, "{x:?} . {y:?}");
        }
        let n = norm(view.ray);
        for (a, b) in [(0, 0), (9, 5), (3, 2)] {
            let (pu, pv) = (one.u(a), one.v(b));
            let here: [f64; 3] = std::array::from_fn(|i| o[i] + pu * u[i] + pv * v[i]);
            let (sa, sb) = (f64::from(a) - 4.5, f64::from(b) - 2.5);
            let astra: [f64; 3] =
                std::array::from_fn(|i| view.centre[i] + sa * view.u[i] + sb * view.v[i]);
            // On the same ray: no offset across it.
            let off = across(minus(here, astra), scaled(view.ray, 1.0 / n));
            assert!(norm(off) < 1e-6, "pixel ({a}, {b}) is {off:?} off its ray");
        }
        // The reach along u: the support's half-extent along the dual.
        let expect = norm(ud) * (ud[0].abs() + 2.0 * ud[2].abs()) / norm(ud);
        assert!((f64::from(w.reach_u) - expect).abs() < 1e-6);
    }

    #[test]
    fn what_is_not_a_circular_orbit_is_named_by_view() {
        let g = ParallelBeam::unit_square(6, 8);
        let shift = |k: usize, du: f64| {
            let mut v = ViewVectors::of(&g);
            for i in 0..3 {
                v.views[k].centre[i] += du * v.views[k].u[i];
            }
            v
        };
        let e = format!("{:#}", shift(3, 0.5).circular(8, 8).unwrap_err());
        assert!(
            e.contains("view 3") && e.contains("a per-view shift"),
            "{e}"
        );
        let mut tilted = ViewVectors::of(&g);
        tilted.views[2].ray[2] = 0.1;
        let e = format!("{:#}", tilted.circular(8, 8).unwrap_err());
        assert!(
            e.contains("view 2") && e.contains("leaves the xy-plane"),
            "{e}"
        );
        let mut mixed = ViewVectors::of(&g);
        mixed.views[4].ray = mixed.views[4].ray.map(|x| -x);
        let e = format!("{:#}", mixed.circular(8, 8).unwrap_err());
        assert!(e.contains("view 4") && e.contains("changes side"), "{e}");
        let e = format!(
            "{:#}",
            ViewVectors::parse(Path::new("g.txt"), "1 2 3\n").unwrap_err()
        );
        assert!(e.contains("g.txt:1: expected 12 numbers (a view"), "{e}");
        assert!(e.contains("found 3"), "{e}");
    }
}
