//! Determinism and long runs: the gather uses no float atomics, so repeated
//! reconstructions are bit-identical; a thousand iterations stay finite with
//! a non-decreasing log-likelihood.

use crate::common::*;
use vkem::engine::{Engine, MlemSettings};
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::phantom::Phantom;

fn small(kind: LatticeKind, n: u32) -> (Sampling, Vec<f32>) {
    let geometry = ParallelBeam::unit_square(12, n);
    let pitch = geometry.pixel_size[0];
    let lattice = Lattice::for_box(kind, 2.0, 2.0, kind.comparable_spacing(pitch, false)).unwrap();
    let sampling = Sampling::new(geometry, lattice, pitch / 2.0).unwrap();
    let y = Phantom::shepp_logan()
        .project(&sampling.geometry)
        .iter()
        .map(|&v| v as f32)
        .collect();
    (sampling, y)
}

#[test]
fn reconstructions_are_bit_identical_across_runs() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let (sampling, y) = small(kind, 16);
        let settings = MlemSettings {
            iterations: 6,
            ..Default::default()
        };
        let run = || {
            let mut e = Engine::new(&device, sampling.clone()).unwrap();
            let r = e.reconstruct(&y, &settings, |_, _| {}).unwrap();
            (r.volume, r.records.last().unwrap().log_likelihood)
        };
        let (a, la) = run();
        let (b, lb) = run();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b), "{kind:?}: two runs differ");
        assert_eq!(
            la.to_bits(),
            lb.to_bits(),
            "{kind:?}: log-likelihoods differ"
        );
    }
    assert_clean(&device);
}

#[test]
fn a_thousand_iterations_stay_finite_and_monotone() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let (sampling, y) = small(kind, 8);
        let mut e = Engine::with_slots(&device, sampling, 101).unwrap();
        let settings = MlemSettings {
            iterations: 1000,
            iterations_per_submit: 100,
            ..Default::default()
        };
        let r = e.reconstruct(&y, &settings, |_, _| {}).unwrap();
        assert!(
            r.volume.iter().all(|v| v.is_finite() && *v >= 0.0),
            "{kind:?}"
        );
        let scale: f64 = y.iter().map(|&v| f64::from(v)).sum();
        let mut previous = r.initial_log_likelihood;
        for rec in &r.records {
            assert!(rec.log_likelihood.is_finite());
            assert!(
                rec.log_likelihood >= previous - 1e-5 * scale,
                "{kind:?}: log-likelihood fell at iteration {}: {previous} -> {}",
                rec.iteration,
                rec.log_likelihood
            );
            previous = rec.log_likelihood;
        }
        eprintln!(
            "{kind:?}: 1000 iterations, log-likelihood {:.6e} -> {:.6e}, capped ratios {}",
            r.initial_log_likelihood,
            previous,
            r.records
                .iter()
                .map(|x| x.counts.capped_ratios)
                .sum::<u64>()
        );
    }
    assert_clean(&device);
}

/// One full reconstruction (sensitivity, iterations, figures of merit,
/// prefilter passes) under the validation layer's synchronisation checks:
/// the barriers `plan_barriers` derives leave no hazard.
#[test]
fn synchronisation_validation_finds_no_hazard() {
    use vkem::engine::EngineOptions;
    use vkem::model::kernel::Kernel;
    let device = device_with(true);
    for (kind, kernel) in [
        (LatticeKind::Cc, Kernel::Nearest),
        (LatticeKind::Cc, Kernel::CubicPrefiltered),
        (LatticeKind::Bcc, Kernel::QuinticBoxPrefiltered),
    ] {
        let (s, y) = small(kind, 8);
        let sampling = Sampling::with_kernel(s.geometry, s.lattice, s.dt, kernel).unwrap();
        let truth: Vec<f32> = Phantom::shepp_logan()
            .sample(&sampling.lattice)
            .iter()
            .map(|&v| v as f32)
            .collect();
        let options = EngineOptions {
            figures_of_merit: true,
            iterations_per_submit: 3,
            ..Default::default()
        };
        let mut e = Engine::with_options(&device, sampling, options).unwrap();
        e.set_truth(&truth, None).unwrap();
        let settings = MlemSettings {
            iterations: 5,
            iterations_per_submit: 3,
            ..Default::default()
        };
        e.reconstruct(&y, &settings, |_, _| {}).unwrap();
    }
    assert_clean(&device);
}

/// A projection set larger than one storage-buffer binding (lavapipe:
/// 128 MiB) is projected and back-projected correctly: projection sets live
/// in 3D images, which that range does not limit.
#[test]
fn projection_sets_beyond_one_binding_work() {
    use vkem::reference;
    let device = device();
    let range = u64::from(device.info.limits.max_storage_buffer_range);
    let (nu, nv) = (256u32, 256u32);
    let m = (range / 4).div_ceil(u64::from(nu * nv)) as u32 + 1;
    let geometry = ParallelBeam {
        angles: ParallelBeam::full_circle(m),
        nu,
        nv,
        pixel_size: [2.0 / 256.0, 2.0 / 256.0],
        center_offset: [0.0, 0.0],
    };
    assert!(geometry.len() as u64 * 4 > range);
    let lattice = Lattice::centred(LatticeKind::Cc, [6, 6, 6], 0.3).unwrap();
    let sampling = Sampling::new(geometry, lattice, 0.1).unwrap();
    let mut rng = Rng::new(4);
    let x = rng.values(sampling.lattice.len(), 0.5, 1.5);
    let mut e = Engine::new(&device, sampling.clone()).unwrap();
    let gpu = to_f64(&e.forward(&x).unwrap());
    let cpu = reference::forward(&sampling, &to_f64(&x));
    let (rel, _) = relative_l2(&gpu, &cpu);
    eprintln!(
        "{} values ({} MiB, binding range {} MiB): forward relative L2 {rel:.2e}",
        gpu.len(),
        (gpu.len() * 4) >> 20,
        range >> 20
    );
    assert!(rel <= 1e-4);
    // Each voxel spans about 38 x 38 pixels: the gather is split over angles
    // to stay within one invocation's loop budget.
    let ones = vec![1.0; gpu.len()];
    let back = to_f64(&e.back(&vec![1.0f32; gpu.len()]).unwrap());
    let (rb, _) = relative_l2(&back, &reference::back(&sampling, &ones));
    assert!(rb <= 1e-4, "{rb}");
    drop(e);
    assert_clean(&device);
}

/// A volume larger than one storage-buffer binding (lavapipe: 128 MiB):
/// volumes live in 3D images too, so a 330^3 lattice (144 MB) projects and
/// back-projects like the CPU reference.
#[test]
fn volumes_beyond_one_binding_work() {
    use vkem::reference;
    let device = device();
    let range = u64::from(device.info.limits.max_storage_buffer_range);
    let n = 330u32;
    let mut geometry = ParallelBeam::unit_square(2, n);
    geometry.angles = vec![0.3, 1.9];
    let pitch = geometry.pixel_size[0];
    let lattice = Lattice::for_box(LatticeKind::Cc, 2.0, 2.0, pitch).unwrap();
    assert!(lattice.len() as u64 * 4 > range, "{:?}", lattice.dims);
    let sampling = Sampling::new(geometry, lattice, pitch / 2.0).unwrap();
    let mut rng = Rng::new(6);
    let x = rng.values(sampling.lattice.len(), 0.5, 1.5);
    let mut e = Engine::new(&device, sampling.clone()).unwrap();
    let gpu = to_f64(&e.forward(&x).unwrap());
    let (rel, _) = relative_l2(&gpu, &reference::forward(&sampling, &to_f64(&x)));
    let y = rng.values(sampling.geometry.len(), 0.5, 1.5);
    let back = to_f64(&e.back(&y).unwrap());
    let (rb, _) = relative_l2(&back, &reference::back(&sampling, &to_f64(&y)));
    eprintln!(
        "{:?} lattice ({} MiB, binding range {} MiB): forward relative L2 {rel:.2e}, back {rb:.2e}",
        sampling.lattice.dims,
        (sampling.lattice.len() * 4) >> 20,
        range >> 20
    );
    assert!(rel <= 1e-4 && rb <= 1e-4, "{rel:.3e} {rb:.3e}");
    drop(e);
    assert_clean(&device);
}

/// On lavapipe a ray whose loops would pass its 65535-iteration limit is
/// refused with the limit named, not computed short.
#[test]
fn lavapipe_loop_limit_is_refused_not_truncated() {
    use vkem::model::kernel::Kernel;
    let device = device();
    let geometry = ParallelBeam::unit_square(4, 8);
    let lattice = Lattice::for_box(LatticeKind::Cc, 2.0, 2.0, 0.25).unwrap();
    // Cubic: 85 loop iterations per sample; 2000 samples per ray.
    let sampling = Sampling::with_kernel(geometry, lattice, 0.0015, Kernel::CubicBspline).unwrap();
    let result = Engine::new(&device, sampling);
    if device.info.name.contains("llvmpipe") {
        let e = format!("{}", result.err().expect("accepted a truncated ray"));
        assert!(e.contains("65535 loop iterations"), "{e}");
    } else {
        assert!(result.is_ok());
    }
    assert_clean(&device);
}
