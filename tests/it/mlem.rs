//! MLEM on a uniform ellipsoid from exact projections, GPU against CPU.

use crate::common::*;
use vkem::engine::{Engine, EngineOptions, MlemSettings};
use vkem::mlem::CorrectionPolicy;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::phantom::{Ellipsoid, Phantom};
use vkem::reference;

fn rmse(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
}

fn problem(kind: LatticeKind) -> (Sampling, Phantom) {
    let n = 16;
    let geometry = ParallelBeam::unit_square(20, n);
    let pitch = geometry.pixel_size[0];
    let lattice = Lattice::for_box(kind, 2.0, 2.0, kind.comparable_spacing(pitch, false)).unwrap();
    let phantom = Phantom::single(Ellipsoid {
        semi_axes: [0.62, 0.5, 0.45],
        centre: [0.05, -0.03, 0.02],
        phi_degrees: 25.0,
        density: 1.0,
    });
    (
        Sampling::new(geometry, lattice, pitch / 2.0).unwrap(),
        phantom,
    )
}

fn mlem_converges(kind: LatticeKind) {
    let (sampling, phantom) = problem(kind);
    let truth = phantom.sample(&sampling.lattice);
    let exact: Vec<f32> = phantom
        .project(&sampling.geometry)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let device = device();
    let mut engine = Engine::with_slots(&device, sampling.clone(), 5).unwrap();

    let mut errors = vec![rmse(&vec![1.0; truth.len()], &truth)];
    let mut ll = Vec::new();
    let mut last_volume = Vec::new();
    for iterations in [2, 6, 16] {
        let settings = MlemSettings {
            iterations,
            iterations_per_submit: 4,
            ..Default::default()
        };
        let result = engine.reconstruct(&exact, &settings, |_, _| {}).unwrap();
        assert!(
            result.volume.iter().all(|v| v.is_finite() && *v >= 0.0),
            "non-finite or negative value"
        );
        assert!(result.initial_log_likelihood.is_finite());
        errors.push(rmse(&to_f64(&result.volume), &truth));
        ll = std::iter::once(result.initial_log_likelihood)
            .chain(result.records.iter().map(|r| r.log_likelihood))
            .collect();
        for r in &result.records {
            assert!(r.log_likelihood.is_finite() && r.seconds.is_finite() && r.seconds >= 0.0);
            // lavapipe has timestamps: a phase each, adding up to the iteration.
            let p = r.phases.expect("lavapipe has timestamps");
            let phases = p.to_array();
            assert!(phases.iter().all(|s| s.is_finite() && *s >= 0.0), "{p:?}");
            let sum: f64 = phases.iter().sum();
            assert!(
                (sum - r.seconds).abs() <= 1e-9 * r.seconds.max(1e-3),
                "{p:?} {}",
                r.seconds
            );
            assert!(p.forward > 0.0 && p.gather > 0.0, "{p:?}");
            assert_eq!(r.counts.unexplained_rays, 0, "iteration {}", r.iteration);
            assert_eq!(r.counts.capped_ratios, 0, "iteration {}", r.iteration);
        }
        last_volume = to_f64(&result.volume);
    }
    eprintln!("{kind:?}: RMSE after 0, 2, 6, 16 iterations: {errors:?}");
    // MLEM semi-converges: with sharp edges the error against point samples
    // may rise again late; it must fall over the first iterations and stay
    // far below the start.
    assert!(
        errors[1] < errors[0] && errors[2] < errors[1],
        "{kind:?}: RMSE did not fall: {errors:?}"
    );
    assert!(
        errors[3] < 0.2 * errors[0],
        "{kind:?}: RMSE did not fall: {errors:?}"
    );
    // Monotone log-likelihood, within f32 summation rounding.
    let scale: f64 = exact.iter().map(|&y| f64::from(y)).sum();
    for (i, w) in ll.windows(2).enumerate() {
        assert!(
            w[1] >= w[0] - 1e-5 * scale,
            "{kind:?}: log-likelihood fell at iteration {}: {} -> {}",
            i + 1,
            w[0],
            w[1]
        );
    }
    assert!(ll.last().unwrap() > &ll[0]);

    // The same 16 iterations in f64 on the CPU.
    let cpu = reference::mlem(
        &sampling,
        &to_f64(&exact),
        1.0,
        16,
        &CorrectionPolicy::default(),
    );
    let (rel, max) = relative_l2(&last_volume, &cpu.volume);
    eprintln!(
        "{kind:?}: GPU vs CPU MLEM after 16 iterations: relative L2 {rel:.2e}, largest {max:.2e}"
    );
    assert!(
        rel <= 1e-4,
        "{kind:?}: GPU MLEM differs from the f64 reference by {rel:.3e}"
    );
    // Every iteration's, those that end a submit (4, 8, 12) included,
    // which the next submit's first correction gives.
    assert_eq!(ll.len(), cpu.log_likelihood.len());
    for (k, (ll_gpu, ll_cpu)) in ll.iter().zip(&cpu.log_likelihood).enumerate() {
        assert!(
            (ll_cpu - ll_gpu).abs() <= 1e-4 * ll_cpu.abs().max(scale),
            "log-likelihood after {k}: GPU {ll_gpu} vs CPU {ll_cpu}"
        );
    }
    drop(engine);
    assert_clean(&device);
}

#[test]
fn mlem_on_uniform_ellipsoid_cc() {
    mlem_converges(LatticeKind::Cc);
}

#[test]
fn mlem_on_uniform_ellipsoid_bcc() {
    mlem_converges(LatticeKind::Bcc);
}

/// Points outside every ray stay at 0 and are counted; rays the model
/// cannot explain are counted and never produce NaN.
#[test]
fn safety_rules_fire_and_are_counted() {
    // A detector narrower than the volume leaves lattice points unseen.
    let lattice = Lattice::centred(LatticeKind::Cc, [12, 12, 4], 0.1).unwrap();
    let geometry = ParallelBeam {
        angles: vec![0.0],
        nu: 4,
        nv: 4,
        pixel_size: [0.1, 0.1],
        center_offset: [0.0, 0.0],
    };
    let sampling = Sampling::new(geometry, lattice, 0.05).unwrap();
    let mut y = vec![1.0f32; sampling.geometry.len()];
    y[0] = 0.0;
    let device = device();
    // The rule for a ray that measured 0 fires only where such rays are
    // corrected, not skipped.
    let options = EngineOptions {
        skip_zero_rays: false,
        ..Default::default()
    };
    let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
    let settings = MlemSettings {
        iterations: 3,
        ..Default::default()
    };
    let result = engine.reconstruct(&y, &settings, |_, _| {}).unwrap();
    let cpu = reference::mlem(&sampling, &to_f64(&y), 1.0, 3, &CorrectionPolicy::default());
    let unseen = cpu.counts.unseen_lattice_points;
    assert_eq!(unseen, 12 * 12 * 4 - 4 * 12 * 4);
    for r in &result.records {
        assert_eq!(r.counts.unseen_lattice_points, unseen);
    }
    assert!(result.volume.iter().all(|v| v.is_finite()));
    // After the first update, the column behind the zero datum is 0: its ray
    // is then empty, counted from the second iteration's correction on.
    assert_eq!(result.records[0].counts.empty_rays, 0);
    assert_eq!(result.records[1].counts.empty_rays, 1);
    assert!(result.records.iter().all(|r| r.skipped_rays == 0));
    // With the skip the zero datum is skipped in every iteration instead,
    // and the estimate is the same.
    let mut engine = Engine::new(&device, sampling.clone()).unwrap();
    let skipping = engine.reconstruct(&y, &settings, |_, _| {}).unwrap();
    assert_eq!(skipping.volume, result.volume);
    for r in &skipping.records {
        assert_eq!((r.skipped_rays, r.counts.empty_rays), (1, 0));
    }
    drop(engine);
    assert_clean(&device);
}

/// The metrics pass tracks RMSE, PSNR and the region's variance every
/// iteration; its figures equal the host's f64 ones on the downloaded volume.
#[test]
fn figures_of_merit_match_the_host() {
    use vkem::engine::EngineOptions;
    use vkem::mlem::host_figures;
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let (sampling, phantom) = problem(kind);
        let truth: Vec<f32> = phantom
            .sample(&sampling.lattice)
            .iter()
            .map(|&v| v as f32)
            .collect();
        let region = phantom.region_mask(&sampling.lattice, &[0], 0.15);
        assert!(region.iter().filter(|&&m| m > 0.0).count() > 50);
        let exact: Vec<f32> = phantom
            .project(&sampling.geometry)
            .iter()
            .map(|&v| v as f32)
            .collect();
        let device = device();
        let options = EngineOptions {
            iterations_per_submit: 3,
            figures_of_merit: true,
            ..Default::default()
        };
        let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
        engine.set_truth(&truth, Some(&region)).unwrap();
        let mut previous = f64::INFINITY;
        for iterations in [1, 3, 5] {
            let settings = MlemSettings {
                iterations,
                iterations_per_submit: 3,
                ..Default::default()
            };
            let result = engine.reconstruct(&exact, &settings, |_, _| {}).unwrap();
            assert_eq!(result.records.len(), iterations as usize);
            let gpu = result
                .records
                .last()
                .unwrap()
                .figures
                .expect("figures tracked");
            let host = host_figures(&result.volume, &truth, Some(&region));
            eprintln!("{kind:?} after {iterations}: GPU {gpu:?}, host {host:?}");
            assert!((gpu.rmse - host.rmse).abs() <= 1e-5 * host.rmse);
            assert!((gpu.psnr_db - host.psnr_db).abs() <= 1e-4);
            let (gv, hv) = (gpu.region_variance.unwrap(), host.region_variance.unwrap());
            assert!(
                (gv - hv).abs() <= 1e-3 * hv + 1e-12,
                "variance {gv} vs {hv}"
            );
            assert!(gpu.rmse < previous);
            previous = gpu.rmse;
        }
        drop(engine);
        assert_clean(&device);
    }
}

/// The count-matched start projects to the data's total counts.
#[test]
fn count_matched_start_matches_the_counts() {
    let (sampling, phantom) = problem(LatticeKind::Bcc);
    let y: Vec<f32> = phantom
        .project(&sampling.geometry)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let device = device();
    let mut engine = Engine::new(&device, sampling.clone()).unwrap();
    let c = engine.count_matched_start(&y).unwrap();
    let p: f64 = engine
        .forward(&vec![c; sampling.lattice.len()])
        .unwrap()
        .iter()
        .map(|&v| f64::from(v))
        .sum();
    let total: f64 = y.iter().map(|&v| f64::from(v)).sum();
    assert!((p - total).abs() <= 1e-5 * total, "{p} vs {total}");
    assert!(engine.count_matched_start(&vec![0.0; y.len()]).is_err());
    drop(engine);
    assert_clean(&device);
}
