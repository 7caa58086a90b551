//! Determinism and long runs: the gather uses no float atomics, so repeated
//! reconstructions are bit-identical; a thousand iterations stay finite with
//! a non-decreasing log-likelihood.

mod common;
use common::*;
use vkem::engine::{Engine, MlemSettings};
use vkem::geometry::{ParallelBeam, Sampling};
use vkem::lattice::{Lattice, LatticeKind};
use vkem::phantom::Phantom;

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
    use vkem::kernel::Kernel;
    let device = device_with(true);
    for kernel in [Kernel::Nearest, Kernel::CubicPrefiltered] {
        let (s, y) = small(LatticeKind::Cc, 8);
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
