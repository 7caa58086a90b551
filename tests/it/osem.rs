//! Ordered subsets (OSEM, DESIGN section 9) on the GPU: against the f64
//! CPU OSEM, count conservation of the last subset, many subsets of one
//! angle each without NaN, and the log's rows; S = 1 runs MLEM's own
//! operations (`engine::recording` unit tests, and the demo's unchanged
//! figures).

use crate::common::*;
use crate::rng::Rng;
use vkem::engine::recording::SubsetSensitivity;
use vkem::engine::{Engine, EngineOptions, LikelihoodSchedule, MlemSettings};
use vkem::mlem::subsets::ordered_subsets;
use vkem::mlem::CorrectionPolicy;
use vkem::model::chord::Model;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::reference;

fn engine(device: &std::sync::Arc<vkem::vk::Device>, s: &Sampling, subsets: u32) -> Engine {
    let options = EngineOptions {
        subsets,
        ..Default::default()
    };
    Engine::with_options(device, s.clone(), options).unwrap()
}

/// Data from the model itself: the projection of a random positive volume.
fn data(s: &Sampling, seed: u64) -> Vec<f64> {
    let truth: Vec<f64> = to_f64(&Rng::new(seed).values(s.lattice.len(), 0.2, 1.0));
    reference::forward(s, &truth)
}

#[test]
fn osem_matches_the_cpu_osem() {
    let device = device();
    for (n, s) in [
        awkward_sampling(LatticeKind::Cc),
        awkward_sampling(LatticeKind::Bcc)
            .with_model(Model::Chord)
            .unwrap(),
    ]
    .into_iter()
    .enumerate()
    {
        let y = data(&s, 3 + n as u64);
        let y32: Vec<f32> = y.iter().map(|&v| v as f32).collect();
        for subsets in [3, 7] {
            let settings = MlemSettings {
                iterations: 3,
                iterations_per_submit: 4,
                ..Default::default()
            };
            let gpu = engine(&device, &s, subsets)
                .reconstruct(&y32, &settings, |_, _| {})
                .unwrap();
            let cpu = reference::osem(&s, &y, 1.0, 3, subsets, &CorrectionPolicy::default());
            let (r, _) = relative_l2(&to_f64(&gpu.volume), &cpu.volume);
            eprintln!("case {n}, {subsets} subsets: GPU against CPU OSEM, relative L2 {r:.2e}");
            assert!(r <= 2e-5, "case {n}, {subsets} subsets: {r:.3e}");
            // One row per sub-iteration, marked.
            assert_eq!(gpu.records.len(), 3 * subsets as usize);
            for (g, rec) in gpu.records.iter().enumerate() {
                assert_eq!(
                    (rec.iteration, rec.subset, rec.subsets),
                    (g as u32 / subsets + 1, g as u32 % subsets + 1, subsets)
                );
            }
            // Only the last row has the log-likelihood over every ray, of
            // the final estimate: the submits before end without it.
            let last = gpu.records.last().unwrap().log_likelihood;
            let cpu_last = *cpu.log_likelihood.last().unwrap();
            assert!(
                (last - cpu_last).abs() <= 1e-4 * cpu_last.abs(),
                "{last} against {cpu_last}"
            );
            let logged = gpu.records.iter().filter(|r| !r.log_likelihood.is_nan());
            assert_eq!(logged.count(), 1);
            // Asked for each iteration's: every full iteration's last row
            // has its own, as the CPU's trace, and the estimate is the same
            // bit for bit.
            let each = MlemSettings {
                log_likelihood: LikelihoodSchedule::EachIteration,
                ..settings
            };
            let gpu_each = engine(&device, &s, subsets)
                .reconstruct(&y32, &each, |_, _| {})
                .unwrap();
            assert_eq!(gpu_each.volume, gpu.volume);
            for (g, rec) in gpu_each.records.iter().enumerate() {
                let ends = (g + 1) % subsets as usize == 0;
                assert_eq!(!rec.log_likelihood.is_nan(), ends, "row {g}");
                if ends {
                    let c = cpu.log_likelihood[(g + 1) / subsets as usize];
                    let d = (rec.log_likelihood - c).abs();
                    assert!(
                        d <= 1e-4 * c.abs(),
                        "row {g}: {} against {c}",
                        rec.log_likelihood
                    );
                }
            }
        }
    }
    assert_clean(&device);
}

/// After a sub-iteration, the projection of its subset's angles holds the
/// subset's counts: sum A_q l_new = sum y_q (matched pair, consistent data).
#[test]
fn each_update_conserves_its_subsets_counts() {
    let device = device();
    let s = awkward_sampling(LatticeKind::Cc);
    let y = data(&s, 9);
    let y32: Vec<f32> = y.iter().map(|&v| v as f32).collect();
    let view = s.geometry.pixels_per_view();
    let m = s.geometry.angles.len() as u32;
    for subsets in [2, 3, 5] {
        let mut e = engine(&device, &s, subsets);
        for iterations in [1, 2] {
            let settings = MlemSettings {
                iterations,
                ..Default::default()
            };
            let l = e.reconstruct(&y32, &settings, |_, _| {}).unwrap().volume;
            // The run ends with the last subset of the visiting order.
            let last = ordered_subsets(m, subsets).unwrap().pop().unwrap();
            let p = to_f64(&e.forward(&l).unwrap());
            let sum = |v: &[f64]| -> f64 {
                last.iter()
                    .map(|&k| v[k * view..(k + 1) * view].iter().sum::<f64>())
                    .sum()
            };
            let (model, counts) = (sum(&p), sum(&y));
            eprintln!("{subsets} subsets, {iterations} iterations: subset counts {counts:.6}, model {model:.6}");
            assert!(
                (model - counts).abs() <= 1e-5 * counts,
                "{model} against {counts}"
            );
        }
    }
    assert_clean(&device);
}

/// Eight subsets of one angle each on a small problem, many iterations:
/// the estimate stays finite and non-negative, and points one angle does
/// not see keep their values instead of dropping to 0.
#[test]
fn many_subsets_of_one_angle_stay_finite() {
    let device = device();
    let lattice = Lattice::centred(LatticeKind::Cc, [8, 8, 6], 0.25).unwrap();
    let geometry = ParallelBeam {
        // A narrow detector: each angle sees only a band of the lattice.
        nu: 5,
        ..ParallelBeam::unit_square(8, 6)
    };
    let s = Sampling::new(geometry, lattice, 0.125).unwrap();
    let y = data(&s, 4);
    let y32: Vec<f32> = y.iter().map(|&v| v as f32).collect();
    let settings = MlemSettings {
        iterations: 12,
        ..Default::default()
    };
    let result = engine(&device, &s, 8)
        .reconstruct(&y32, &settings, |_, _| {})
        .unwrap();
    assert!(result.volume.iter().all(|v| v.is_finite() && *v >= 0.0));
    let cpu = reference::osem(&s, &y, 1.0, 12, 8, &CorrectionPolicy::default());
    let (r, _) = relative_l2(&to_f64(&result.volume), &cpu.volume);
    assert!(r <= 1e-4, "{r:.3e}");
    // Seen by some angle but not by every one: such points exist, and
    // none of them was zeroed.
    let seen = reference::back(&s, &vec![1.0; y.len()]);
    let positive = result
        .volume
        .iter()
        .zip(&seen)
        .filter(|(v, s)| **s > 0.0 && **v > 0.0)
        .count();
    assert_eq!(positive, seen.iter().filter(|s| **s > 0.0).count());
    assert!(result
        .records
        .iter()
        .any(|r| r.counts.unseen_lattice_points > 0));
    assert_clean(&device);
}

/// Each subset's sensitivity stored once or gathered again before every
/// update: the same operations on the same data, so the same bits.
#[test]
fn stored_and_recomputed_subset_sensitivities_agree_bit_for_bit() {
    let device = device();
    let s = awkward_sampling(LatticeKind::Bcc);
    let y: Vec<f32> = data(&s, 5).iter().map(|&v| v as f32).collect();
    let settings = MlemSettings {
        iterations: 2,
        ..Default::default()
    };
    let run = |store: bool| {
        let options = EngineOptions {
            subsets: 3,
            store_subset_sensitivities: store,
            ..Default::default()
        };
        let mut e = Engine::with_options(&device, s.clone(), options).unwrap();
        let expected = if store {
            SubsetSensitivity::Stored
        } else {
            SubsetSensitivity::Recomputed
        };
        assert_eq!(e.dispatches().subset_sensitivity, expected);
        e.reconstruct(&y, &settings, |_, _| {}).unwrap().volume
    };
    assert_eq!(run(true), run(false));
    assert_clean(&device);
}
