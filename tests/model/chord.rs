//! The chord model's CPU twin against independent truths: the analytic
//! length of a line through a box (CC, whose cells tile the box), exact
//! chords of axis rays through cell centres (CC and BCC), and the limit it
//! is defined as: the sampled nearest-neighbour model, whose cells are
//! decided by the nearest-neighbour function itself, as the step tends to 0.

use crate::line::line_in_square;
use crate::rng::Rng;
use std::collections::HashMap;
use vkem::model::chord::Model;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};

/// Row `(k, a, b)` of the matrix as a map from texel index to entry.
fn row(s: &Sampling, k: usize, a: u32, b: u32) -> HashMap<usize, f64> {
    let mut m = HashMap::new();
    s.for_each_matrix_entry(k, a, b, |j, w| *m.entry(j).or_insert(0.0) += w);
    m
}

#[test]
fn cc_chords_of_a_ray_sum_to_its_length_in_the_box() {
    let lattice = Lattice::centred(LatticeKind::Cc, [9, 7, 5], 0.23).unwrap();
    let mut rng = Rng::new(5);
    let angles: Vec<f64> = (0..12)
        .map(|_| rng.uniform() * std::f64::consts::TAU)
        .collect();
    let geometry = ParallelBeam {
        angles: angles.clone(),
        nu: 23,
        nv: 9,
        pixel_size: [0.113, 0.17],
        center_offset: [0.031, -0.02],
    };
    let s = Sampling::new(geometry.clone(), lattice.clone(), 0.1)
        .unwrap()
        .with_model(Model::Chord)
        .unwrap();
    let (lo, hi) = lattice.support_box();
    let mut crossing = 0;
    for (k, &theta) in angles.iter().enumerate() {
        for b in 0..geometry.nv {
            for a in 0..geometry.nu {
                let sum: f64 = row(&s, k, a, b).values().sum();
                let v = geometry.v(b);
                let inside_z = v > lo[2] + 1e-6 && v < hi[2] - 1e-6;
                let expected = if inside_z {
                    line_in_square(theta, geometry.u(a), [lo[0], lo[1]], [hi[0], hi[1]])
                } else {
                    0.0
                };
                assert!(
                    (sum - expected).abs() <= 2e-5,
                    "angle {theta:.4} pixel ({a}, {b}): chords sum to {sum}, the box holds {expected}"
                );
                if expected > 0.0 {
                    crossing += 1;
                }
            }
        }
    }
    assert!(crossing > 500, "only {crossing} rays crossed the box");
}

/// Rays along y (0 and 180 degrees) and x (90 and 270 degrees) through the
/// centres of a line of cells: each cell of that line holds a chord of one
/// spacing, exactly, and no other cell is met. On BCC the line runs
/// through even points, whose neighbours of the odd sub-lattice sit (a/2,
/// a/2) away across it, outside the diagonal slabs.
#[test]
fn axis_rays_through_cell_centres_have_chords_of_one_spacing() {
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let spacing = 0.25;
        let lattice = Lattice::centred(kind, [6, 6, 8], spacing).unwrap();
        let first = lattice.position([0, 0, 0]);
        // Pixels one spacing apart, centred on the points of texel row 0
        // (and on the even slices' heights).
        let (nu, nv) = (6u32, 4u32);
        let centre = |o: f64, n: u32| o + (f64::from(n) - 1.0) / 2.0 * spacing;
        let geometry = ParallelBeam {
            angles: vec![
                0.0,
                std::f64::consts::FRAC_PI_2,
                std::f64::consts::PI,
                1.5 * std::f64::consts::PI,
            ],
            nu,
            nv,
            pixel_size: [spacing, spacing],
            center_offset: [centre(first[0], nu), centre(first[2], nv)],
        };
        let s = Sampling::new(geometry.clone(), lattice.clone(), 0.1)
            .unwrap()
            .with_model(Model::Chord)
            .unwrap();
        // On BCC, at 180 and 270 degrees u = -x (-y) of an even point is
        // an odd point's: those rays graze faces, no test of exactness.
        let angles: &[usize] = match kind {
            LatticeKind::Cc => &[0, 1, 2, 3],
            LatticeKind::Bcc => &[0, 1],
        };
        for &k in angles {
            for b in 0..nv {
                for a in 0..nu {
                    let r = row(&s, k, a, b);
                    assert_eq!(r.len(), 6, "{kind:?} angle {k} pixel ({a}, {b}): {r:?}");
                    for (&j, &w) in &r {
                        let t = lattice.texel(j);
                        let slice = match kind {
                            LatticeKind::Cc => b,
                            LatticeKind::Bcc => 2 * b,
                        };
                        // u is x, y, -x, -y at 0, 90, 180 and 270 degrees.
                        let (axis, index) = [(0, a), (1, a), (0, nu - 1 - a), (1, nu - 1 - a)][k];
                        assert_eq!([t[axis], t[2]], [index, slice], "{kind:?} angle {k}");
                        assert!(
                            (w - spacing).abs() <= 1e-6,
                            "{kind:?} angle {k} texel {t:?}: chord {w}"
                        );
                    }
                }
            }
        }
    }
}

/// The chord model is the sampled nearest-neighbour model's limit: with a
/// step of h / 1000 each cell's sample count times the step is its chord
/// to within two steps, on random rays through both lattices (whose cells
/// the sampled model finds with the nearest-neighbour function, not with
/// slabs).
#[test]
fn chords_are_the_limit_of_the_sampled_model() {
    for (kind, dims, spacing) in [
        (LatticeKind::Cc, [7, 6, 5], 0.27),
        (LatticeKind::Bcc, [6, 5, 9], 0.31),
    ] {
        let lattice = Lattice::centred(kind, dims, spacing).unwrap();
        let mut rng = Rng::new(11);
        let geometry = ParallelBeam {
            angles: (0..6)
                .map(|_| rng.uniform() * std::f64::consts::TAU)
                .collect(),
            nu: 7,
            nv: 6,
            pixel_size: [0.21, 0.19],
            center_offset: [0.013, 0.021],
        };
        let dt = spacing / 1000.0;
        let sampled = Sampling::new(geometry.clone(), lattice.clone(), dt).unwrap();
        let chord = sampled.clone().with_model(Model::Chord).unwrap();
        let mut cells = 0;
        for k in 0..geometry.angles.len() {
            for b in 0..geometry.nv {
                for a in 0..geometry.nu {
                    let (p, q) = (row(&sampled, k, a, b), row(&chord, k, a, b));
                    for j in p.keys().chain(q.keys()) {
                        let (x, y) = (
                            p.get(j).copied().unwrap_or(0.0),
                            q.get(j).copied().unwrap_or(0.0),
                        );
                        assert!(
                            (x - y).abs() <= 2.0 * dt + 1e-6,
                            "{kind:?} angle {k} pixel ({a}, {b}) texel {:?}: sampled {x}, chord {y}",
                            lattice.texel(*j)
                        );
                    }
                    cells += q.len();
                }
            }
        }
        assert!(cells > 300, "{kind:?}: only {cells} cells were met");
    }
}

#[test]
fn the_chord_model_is_nearest_neighbours_only() {
    let lattice = Lattice::centred(LatticeKind::Cc, [4, 4, 4], 0.5).unwrap();
    let s = Sampling::with_kernel(
        ParallelBeam::unit_square(4, 4),
        lattice,
        0.25,
        vkem::model::kernel::Kernel::Trilinear,
    )
    .unwrap();
    let e = s.with_model(Model::Chord).unwrap_err().to_string();
    assert!(
        e.contains("nearest-neighbour") && e.contains("trilinear"),
        "{e}"
    );
    assert!(Model::parse("exact")
        .unwrap_err()
        .to_string()
        .contains("sampled, chord"));
}
