//! Per-view geometry (ASTRA's `parallel3d_vec` vectors beyond a circular
//! orbit): rays out of the xy-plane, a rolled and slanted detector,
//! per-view shifts. The GPU pair against the f64 CPU reference and the
//! adjoint identity, a whole-pixel shift against the shifted projection,
//! the forward pass against exact ellipsoid line integrals (as the
//! circular orbit's), MLEM against the reference, and the voxel-driven
//! back-projector on a circular orbit given as views against its own.

use crate::common::*;
use vkem::engine::{Engine, EngineOptions, MlemSettings};
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::kernel::{BackProjector, Kernel};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::phantom::{Ellipsoid, Phantom};
use vkem::model::vectors::{View, ViewVectors};
use vkem::reference;

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn combine(p: f64, a: [f64; 3], q: f64, b: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| p * a[i] + q * b[i])
}

/// `m` views around the circle, each with its ray tilted out of the
/// xy-plane by up to `tilt` radians, the detector rolled about the ray by
/// up to `roll`, its v step slanted along u by `skew`, and its centre
/// shifted by up to `shift` across the ray (plus a shift along the ray,
/// which parallel rays do not see).
fn random_views(
    seed: u64,
    m: usize,
    [du, dv]: [f64; 2],
    tilt: f64,
    roll: f64,
    skew: f64,
    shift: f64,
) -> ViewVectors {
    let mut rng = Rng::new(seed);
    let mut uniform = |lo: f64, hi: f64| lo + (hi - lo) * rng.uniform();
    let views = (0..m)
        .map(|k| {
            let theta = std::f64::consts::TAU * k as f64 / m as f64 + uniform(-0.1, 0.1);
            let phi = uniform(-tilt, tilt);
            let psi = uniform(-roll, roll);
            let (s, c) = theta.sin_cos();
            let ray = [-s * phi.cos(), c * phi.cos(), phi.sin()];
            let a = [c, s, 0.0];
            let b = cross(a, ray);
            let (sp, cp) = psi.sin_cos();
            let u = combine(du * cp, a, du * sp, b);
            let v = combine(-dv * sp, a, dv * cp, b);
            let v = combine(1.0, v, skew, u);
            let centre = combine(uniform(-shift, shift), a, uniform(-shift, shift), b);
            let centre = combine(1.0, centre, uniform(-0.5, 0.5), ray);
            View { ray, centre, u, v }
        })
        .collect();
    ViewVectors { views }
}

/// A problem on `vectors` (a detector of `nu` x `nv`).
fn view_sampling(
    lattice: Lattice,
    vectors: &ViewVectors,
    nu: u32,
    nv: u32,
    dt: f64,
    kernel: Kernel,
    rays: u32,
) -> Sampling {
    let geometry = vectors.nominal(nu, nv).unwrap();
    Sampling::with_kernel(geometry, lattice, dt, kernel)
        .unwrap()
        .with_rays_per_pixel(rays)
        .unwrap()
        .with_views(vectors)
        .unwrap()
}

fn problems() -> Vec<(&'static str, Sampling)> {
    let cc = Lattice::centred(LatticeKind::Cc, [9, 8, 7], 0.21).unwrap();
    let bcc = Lattice::centred(LatticeKind::Bcc, [8, 7, 12], 0.26).unwrap();
    let tilted = random_views(3, 7, [0.19, 0.23], 0.25, 0.1, 0.0, 0.1);
    let slanted = random_views(5, 6, [0.17, 0.2], 0.15, 0.2, 0.15, 0.15);
    vec![
        (
            "CC nn, tilted",
            view_sampling(cc.clone(), &tilted, 13, 11, 0.37 * 0.21, Kernel::Nearest, 1),
        ),
        (
            "CC trilinear, slanted, 2 x 2 rays",
            view_sampling(cc, &slanted, 12, 12, 0.41 * 0.21, Kernel::Trilinear, 2),
        ),
        (
            "BCC nn, slanted, 2 x 2 rays",
            view_sampling(
                bcc.clone(),
                &slanted,
                12,
                12,
                0.37 * 0.26,
                Kernel::Nearest,
                2,
            ),
        ),
        (
            "BCC linear box, tilted",
            view_sampling(bcc, &tilted, 13, 11, 0.33 * 0.26, Kernel::LinearBox, 1),
        ),
    ]
}

#[test]
fn per_view_pair_matches_the_cpu_reference_and_is_its_transpose() {
    let device = device();
    for (n, (what, sampling)) in problems().into_iter().enumerate() {
        let mut engine = Engine::new(&device, sampling).unwrap();
        let Agreement {
            forward: (rf, mf),
            back: (rb, mb),
            forward_total,
        } = reference_agreement(&mut engine, 40 + n as u64);
        let Adjoint {
            lhs, mismatch: rel, ..
        } = adjoint_check(&mut engine, 70 + n as u64);
        eprintln!(
            "{what}: forward vs CPU {rf:.2e} (largest {mf:.2e}), back {rb:.2e} (largest \
             {mb:.2e}), adjoint {rel:.2e}"
        );
        // Every view sees part of the volume, and every point is seen.
        assert!(forward_total > 0.0 && lhs > 0.0, "{what}");
        assert!(
            rf <= 1e-5,
            "{what}: forward differs from the reference: {rf:.3e}"
        );
        assert!(
            rb <= 1e-5,
            "{what}: back-projection differs from the reference: {rb:.3e}"
        );
        assert!(rel <= 1e-5, "{what}: adjoint mismatch {rel:.3e}");
    }
    assert_clean(&device);
}

#[test]
fn a_whole_pixel_shift_shifts_the_projection() {
    let device = device();
    let lattice = Lattice::centred(LatticeKind::Cc, [10, 10, 8], 0.2).unwrap();
    let vectors = random_views(11, 5, [0.15, 0.15], 0.2, 0.1, 0.0, 0.0);
    let (nu, nv) = (24, 20);
    // View 2 moved by 3 pixels along u and -2 along v.
    let mut shifted = vectors.clone();
    let w = &mut shifted.views[2];
    w.centre = std::array::from_fn(|i| w.centre[i] + 3.0 * w.u[i] - 2.0 * w.v[i]);
    let s0 = view_sampling(
        lattice.clone(),
        &vectors,
        nu,
        nv,
        0.05,
        Kernel::Trilinear,
        1,
    );
    let s1 = view_sampling(lattice, &shifted, nu, nv, 0.05, Kernel::Trilinear, 1);
    let mut rng = Rng::new(9);
    let x = rng.values(s0.lattice.len(), 0.0, 1.0);
    let p0 = Engine::new(&device, s0).unwrap().forward(&x).unwrap();
    let p1 = Engine::new(&device, s1).unwrap().forward(&x).unwrap();
    let view = (nu * nv) as usize;
    let peak = p0.iter().fold(0.0f32, |m, &v| m.max(v));
    let mut compared = 0;
    for k in 0..5 {
        for b in 0..nv as i64 {
            for a in 0..nu as i64 {
                let here = p1[k * view + (b * nu as i64 + a) as usize];
                let (a0, b0) = if k == 2 { (a + 3, b - 2) } else { (a, b) };
                if !(0..nu as i64).contains(&a0) || !(0..nv as i64).contains(&b0) {
                    continue;
                }
                let there = p0[k * view + (b0 * nu as i64 + a0) as usize];
                // The same rays; only the shifted origin's f32 rounding
                // moves the samples.
                assert!(
                    (here - there).abs() <= 2e-5 * peak,
                    "view {k}, pixel ({a}, {b}): {here} vs {there}"
                );
                compared += usize::from(k == 2 && there > 0.1 * peak);
            }
        }
    }
    assert!(compared > 50, "the shifted view saw too little: {compared}");
    assert_clean(&device);
}

/// The engine's forward projection of `phantom` point-sampled on
/// `sampling`'s lattice.
fn forward_of(
    device: &std::sync::Arc<vkem::vk::Device>,
    sampling: Sampling,
    phantom: &Phantom,
) -> Vec<f64> {
    let x: Vec<f32> = phantom
        .sample(&sampling.lattice)
        .iter()
        .map(|&v| v as f32)
        .collect();
    to_f64(&Engine::new(device, sampling).unwrap().forward(&x).unwrap())
}

#[test]
fn tilted_rays_agree_with_exact_ellipsoid_projections_as_the_circular_orbit_does() {
    let device = device();
    let phantom = Phantom::single(Ellipsoid {
        semi_axes: [0.5, 0.35, 0.4],
        centre: [0.15, -0.1, 0.12],
        phi_degrees: 25.0,
        density: 1.0,
    });
    let (nu, nv) = (32, 32);
    let circular = ParallelBeam::unit_square(8, 32);
    let tilted = random_views(17, 8, circular.pixel_size, 0.3, 0.15, 0.1, 0.1);
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let lattice =
            Lattice::for_box(kind, 2.0, 2.0, kind.comparable_spacing(1.0 / 24.0, false)).unwrap();
        let kernel = if kind == LatticeKind::Cc {
            Kernel::Trilinear
        } else {
            Kernel::LinearBox
        };
        let circular_sampling =
            Sampling::with_kernel(circular.clone(), lattice.clone(), 0.02, kernel).unwrap();
        let p = forward_of(&device, circular_sampling, &phantom);
        let reference_error = relative_l2(&p, &phantom.project(&circular)).0;
        let p = forward_of(
            &device,
            view_sampling(lattice, &tilted, nu, nv, 0.02, kernel, 1),
            &phantom,
        );
        let error = relative_l2(&p, &phantom.project_views(&tilted, nu, nv, 1)).0;
        // The control: the same views with every ray's tilt reversed.
        let mut reversed = tilted.clone();
        for w in &mut reversed.views {
            w.ray[2] = -w.ray[2];
        }
        let control = relative_l2(&p, &phantom.project_views(&reversed, nu, nv, 1)).0;
        eprintln!(
            "{kind:?}: relative L2 error, circular {reference_error:.4}, tilted {error:.4}, \
             against the reversed tilts {control:.4}"
        );
        assert!(
            control > 3.0 * error,
            "{kind:?}: the test cannot tell the tilt: {control:.4}"
        );
        assert!(
            error <= 1.5 * reference_error + 0.005,
            "{kind:?}: the tilted views' error {error:.4} is beyond the circular orbit's \
             {reference_error:.4}"
        );
        assert!(error < 0.05, "{kind:?}: {error:.4}");
    }
    assert_clean(&device);
}

#[test]
fn mlem_on_views_follows_the_reference() {
    let device = device();
    let lattice = Lattice::centred(LatticeKind::Bcc, [8, 8, 12], 0.25).unwrap();
    let vectors = random_views(23, 9, [0.2, 0.2], 0.2, 0.1, 0.05, 0.1);
    let sampling = view_sampling(lattice, &vectors, 12, 12, 0.1, Kernel::Nearest, 1);
    let phantom = Phantom::single(Ellipsoid {
        semi_axes: [0.6, 0.5, 0.7],
        centre: [0.05, 0.0, -0.05],
        phi_degrees: 10.0,
        density: 1.0,
    });
    let y = phantom.project_views(&vectors, 12, 12, 1);
    let iterations = 5;
    let cpu = reference::mlem(&sampling, &y, 1.0, iterations, &Default::default());
    let mut engine = Engine::with_options(&device, sampling, EngineOptions::default()).unwrap();
    let settings = MlemSettings {
        iterations,
        ..Default::default()
    };
    let y32: Vec<f32> = y.iter().map(|&v| v as f32).collect();
    let gpu = engine.reconstruct(&y32, &settings, |_, _| {}).unwrap();
    let (rel, _) = relative_l2(&to_f64(&gpu.volume), &cpu.volume);
    eprintln!("MLEM on views: GPU vs CPU relative L2 {rel:.2e}");
    assert!(
        rel <= 1e-4,
        "GPU MLEM departs from the reference: {rel:.3e}"
    );
    assert!(cpu.volume.iter().any(|&v| v > 0.5));
    drop(engine);
    assert_clean(&device);
}

#[test]
fn osem_on_views_follows_the_reference_with_the_views_in_the_subsets_order() {
    let device = device();
    let lattice = Lattice::centred(LatticeKind::Cc, [9, 9, 8], 0.22).unwrap();
    let vectors = random_views(29, 12, [0.2, 0.2], 0.25, 0.1, 0.0, 0.15);
    let sampling = view_sampling(lattice, &vectors, 12, 11, 0.1, Kernel::Trilinear, 1);
    let phantom = Phantom::single(Ellipsoid {
        semi_axes: [0.6, 0.5, 0.55],
        centre: [0.1, 0.0, 0.05],
        phi_degrees: 30.0,
        density: 1.0,
    });
    let y = phantom.project_views(&vectors, 12, 11, 1);
    let y32: Vec<f32> = y.iter().map(|&v| v as f32).collect();
    for subsets in [3, 4] {
        let options = EngineOptions {
            subsets,
            ..Default::default()
        };
        let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
        let settings = MlemSettings {
            iterations: 3,
            ..Default::default()
        };
        let gpu = engine.reconstruct(&y32, &settings, |_, _| {}).unwrap();
        let cpu = reference::osem(&sampling, &y, 1.0, 3, subsets, &Default::default());
        let (rel, _) = relative_l2(&to_f64(&gpu.volume), &cpu.volume);
        eprintln!("OSEM on views, {subsets} subsets: GPU vs CPU relative L2 {rel:.2e}");
        assert!(rel <= 2e-5, "{subsets} subsets: {rel:.3e}");
    }
    assert_clean(&device);
}

#[test]
fn the_voxel_driven_projector_on_a_circular_orbit_as_views_is_its_own() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let sampling = awkward_sampling(kind);
        let vectors = ViewVectors::of(&sampling.geometry);
        let as_views = sampling.clone().with_views(&vectors).unwrap();
        let options = EngineOptions {
            back_projector: BackProjector::VoxelDriven,
            ..Default::default()
        };
        let y = Rng::new(5).values(sampling.geometry.len(), 0.0, 1.0);
        let circular = Engine::with_options(&device, sampling, options)
            .unwrap()
            .back(&y)
            .unwrap();
        let views = Engine::with_options(&device, as_views, options)
            .unwrap()
            .back(&y)
            .unwrap();
        let (rel, largest) = relative_l2(&to_f64(&views), &to_f64(&circular));
        eprintln!("{kind:?}: voxel-driven, views vs circular {rel:.2e} (largest {largest:.2e})");
        assert!(rel <= 1e-5, "{kind:?}: {rel:.3e}");
    }
    assert_clean(&device);
}

#[test]
fn what_a_per_view_geometry_cannot_run_is_refused() {
    let device = device();
    let lattice = Lattice::centred(LatticeKind::Cc, [6, 6, 6], 0.3).unwrap();
    let vectors = random_views(1, 4, [0.3, 0.3], 0.2, 0.0, 0.0, 0.0);
    let sampling = view_sampling(lattice, &vectors, 8, 8, 0.15, Kernel::Nearest, 1);
    let e = format!(
        "{:#}",
        sampling
            .clone()
            .with_model(vkem::model::chord::Model::Chord)
            .unwrap_err()
    );
    assert!(e.contains("chord model") && e.contains("per-view"), "{e}");
    let options = EngineOptions {
        attenuation: true,
        ..Default::default()
    };
    let e = format!(
        "{:#}",
        Engine::with_options(&device, sampling, options)
            .err()
            .unwrap()
    );
    assert!(
        e.contains("per-view geometry") && e.contains("attenuation"),
        "{e}"
    );
    // A detector seen edge-on: u and v parallel along the ray.
    let mut edge_on = vectors.clone();
    edge_on.views[1].v = edge_on.views[1].ray;
    let geometry = edge_on.nominal(8, 8).unwrap();
    let lattice = Lattice::centred(LatticeKind::Cc, [6, 6, 6], 0.3).unwrap();
    let e = format!(
        "{:#}",
        Sampling::new(geometry, lattice, 0.15)
            .unwrap()
            .with_views(&edge_on)
            .unwrap_err()
    );
    assert!(e.contains("view 1") && e.contains("edge-on"), "{e}");
    assert_clean(&device);
}
