//! GPU forward and back-projection against the f64 CPU reference, and
//! axis-aligned rays against exact column sums.

use crate::common::*;
use vkem::engine::{Engine, EngineOptions};
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::reference;

fn compare(kind: LatticeKind, sampling: Sampling) {
    let device = device();
    let mut engine = Engine::new(&device, sampling).unwrap();
    let Agreement {
        forward: (rf, mf),
        back: (rb, mb),
        ..
    } = reference_agreement(&mut engine, 42);
    eprintln!("{kind:?}: forward relative L2 {rf:.2e} (largest element error {mf:.2e}); back {rb:.2e} (largest {mb:.2e})");
    assert!(
        rf <= 1e-4,
        "{kind:?} forward differs from the reference: {rf:.3e}"
    );
    assert!(
        rb <= 1e-4,
        "{kind:?} back-projection differs from the reference: {rb:.3e}"
    );
    drop(engine);
    assert_clean(&device);
}

#[test]
fn gpu_matches_cpu_reference_cc() {
    compare(LatticeKind::Cc, awkward_sampling(LatticeKind::Cc));
    let lattice = Lattice::for_box(LatticeKind::Cc, 2.0, 2.0, 2.0 / 20.0).unwrap();
    let g = ParallelBeam {
        angles: ParallelBeam::full_circle(24),
        nu: 20,
        nv: 20,
        pixel_size: [0.1, 0.1],
        center_offset: [0.0, 0.0],
    };
    compare(LatticeKind::Cc, Sampling::new(g, lattice, 0.05).unwrap());
}

#[test]
fn gpu_matches_cpu_reference_bcc() {
    compare(LatticeKind::Bcc, awkward_sampling(LatticeKind::Bcc));
    let lattice = Lattice::for_box(LatticeKind::Bcc, 2.0, 2.0, 0.1 * 2f64.cbrt()).unwrap();
    let g = ParallelBeam {
        angles: ParallelBeam::full_circle(24),
        nu: 20,
        nv: 20,
        pixel_size: [0.1, 0.1],
        center_offset: [0.0, 0.0],
    };
    compare(LatticeKind::Bcc, Sampling::new(g, lattice, 0.05).unwrap());
}

/// At 0 degrees the rays run along +y, at 90 degrees along -x; with pixels
/// centred on lattice columns and dt = h/4, every cell holds exactly four
/// samples, so each datum is h times the column sum.
#[test]
fn axis_aligned_rays_give_exact_column_sums() {
    let (nx, ny, nz) = (7u32, 6u32, 5u32);
    let h = 0.125;
    let lattice = Lattice::centred(LatticeKind::Cc, [nx, ny, nz], h).unwrap();
    let mut rng = Rng::new(3);
    let x = rng.values(lattice.len(), 0.5, 1.5);
    let vol = |i: u32, j: u32, k: u32| f64::from(x[lattice.index([i, j, k])]);

    let along_y = ParallelBeam {
        angles: vec![0.0],
        nu: nx,
        nv: nz,
        pixel_size: [h, h],
        center_offset: [0.0, 0.0],
    };
    let along_x = ParallelBeam {
        angles: vec![std::f64::consts::FRAC_PI_2],
        nu: ny,
        nv: nz,
        ..along_y.clone()
    };
    let device = device();
    for (geometry, column) in [(along_y, 0), (along_x, 1)] {
        let sampling = Sampling::new(geometry.clone(), lattice.clone(), h / 4.0).unwrap();
        let expected: Vec<f64> = (0..nz)
            .flat_map(|k| {
                (0..geometry.nu).map(move |a| {
                    if column == 0 {
                        h * (0..ny).map(|j| vol(a, j, k)).sum::<f64>()
                    } else {
                        h * (0..nx).map(|i| vol(i, a, k)).sum::<f64>()
                    }
                })
            })
            .collect();
        let cpu = reference::forward(&sampling, &to_f64(&x));
        let mut engine = Engine::new(&device, sampling).unwrap();
        let gpu = to_f64(&engine.forward(&x).unwrap());
        for (i, e) in expected.iter().enumerate() {
            assert!(
                (cpu[i] - e).abs() <= 1e-12 * e,
                "CPU datum {i}: {} vs {e}",
                cpu[i]
            );
            assert!(
                (gpu[i] - e).abs() <= 2e-6 * e,
                "GPU datum {i}: {} vs {e}",
                gpu[i]
            );
        }
    }
    assert_clean(&device);
}

/// The sensitivity counts samples: every element of the GPU's gather must
/// equal the CPU's scatter, also where rays run exactly along cell faces
/// (pixel centres on faces at 0 and 90 degrees, rays parallel to the BCC
/// hexagons at 45 degrees), where one misplaced sample changes an element
/// by several percent.
#[test]
fn sensitivity_matches_sample_counts_elementwise() {
    let device = device();
    let mut problems = vec![
        awkward_sampling(LatticeKind::Cc),
        awkward_sampling(LatticeKind::Bcc),
    ];
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        problems.push(face_aligned_sampling(kind));
    }
    for sampling in problems {
        let kind = sampling.lattice.kind;
        let cpu = reference::back(&sampling, &vec![1.0; sampling.geometry.len()]);
        let mut engine = Engine::new(&device, sampling).unwrap();
        let gpu = to_f64(&engine.sensitivity().unwrap());
        let mut seen = 0;
        for (j, (g, c)) in gpu.iter().zip(&cpu).enumerate() {
            assert!(
                (g - c).abs() <= 1e-6 * c.max(1e-30),
                "{kind:?} point {j}: GPU {g} vs CPU {c}"
            );
            if *c > 0.0 {
                seen += 1;
            }
        }
        assert!(seen > 0);
    }
    assert_clean(&device);
}

/// The separable forms of the CC nearest-neighbour pair against the per-ray
/// forward projection and the per-point gather they replace: the
/// column-form forward projection (one invocation per pixel column and
/// block of rows) and the slice-binned gather (rows binned into slices,
/// then one invocation per column and block of slices). Each is the same
/// matrix as the form it replaces, so the results agree up to f32
/// summation order; on an awkward problem (odd
/// sizes, an offset non-square detector, odd angles), with one ray per
/// pixel and with 3 x 3, and with a lattice taller than one block of
/// slices (37 of them, blocks of 32) whose last block is partial; and the
/// BCC column gather against the per-point gather on three BCC problems.
#[test]
fn separable_and_per_sample_forms_agree() {
    let device = device();
    let tall = {
        let lattice = Lattice::centred(LatticeKind::Cc, [6, 5, 37], 0.2).unwrap();
        let g = ParallelBeam {
            angles: deg(&[0.0, 33.0, 90.0, 141.5, 270.0]),
            nu: 9,
            nv: 41,
            pixel_size: [0.17, 0.19],
            center_offset: [0.02, 0.05],
        };
        Sampling::new(g, lattice, 0.07).unwrap()
    };
    let cases = [
        awkward_sampling(LatticeKind::Cc),
        awkward_sampling(LatticeKind::Cc)
            .with_rays_per_pixel(3)
            .unwrap(),
        tall,
        awkward_sampling(LatticeKind::Bcc),
        awkward_sampling(LatticeKind::Bcc)
            .with_rays_per_pixel(2)
            .unwrap(),
        {
            // 70 storage slices: three blocks of 32, the last partial.
            let lattice = Lattice::centred(LatticeKind::Bcc, [5, 6, 70], 0.24).unwrap();
            let g = ParallelBeam {
                angles: deg(&[0.0, 45.0, 77.7, 200.0]),
                nu: 9,
                nv: 47,
                pixel_size: [0.21, 0.19],
                center_offset: [-0.03, 0.04],
            };
            Sampling::new(g, lattice, 0.09).unwrap()
        },
    ];
    for (n, sampling) in cases.into_iter().enumerate() {
        let x = Rng::new(17 + n as u64).values(sampling.lattice.len(), 0.0, 2.0);
        let y = Rng::new(7 + n as u64).values(sampling.geometry.len(), 0.0, 2.0);
        // (separable form, per-sample form) of an operation.
        let both = |what: &str, separable: EngineOptions, per_sample: EngineOptions| {
            let run = |options| {
                let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
                to_f64(&match what {
                    "forward" => engine.forward(&x).unwrap(),
                    "sensitivity" => engine.sensitivity().unwrap(),
                    _ => engine.back(&y).unwrap(),
                })
            };
            let (a, b) = (run(separable), run(per_sample));
            let (r, m) = relative_l2(&a, &b);
            eprintln!("case {n}: {what}, separable against per-sample form: relative L2 {r:.2e}, largest {m:.2e}");
            assert!(r <= 1e-6, "case {n}: the {what} forms differ by {r:.3e}");
            assert!(b.iter().any(|&v| v > 0.0), "case {n}: {what} is all zero");
        };
        let on = EngineOptions::default();
        both(
            "forward",
            on,
            EngineOptions {
                column_forward: false,
                ..on
            },
        );
        for what in ["back", "sensitivity"] {
            both(
                what,
                on,
                EngineOptions {
                    column_gather: false,
                    ..on
                },
            );
        }
    }
    assert_clean(&device);
}
