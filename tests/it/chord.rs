//! The chord model on the GPU (DESIGN section 11): every form of its pair
//! (forward: the per-ray walk and CC's column form; back: the per-point
//! gather, CC's slice-binned gather and BCC's column gather) is the exact
//! transpose and agrees with
//! the CPU twin's brute-force enumeration, element by element for the
//! sensitivity, also where rays run along cell faces; and its forward
//! projection of ones is the analytic length of each ray in the CC box.

use crate::common::*;
use crate::line::line_in_square;
use crate::rng::Rng;
use vkem::engine::recording::GatherForm;
use vkem::engine::{Engine, EngineOptions};
use vkem::model::chord::Model;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::reference;

fn chord(s: Sampling) -> Sampling {
    s.with_model(Model::Chord).unwrap()
}

/// The problems: the awkward ones (one ray per pixel, and 2 x 2), and a
/// face-aligned one on each lattice (pixel centres on cell faces at 0 and
/// 90 degrees, rays parallel to the BCC hexagons at 45 degrees).
fn problems() -> Vec<Sampling> {
    let mut v = Vec::new();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        v.push(chord(awkward_sampling(kind)));
        v.push(
            chord(awkward_sampling(kind))
                .with_rays_per_pixel(2)
                .unwrap(),
        );
        v.push(chord(face_aligned_sampling(kind)));
    }
    v
}

/// The default forms and the per-ray forward with the per-point gather.
fn forms() -> [(&'static str, EngineOptions); 2] {
    let on = EngineOptions::default();
    [
        ("column forms", on),
        (
            "per-ray and per-point forms",
            EngineOptions {
                column_forward: false,
                column_gather: false,
                ..on
            },
        ),
    ]
}

#[test]
fn chord_pairs_are_exact_transposes_and_match_the_cpu() {
    let device = device();
    for (n, s) in problems().into_iter().enumerate() {
        let cpu_sensitivity = reference::back(&s, &vec![1.0; s.geometry.len()]);
        for (form, options) in forms() {
            let mut engine = Engine::with_options(&device, s.clone(), options).unwrap();
            // The forms are the ones named.
            let d = engine.dispatches();
            let cc = s.lattice.kind == LatticeKind::Cc;
            if options.column_gather {
                assert_eq!(d.forward_columns, cc, "case {n}");
                assert!(
                    matches!(
                        (cc, d.gather),
                        (true, GatherForm::SliceBinned { .. })
                            | (false, GatherForm::BccColumns { .. })
                    ),
                    "case {n}: {:?}",
                    d.gather
                );
            } else {
                assert!(!d.forward_columns && d.gather == GatherForm::PerPoint);
            }
            let a = adjoint_check(&mut engine, 40 + n as u64);
            let (rf, _) = relative_l2(&a.ax, &reference::forward(&s, &a.x));
            let (rb, _) = relative_l2(&a.aty, &reference::back(&s, &a.y));
            eprintln!(
                "case {n} ({:?}, {} x {} rays), {form}: adjoint {:.2e}, forward vs CPU {rf:.2e}, \
                 back {rb:.2e}",
                s.lattice.kind, s.constants.rays, s.constants.rays, a.mismatch
            );
            assert!(
                a.mismatch <= 1e-6,
                "case {n}, {form}: adjoint {:.3e}",
                a.mismatch
            );
            assert!(
                rf <= 1e-6 && rb <= 1e-6,
                "case {n}, {form}: {rf:.3e} {rb:.3e}"
            );
            // Every element of the sensitivity: a cell the GPU's walk or
            // footprint missed would be short by a whole chord.
            let gpu = to_f64(&engine.sensitivity().unwrap());
            let mut seen = 0;
            for (j, (g, c)) in gpu.iter().zip(&cpu_sensitivity).enumerate() {
                assert!(
                    (g - c).abs() <= 1e-5 * c.max(1e-3),
                    "case {n}, {form}: point {j}: GPU {g} vs CPU {c}"
                );
                seen += usize::from(*c > 0.0);
            }
            assert!(seen > 0, "case {n}: nothing seen");
        }
    }
    assert_clean(&device);
}

/// The forward projection of ones on CC is the length of each ray inside
/// the lattice's support box (its cells tile it), in closed form.
#[test]
fn chord_projection_of_ones_is_the_box_line_integral() {
    let device = device();
    let lattice = Lattice::centred(LatticeKind::Cc, [13, 10, 6], 0.15).unwrap();
    let geometry = ParallelBeam {
        angles: deg(&[0.0, 10.0, 45.0, 71.3, 90.0, 200.0]),
        nu: 31,
        nv: 8,
        pixel_size: [0.08, 0.13],
        center_offset: [0.011, 0.007],
    };
    let s = chord(Sampling::new(geometry.clone(), lattice.clone(), 0.05).unwrap());
    let (lo, hi) = lattice.support_box();
    for (form, options) in forms() {
        let mut engine = Engine::with_options(&device, s.clone(), options).unwrap();
        let p = engine.forward(&vec![1.0; lattice.len()]).unwrap();
        let mut i = 0;
        for &theta in &geometry.angles {
            for b in 0..geometry.nv {
                for a in 0..geometry.nu {
                    let (u, v) = (geometry.u(a), geometry.v(b));
                    let inside_z = v > lo[2] && v < hi[2];
                    let expected = if inside_z {
                        line_in_square(theta, u, [lo[0], lo[1]], [hi[0], hi[1]])
                    } else {
                        0.0
                    };
                    let got = f64::from(p[i]);
                    assert!(
                        (got - expected).abs() <= 1e-5,
                        "{form}: angle {:.1}, pixel ({a}, {b}): {got} against {expected}",
                        theta.to_degrees()
                    );
                    i += 1;
                }
            }
        }
    }
    assert_clean(&device);
}

/// Opposite angles share one projection and one gather where the detector
/// is mirrored and the angle table's opposite entries are exact negatives
/// (a full circle of an even count on a centred detector): the same
/// matrix, so forward, back-projection and MLEM agree with the unpaired
/// engine within f32 summation order; an offset detector pairs nothing.
#[test]
fn opposite_angles_share_a_projection_and_a_gather() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let spacing = kind.comparable_spacing(2.0 / 16.0, false);
        let lattice = Lattice::for_box(kind, 2.0, 2.0, spacing).unwrap();
        for (geometry, rays, expect_pairs) in [
            (ParallelBeam::unit_square(12, 16), 1, 6),
            (ParallelBeam::unit_square(12, 16), 2, 6),
            (
                ParallelBeam {
                    center_offset: [0.03, 0.0],
                    ..ParallelBeam::unit_square(12, 16)
                },
                1,
                0,
            ),
        ] {
            let s = chord(Sampling::new(geometry, lattice.clone(), spacing / 2.0).unwrap())
                .with_rays_per_pixel(rays)
                .unwrap();
            let run = |pair: bool| {
                let options = EngineOptions {
                    pair_opposite_angles: pair,
                    ..Default::default()
                };
                Engine::with_options(&device, s.clone(), options).unwrap()
            };
            let (mut on, mut off) = (run(true), run(false));
            // Every pair of the full circle (the axis angles' cos and sin
            // are exact, so theirs too).
            let pairs: u32 = on.dispatches().pairs.iter().sum();
            assert_eq!(pairs, expect_pairs, "{kind:?}, {rays} rays");
            assert!(off.dispatches().pairs.iter().all(|&p| p == 0));
            let x = Rng::new(3).values(s.lattice.len(), 0.1, 1.0);
            let y = Rng::new(4).values(s.geometry.len(), 0.1, 1.0);
            let (f_on, f_off) = (
                to_f64(&on.forward(&x).unwrap()),
                to_f64(&off.forward(&x).unwrap()),
            );
            let (b_on, b_off) = (
                to_f64(&on.back(&y).unwrap()),
                to_f64(&off.back(&y).unwrap()),
            );
            let (rf, _) = relative_l2(&f_on, &f_off);
            let (rb, _) = relative_l2(&b_on, &b_off);
            // The sensitivity counts each first for its partner.
            let (s_on, s_off) = (
                to_f64(&on.sensitivity().unwrap()),
                to_f64(&off.sensitivity().unwrap()),
            );
            let (rs, _) = relative_l2(&s_on, &s_off);
            assert!(rs <= 1e-6, "{kind:?}, {rays} rays: sensitivity {rs:.2e}");
            let data: Vec<f32> = f_off.iter().map(|&v| v as f32).collect();
            let settings = vkem::engine::MlemSettings {
                iterations: 3,
                ..Default::default()
            };
            let l_on = to_f64(&on.reconstruct(&data, &settings, |_, _| {}).unwrap().volume);
            let l_off = to_f64(&off.reconstruct(&data, &settings, |_, _| {}).unwrap().volume);
            let (rl, _) = relative_l2(&l_on, &l_off);
            eprintln!("{kind:?}, {rays} x {rays} rays, {pairs} of {expect_pairs} pairs: forward {rf:.1e}, back {rb:.1e}, MLEM {rl:.1e}");
            assert!(
                rf <= 1e-6 && rb <= 1e-6 && rl <= 1e-6,
                "{kind:?}: {rf:.2e} {rb:.2e} {rl:.2e}"
            );
        }
    }
    assert_clean(&device);
}

/// With ordered subsets, each subset pairs the opposite angles it holds
/// (12 angles in 3 interleaved subsets: both angles of every pair fall in
/// one), and OSEM agrees with the unpaired engine within f32 summation
/// order.
#[test]
fn subsets_pair_the_opposite_angles_they_hold() {
    let device = device();
    let spacing = 2.0 / 16.0;
    let lattice = Lattice::for_box(LatticeKind::Cc, 2.0, 2.0, spacing).unwrap();
    let s =
        chord(Sampling::new(ParallelBeam::unit_square(12, 16), lattice, spacing / 2.0).unwrap());
    let data: Vec<f32> = vkem::reference::forward(&s, &vec![1.0; s.lattice.len()])
        .iter()
        .map(|&v| v as f32)
        .collect();
    let settings = vkem::engine::MlemSettings {
        iterations: 2,
        ..Default::default()
    };
    let run = |pair: bool| {
        let options = EngineOptions {
            subsets: 3,
            pair_opposite_angles: pair,
            ..Default::default()
        };
        let mut e = Engine::with_options(&device, s.clone(), options).unwrap();
        let pairs = e.dispatches().pairs.clone();
        (
            pairs,
            to_f64(&e.reconstruct(&data, &settings, |_, _| {}).unwrap().volume),
        )
    };
    let ((pairs, on), (none, off)) = (run(true), run(false));
    assert_eq!(pairs, vec![2, 2, 2]);
    assert_eq!(none, vec![0, 0, 0]);
    let (r, _) = relative_l2(&on, &off);
    assert!(r <= 1e-6, "{r:.2e}");
    assert_clean(&device);
}
