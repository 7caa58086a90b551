//! Higher-order kernels and projector pairs: every matched pair is the
//! exact transpose on the GPU; each kernel's GPU forward agrees with the CPU
//! reference; the voxel-driven back-projector agrees with its CPU twin and
//! its mismatch with each forward kernel is measured and reported.

use crate::common::*;
use vkem::engine::{Engine, EngineOptions, MlemSettings};
use vkem::model::chord::Model;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::kernel::{BackProjector, Kernel};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::phantom::{Ellipsoid, Phantom};
use vkem::reference;

fn problem(kernel: Kernel) -> Sampling {
    let geometry = awkward_geometry();
    let lattice = match lattice_of(kernel) {
        LatticeKind::Bcc => Lattice::centred(LatticeKind::Bcc, [9, 7, 13], 0.24).unwrap(),
        LatticeKind::Cc => Lattice::centred(LatticeKind::Cc, [11, 9, 7], 0.19).unwrap(),
    };
    let dt = 0.37 * lattice.spacing;
    Sampling::with_kernel(geometry, lattice, dt, kernel).unwrap()
}

/// The lattice a kernel is defined on (nearest neighbour: CC here).
fn lattice_of(kernel: Kernel) -> LatticeKind {
    if kernel != Kernel::Nearest && Kernel::available(LatticeKind::Bcc).contains(&kernel) {
        LatticeKind::Bcc
    } else {
        LatticeKind::Cc
    }
}

/// Every kernel but nearest neighbour, CC then BCC.
const HIGHER_ORDER: [Kernel; 6] = [
    Kernel::Trilinear,
    Kernel::CubicBspline,
    Kernel::CubicPrefiltered,
    Kernel::LinearBox,
    Kernel::QuinticBox,
    Kernel::QuinticBoxPrefiltered,
];

fn engine(device: &std::sync::Arc<vkem::vk::Device>, s: &Sampling, back: BackProjector) -> Engine {
    let options = EngineOptions {
        back_projector: back,
        ..Default::default()
    };
    Engine::with_options(device, s.clone(), options).unwrap()
}

/// Random positive x, y; the matched pair's adjoint mismatch and the
/// relative L2 of its forward and back-projection against the CPU reference.
fn check_matched(
    device: &std::sync::Arc<vkem::vk::Device>,
    s: &Sampling,
    seed: u64,
) -> (Vec<f64>, Vec<f64>, f64, f64, f64) {
    let a = adjoint_check(&mut engine(device, s, BackProjector::Matched), seed);
    let (rf, _) = relative_l2(&a.ax, &reference::forward(s, &a.x));
    let (rb, _) = relative_l2(&a.aty, &reference::back(s, &a.y));
    (a.x, a.y, a.mismatch, rf, rb)
}

#[test]
fn matched_pairs_are_exact_transposes_and_match_the_reference() {
    let device = device();
    for kernel in HIGHER_ORDER {
        let s = problem(kernel);
        let (x, y, rel, rf, rb) = check_matched(&device, &s, 21);
        eprintln!(
            "{kernel:?}: matched pair, adjoint {rel:.2e}, forward vs CPU {rf:.2e}, back {rb:.2e}"
        );
        assert!(rel <= 1e-5, "{kernel:?}: adjoint mismatch {rel:.3e}");
        assert!(rf <= 1e-4 && rb <= 1e-4, "{kernel:?}: {rf:.3e} {rb:.3e}");
        // The CPU pair is a transpose to f64 rounding.
        let cl = dot(&reference::forward(&s, &x), &y);
        let cr = dot(&x, &reference::back(&s, &y));
        assert!((cl - cr).abs() <= 1e-12 * cl);
    }
    assert_clean(&device);
}

#[test]
fn voxel_driven_back_projector_matches_its_twin_and_its_mismatch_is_measured() {
    let device = device();
    for kernel in std::iter::once(Kernel::Nearest).chain(HIGHER_ORDER) {
        let s = problem(kernel);
        let a = adjoint_check(&mut engine(&device, &s, BackProjector::VoxelDriven), 5);
        let (r, m) = relative_l2(&a.aty, &reference::back_voxel_driven(&s, &a.y));
        assert!(
            r <= 1e-4,
            "{kernel:?}: voxel-driven back vs CPU {r:.3e} (largest {m:.2e})"
        );
        let (lhs, rhs) = (a.lhs, a.rhs);
        eprintln!(
            "{kernel:?} forward with voxel-driven back: <Ax,y> = {lhs:.6e}, <x,B^T y> = {rhs:.6e}, \
             mismatch {:.3e} (measured, not asserted)",
            a.mismatch
        );
        assert!(lhs.is_finite() && rhs.is_finite() && rhs > 0.0);
    }
    assert_clean(&device);
}

#[test]
fn mlem_with_every_matched_pair_never_lowers_the_likelihood() {
    let device = device();
    let phantom = Phantom::single(Ellipsoid {
        semi_axes: [0.6, 0.45, 0.5],
        centre: [0.05, 0.0, 0.0],
        phi_degrees: 20.0,
        density: 1.0,
    });
    for kernel in std::iter::once(Kernel::Nearest).chain(HIGHER_ORDER) {
        let geometry = ParallelBeam::unit_square(16, 16);
        let lattice = match lattice_of(kernel) {
            LatticeKind::Bcc => Lattice::for_box(LatticeKind::Bcc, 2.0, 2.0, 0.125 * 2f64.cbrt()),
            LatticeKind::Cc => Lattice::for_box(LatticeKind::Cc, 2.0, 2.0, 0.125),
        }
        .unwrap();
        let s = Sampling::with_kernel(geometry, lattice, 0.0625, kernel).unwrap();
        let y: Vec<f32> = phantom
            .project(&s.geometry)
            .iter()
            .map(|&v| v as f32)
            .collect();
        let mut e = engine(&device, &s, BackProjector::Matched);
        let settings = MlemSettings {
            iterations: 12,
            ..Default::default()
        };
        let result = e.reconstruct(&y, &settings, |_, _| {}).unwrap();
        let scale: f64 = y.iter().map(|&v| f64::from(v)).sum();
        let mut ll = vec![result.initial_log_likelihood];
        ll.extend(result.records.iter().map(|r| r.log_likelihood));
        for w in ll.windows(2) {
            assert!(w[1] >= w[0] - 1e-5 * scale, "{kernel:?}: {ll:?}");
        }
        let bad: Vec<(usize, f32)> = result
            .volume
            .iter()
            .copied()
            .enumerate()
            .filter(|(_, v)| !(v.is_finite() && *v >= 0.0))
            .collect();
        assert!(
            bad.is_empty(),
            "{kernel:?}: {} bad values, first {:?}",
            bad.len(),
            &bad[..bad.len().min(5)]
        );
        eprintln!(
            "{kernel:?}: log-likelihood {:.4e} -> {:.4e}",
            ll[0],
            ll[ll.len() - 1]
        );
    }
    assert_clean(&device);
}

/// `vkem bench` at a tiny size: every matched pair is a transpose and keeps
/// the likelihood rising; every voxel-driven pair's mismatch is measured.
#[test]
fn bench_measures_every_pair() {
    let device = device();
    let out = scratch("bench");
    let config = vkem::experiments::bench::BenchConfig {
        size: 10,
        angles: 8,
        iterations: 3,
        steps: vec![0.5],
        noise: vec![None],
        lattices: vec![LatticeKind::Cc, LatticeKind::Bcc],
        models: vec![Model::Sampled, Model::Chord],
        kernels: vec![],
        seed: 2,
        out: out.to_path_buf(),
    };
    let rows = vkem::experiments::bench::run(&device, &config, |_| {}).unwrap();
    let pairs =
        Kernel::available(LatticeKind::Cc).len() + Kernel::available(LatticeKind::Bcc).len();
    // Every kernel sampled, and nearest neighbour's chords, on both
    // lattices, each with both back-projectors.
    assert_eq!(rows.len(), 2 * pairs + 2 * 2);
    assert_eq!(rows.iter().filter(|r| r.model == Model::Chord).count(), 4);
    for r in &rows {
        assert!(r.final_rmse.is_finite() && r.total_seconds >= 0.0, "{r:?}");
        match r.back {
            BackProjector::Matched => {
                assert!(r.mismatch <= 1e-5, "{r:?}");
                assert!(!r.likelihood_fell, "{r:?}");
            }
            BackProjector::VoxelDriven => eprintln!(
                "{} {} with voxel-driven back: mismatch {:.2e}",
                r.lattice.name(),
                r.kernel.name(),
                r.mismatch
            ),
        }
    }
    for f in ["bench.csv", "bench.md", "bench.png", "figure5.png"] {
        assert!(out.join(f).exists(), "{f}");
    }
    assert_clean(&device);
}

/// r x r rays per pixel: still exact transposes, still the CPU's numbers.
#[test]
fn rays_per_pixel_keep_the_pairs_matched() {
    let device = device();
    for (kernel, r) in [
        (Kernel::Nearest, 2),
        (Kernel::Trilinear, 3),
        (Kernel::LinearBox, 2),
        (Kernel::QuinticBoxPrefiltered, 2),
    ] {
        let s = problem(kernel).with_rays_per_pixel(r).unwrap();
        let (_, _, rel, rf, rb) = check_matched(&device, &s, 8);
        eprintln!("{kernel:?} with {r} x {r} rays: adjoint {rel:.2e}, forward vs CPU {rf:.2e}, back {rb:.2e}");
        assert!(
            rel <= 1e-5 && rf <= 1e-4 && rb <= 1e-4,
            "{kernel:?} r = {r}"
        );
    }
    assert_clean(&device);
}
