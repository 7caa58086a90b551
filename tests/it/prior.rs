//! The device's prior pass against its f64 twin (src/model/prior.rs): the
//! gradient at every point and the value, quadratic and relative
//! difference, on CC's 26- and BCC's 14-neighbourhood.

use crate::common::*;
use vkem::engine::{Engine, EngineOptions};
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::prior::{self, Prior, PriorKind, Relaxation};

#[test]
fn the_device_prior_equals_its_f64_twin_on_both_lattices() {
    let device = device();
    let priors = [
        Prior::new(PriorKind::Quadratic, 1.0).unwrap(),
        Prior::new(
            PriorKind::RelativeDifference {
                gamma: 2.0,
                epsilon: 1e-3,
            },
            1.0,
        )
        .unwrap(),
        Prior::new(
            PriorKind::RelativeDifference {
                gamma: 0.0,
                epsilon: 0.0,
            },
            1.0,
        )
        .unwrap(),
    ];
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let lattice = match kind {
            LatticeKind::Cc => Lattice::centred(kind, [9, 7, 6], 0.2).unwrap(),
            LatticeKind::Bcc => Lattice::centred(kind, [7, 8, 10], 0.25).unwrap(),
        };
        let geometry = ParallelBeam::unit_square(4, 8);
        let sampling = Sampling::new(geometry, lattice.clone(), 0.1).unwrap();
        // Values in [0, 2) with a quarter of them 0 (an estimate's
        // support), where the relative difference's denominator vanishes
        // between two zeros.
        let mut x = Rng::new(3).values(lattice.len(), -0.5, 2.0);
        for v in &mut x {
            *v = v.max(0.0);
        }
        let x64 = to_f64(&x);
        for p in &priors {
            let options = EngineOptions {
                prior: Some(*p),
                ..Default::default()
            };
            let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
            let (value, gradient) = engine.prior_gradient(&x).unwrap();
            let cpu_value = prior::value(p, &lattice, &x64);
            let cpu_gradient = prior::gradient(p, &lattice, &x64);
            let (rel, largest) = relative_l2(&to_f64(&gradient), &cpu_gradient);
            let value_error = (value - cpu_value).abs() / cpu_value;
            eprintln!(
                "{kind:?} {:?}: gradient relative L2 {rel:.2e} (largest {largest:.2e}), value \
                 {value:.6e} vs {cpu_value:.6e}",
                p.kind
            );
            assert!(cpu_value > 0.0);
            assert!(rel <= 1e-6, "{kind:?} {:?}: gradient {rel:.3e}", p.kind);
            assert!(
                value_error <= 1e-6,
                "{kind:?} {:?}: value {value_error:.3e}",
                p.kind
            );
            assert!(gradient.iter().all(|g| g.is_finite()));
            // Values near f32's least (where BSREM drives a point towards
            // 0): d^2 / D^2 would underflow to 0 / 0; the gradient stays
            // finite and the twin's.
            let tiny: Vec<f32> = x
                .iter()
                .map(|&v| if v > 1.0 { 1e-38 } else { 0.0 })
                .collect();
            let (_, gradient) = engine.prior_gradient(&tiny).unwrap();
            let cpu = prior::gradient(p, &lattice, &to_f64(&tiny));
            assert!(
                gradient.iter().all(|g| g.is_finite()),
                "{kind:?} {:?}",
                p.kind
            );
            let (rel, _) = relative_l2(&to_f64(&gradient), &cpu);
            assert!(
                rel <= 1e-5 || cpu.iter().all(|&g| g.abs() < 1e-30),
                "{rel:.3e}"
            );
        }
    }
    assert_clean(&device);
}

#[test]
fn an_engine_without_a_prior_says_so() {
    let device = device();
    let sampling = awkward_sampling(LatticeKind::Cc);
    let n = sampling.lattice.len();
    let mut engine = Engine::new(&device, sampling).unwrap();
    let e = format!("{:#}", engine.prior_gradient(&vec![1.0; n]).unwrap_err());
    assert!(e.contains("without a prior"), "{e}");
    assert_clean(&device);
}

/// A scan of one ellipsoid at 1000 counts per unit (so that the engine's
/// data scale is not 1) on `kind`, and its sampling.
fn scan(kind: LatticeKind) -> (Sampling, Vec<f64>) {
    use vkem::model::phantom::{Ellipsoid, Phantom};
    let geometry = ParallelBeam::unit_square(10, 10);
    let spacing = kind.comparable_spacing(0.2, false);
    let lattice = Lattice::for_box(kind, 2.0, 2.0, spacing).unwrap();
    let sampling =
        Sampling::with_kernel(geometry, lattice, 0.1, vkem::model::kernel::Kernel::Nearest)
            .unwrap();
    let y = Phantom::single(Ellipsoid {
        semi_axes: [0.6, 0.45, 0.5],
        centre: [0.1, 0.0, 0.05],
        phi_degrees: 20.0,
        density: 1.0,
    })
    .project(&sampling.geometry)
    .iter()
    .map(|v| 1000.0 * v)
    .collect();
    (sampling, y)
}

fn reconstruct(
    device: &std::sync::Arc<vkem::vk::Device>,
    sampling: &Sampling,
    y: &[f64],
    subsets: u32,
    prior: Option<Prior>,
    iterations: u32,
) -> vkem::engine::MlemResult {
    reconstruct_with(device, sampling, y, subsets, prior, None, iterations)
}

fn reconstruct_with(
    device: &std::sync::Arc<vkem::vk::Device>,
    sampling: &Sampling,
    y: &[f64],
    subsets: u32,
    prior: Option<Prior>,
    bsrem: Option<Relaxation>,
    iterations: u32,
) -> vkem::engine::MlemResult {
    let options = EngineOptions {
        subsets,
        prior,
        bsrem,
        ..Default::default()
    };
    let mut engine = Engine::with_options(device, sampling.clone(), options).unwrap();
    let settings = vkem::engine::MlemSettings {
        iterations,
        iterations_per_submit: 2,
        ..Default::default()
    };
    let y32: Vec<f32> = y.iter().map(|&v| v as f32).collect();
    engine.reconstruct(&y32, &settings, |_, _| {}).unwrap()
}

#[test]
fn beta_zero_is_mlem_and_osem_to_the_bit() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let (sampling, y) = scan(kind);
        for subsets in [1, 5] {
            let plain = reconstruct(&device, &sampling, &y, subsets, None, 4);
            for kind_of in [
                PriorKind::Quadratic,
                PriorKind::RelativeDifference {
                    gamma: 2.0,
                    epsilon: 1e-3,
                },
            ] {
                let zero = Prior::new(kind_of, 0.0).unwrap();
                let map = reconstruct(&device, &sampling, &y, subsets, Some(zero), 4);
                assert_eq!(
                    map.volume, plain.volume,
                    "{kind:?}, {subsets} subsets, {kind_of:?}"
                );
                // The objective is the log-likelihood (beta R = 0).
                for (a, b) in map.records.iter().zip(&plain.records) {
                    assert!(a.log_likelihood.is_nan() == b.log_likelihood.is_nan());
                    if !a.log_likelihood.is_nan() {
                        assert_eq!(a.objective, a.log_likelihood);
                        assert!(a.prior_value > 0.0);
                    }
                }
            }
        }
    }
    assert_clean(&device);
}

#[test]
fn one_step_late_map_follows_the_reference_and_logs_its_objective() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let (sampling, y) = scan(kind);
        let priors = [
            Prior::new(PriorKind::Quadratic, 2e-5).unwrap(),
            Prior::new(
                PriorKind::RelativeDifference {
                    gamma: 2.0,
                    epsilon: 1.0,
                },
                0.05,
            )
            .unwrap(),
        ];
        for prior in priors {
            for subsets in [1, 5] {
                let gpu = reconstruct(&device, &sampling, &y, subsets, Some(prior), 4);
                let terms = vkem::reference::DataTerms {
                    prior: Some(prior),
                    ..Default::default()
                };
                let cpu = vkem::reference::osem_with(
                    &sampling,
                    &y,
                    &terms,
                    1.0,
                    4,
                    subsets,
                    &Default::default(),
                );
                let plain =
                    vkem::reference::osem(&sampling, &y, 1.0, 4, subsets, &Default::default());
                let (rel, _) = relative_l2(&to_f64(&gpu.volume), &cpu.volume);
                let (moved, _) = relative_l2(&cpu.volume, &plain.volume);
                let last = gpu.records.last().unwrap();
                let r = prior::value(&prior, &sampling.lattice, &to_f64(&gpu.volume));
                eprintln!(
                    "{kind:?} {:?}, {subsets} subsets: GPU vs CPU {rel:.2e}, the prior moved the \
                     estimate by {moved:.3}; R {:.6e} (CPU of the GPU's volume {r:.6e}), \
                     objective {:.6e}, guarded {}",
                    prior.kind, last.prior_value, last.objective, last.prior_guarded
                );
                assert!(moved > 1e-3, "the prior did nothing: {moved:.3e}");
                assert!(
                    rel <= 1e-4,
                    "{kind:?} {:?}, {subsets}: {rel:.3e}",
                    prior.kind
                );
                assert!((last.prior_value - r).abs() <= 1e-4 * r);
                let expect = last.log_likelihood - prior.beta * last.prior_value;
                assert!((last.objective - expect).abs() <= 1e-9 * expect.abs());
                // The penalty smooths: its value falls below MLEM's.
                let rough = prior::value(&prior, &sampling.lattice, &plain.volume);
                assert!(r < rough, "R {r} against the unpenalised {rough}");
            }
        }
    }
    assert_clean(&device);
}

#[test]
fn bsrem_follows_the_reference_raises_its_objective_and_reaches_one_fixed_point() {
    let device = device();
    let (sampling, y) = scan(LatticeKind::Bcc);
    let prior = Prior::new(
        PriorKind::RelativeDifference {
            gamma: 2.0,
            epsilon: 1.0,
        },
        0.05,
    )
    .unwrap();
    let relaxation = Relaxation::new(0.8, 0.3).unwrap();
    for subsets in [1, 5] {
        let gpu = reconstruct_with(
            &device,
            &sampling,
            &y,
            subsets,
            Some(prior),
            Some(relaxation),
            4,
        );
        let terms = vkem::reference::DataTerms {
            prior: Some(prior),
            bsrem: Some(relaxation),
            ..Default::default()
        };
        let cpu =
            vkem::reference::osem_with(&sampling, &y, &terms, 1.0, 4, subsets, &Default::default());
        let (rel, _) = relative_l2(&to_f64(&gpu.volume), &cpu.volume);
        eprintln!("BSREM, {subsets} subsets: GPU vs CPU {rel:.2e}");
        assert!(rel <= 1e-4, "{subsets} subsets: {rel:.3e}");
    }
    // MLEM-BSREM: the objective rises from iterate to iterate.
    let run = reconstruct_with(&device, &sampling, &y, 1, Some(prior), Some(relaxation), 12);
    let objectives: Vec<f64> = run.records.iter().map(|r| r.objective).collect();
    eprintln!("BSREM objectives: {objectives:?}");
    for w in objectives.windows(2) {
        assert!(w[1] >= w[0] - 1e-7 * w[0].abs(), "{objectives:?}");
    }
    // One fixed point whatever the subsets: 1 and 8 subsets, run long
    // with a decreasing relaxation, end at the same objective (to 1% of
    // its rise from the first iterate) and near the same volume (far
    // nearer each other than to the unpenalised estimate).
    let quadratic = Prior::new(PriorKind::Quadratic, 2e-4).unwrap();
    let slow = Relaxation::new(0.3, 0.02).unwrap();
    let one = reconstruct_with(&device, &sampling, &y, 1, Some(quadratic), Some(slow), 300);
    let eight = reconstruct_with(&device, &sampling, &y, 8, Some(quadratic), Some(slow), 300);
    let plain = reconstruct(&device, &sampling, &y, 1, None, 300);
    let (gap, _) = relative_l2(&to_f64(&eight.volume), &to_f64(&one.volume));
    let (map_vs_ml, _) = relative_l2(&to_f64(&one.volume), &to_f64(&plain.volume));
    let objective = |r: &vkem::engine::MlemResult| r.records.last().unwrap().objective;
    let rise = objective(&one) - one.records[0].objective;
    let apart = (objective(&one) - objective(&eight)).abs();
    eprintln!(
        "BSREM 1 against 8 subsets: volumes {gap:.2e} apart (MAP against ML {map_vs_ml:.3}); \
         objectives {:.8e} and {:.8e}, {apart:.3e} apart of a rise of {rise:.3e}",
        objective(&one),
        objective(&eight)
    );
    assert!(apart < 0.01 * rise, "{apart:.3e} of {rise:.3e}");
    assert!(gap < 0.2 * map_vs_ml, "{gap:.3e} against {map_vs_ml:.3e}");
    assert_clean(&device);
}

#[test]
fn the_objective_stopping_rule_stops_when_the_objective_settles() {
    let device = device();
    let (sampling, y) = scan(LatticeKind::Cc);
    let y32: Vec<f32> = y.iter().map(|&v| v as f32).collect();
    let prior = Prior::new(PriorKind::Quadratic, 2e-5).unwrap();
    for (subsets, prior) in [(1, None), (5, Some(prior))] {
        let run = |tol: f64, iterations: u32| {
            let options = EngineOptions {
                subsets,
                prior,
                ..Default::default()
            };
            let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
            let settings = vkem::engine::MlemSettings {
                iterations,
                iterations_per_submit: 4,
                stop: vkem::engine::StopRule {
                    objective: Some(tol),
                    estimate: None,
                },
                ..Default::default()
            };
            engine.reconstruct(&y32, &settings, |_, _| {}).unwrap()
        };
        let stopped = run(1e-4, 200);
        let why = stopped
            .stopped
            .clone()
            .expect("the rule fires before 200 iterations");
        let ran = stopped.records.len() as u32 / subsets;
        eprintln!("{subsets} subsets: {why}");
        assert!(
            ran < 200 && why.contains(&format!("stopped after {ran} of 200")),
            "{why}"
        );
        // The rule held at the stop: the objectives known at the last two
        // submits' ends (full iterations) differ by less than the tolerance.
        let objective = |r: &vkem::mlem::IterationRecord| {
            if r.objective.is_nan() {
                r.log_likelihood
            } else {
                r.objective
            }
        };
        let known: Vec<(usize, f64)> = stopped
            .records
            .iter()
            .enumerate()
            .filter(|(_, r)| !objective(r).is_nan())
            .map(|(i, r)| (i, objective(r)))
            .collect();
        let (&(i1, a), &(i2, b)) = (&known[known.len() - 2], &known[known.len() - 1]);
        let per = ((i2 - i1) as f64 / f64::from(subsets)).max(1.0);
        assert!((b - a).abs() / b.abs() / per < 1e-4, "{a} {b}");
        // A tolerance it never meets runs every iteration, to the bit of a
        // run without the rule.
        let all = run(1e-14, 8);
        assert!(all.stopped.is_none() && all.records.len() as u32 == 8 * subsets);
        let plain = reconstruct(&device, &sampling, &y, subsets, prior, 8);
        assert_eq!(all.volume, plain.volume);
    }
    assert_clean(&device);
}

/// `change:TOL` stops at the first full iteration whose estimate moved by
/// less than TOL (relative L2), judged against separate runs of k - 2,
/// k - 1 and k iterations: the stopped volume is iterate k to the bit,
/// the change it reports is that between iterates k - 1 and k, and the
/// change before it was not yet below the tolerance. MLEM and OSEM.
#[test]
fn the_estimate_change_rule_stops_at_the_first_small_step() {
    let device = device();
    let (sampling, y) = scan(LatticeKind::Bcc);
    let y32: Vec<f32> = y.iter().map(|&v| v as f32).collect();
    for subsets in [1, 4] {
        let options = EngineOptions {
            subsets,
            ..Default::default()
        };
        let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
        let tol = 2e-3;
        let settings = vkem::engine::MlemSettings {
            iterations: 200,
            stop: vkem::engine::StopRule {
                objective: None,
                estimate: Some(tol),
            },
            ..Default::default()
        };
        let stopped = engine.reconstruct(&y32, &settings, |_, _| {}).unwrap();
        let why = stopped.stopped.clone().expect("the rule fires");
        let k = stopped.records.len() as u32 / subsets;
        eprintln!("{subsets} subsets: {why}");
        assert!(
            k >= 3 && why.contains(&format!("stopped after {k} of 200")),
            "{why}"
        );
        let reported: f64 = why
            .split("changed by ")
            .nth(1)
            .and_then(|s| s.split(' ').next())
            .and_then(|s| s.parse().ok())
            .expect("the change in the message");
        let iterate = |n: u32| reconstruct(&device, &sampling, &y, subsets, None, n).volume;
        let (before, last, now) = (iterate(k - 2), iterate(k - 1), iterate(k));
        assert_eq!(stopped.volume, now, "the stopped volume is iterate {k}");
        let change = vkem::engine::relative_change(&last, &now);
        assert!(change < tol, "{change}");
        assert!(
            (change - reported).abs() <= 1e-3 * change,
            "{change} against {reported}"
        );
        let earlier = vkem::engine::relative_change(&before, &last);
        assert!(
            earlier >= tol,
            "iteration {} already moved only {earlier}",
            k - 1
        );
    }
    assert_clean(&device);
}
