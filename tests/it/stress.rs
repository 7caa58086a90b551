//! Stress cases of the reliability issue: data and problems at the edges of
//! what the engine accepts. Each case checks the invariants every
//! reconstruction must keep (finite, non-negative, the log-likelihood never
//! falls) and, where one exists, an independent truth: MLEM's count
//! conservation, the f64 CPU reference, a symmetry of the problem.

use crate::common::*;
use std::sync::Arc;
use vkem::engine::{Engine, EngineOptions, MlemResult, MlemSettings};
use vkem::mlem::CorrectionPolicy;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::phantom::Phantom;
use vkem::reference;
use vkem::vk::Device;

/// Shepp-Logan on a `n`-pixel unit-square detector with `m` angles, the
/// lattice of `kind` at the comparable spacing, step half a pitch.
fn problem(kind: LatticeKind, n: u32, m: u32) -> (Sampling, Vec<f64>) {
    let geometry = ParallelBeam::unit_square(m, n);
    let pitch = geometry.pixel_size[0];
    let lattice = Lattice::for_box(kind, 2.0, 2.0, kind.comparable_spacing(pitch, false)).unwrap();
    let sampling = Sampling::new(geometry, lattice, pitch / 2.0).unwrap();
    let y = Phantom::shepp_logan().project(&sampling.geometry);
    (sampling, y)
}

fn mlem(device: &Arc<Device>, s: &Sampling, y: &[f32], settings: &MlemSettings) -> MlemResult {
    let slots = settings.iterations_per_submit + 1;
    let mut e = Engine::with_slots(device, s.clone(), slots).unwrap();
    e.reconstruct(y, settings, |_, _| {}).unwrap()
}

fn settings(iterations: u32) -> MlemSettings {
    MlemSettings {
        iterations,
        iterations_per_submit: iterations.min(8),
        ..Default::default()
    }
}

/// Finite and non-negative everywhere; the log-likelihood finite and never
/// falling (to f32 summation noise, relative to the total counts).
fn assert_sound(what: &str, r: &MlemResult, y: &[f32]) {
    let bad = r
        .volume
        .iter()
        .filter(|v| !(v.is_finite() && **v >= 0.0))
        .count();
    assert_eq!(bad, 0, "{what}: {bad} values are negative or not finite");
    let total: f64 = y.iter().map(|&v| f64::from(v)).sum();
    let mut previous = r.initial_log_likelihood;
    assert!(
        previous.is_finite(),
        "{what}: start log-likelihood {previous}"
    );
    for rec in &r.records {
        let ll = rec.log_likelihood;
        assert!(ll.is_finite(), "{what}: iteration {}: {ll}", rec.iteration);
        assert!(
            ll >= previous - 1e-5 * total.max(1e-30),
            "{what}: log-likelihood fell at iteration {}: {previous} -> {ll}",
            rec.iteration
        );
        previous = ll;
    }
}

/// MLEM keeps the counts: after an update, sum_i (A l)_i = sum_i y_i over
/// the rays the model sees, when no ratio was capped.
fn assert_counts_kept(what: &str, device: &Arc<Device>, s: &Sampling, r: &MlemResult, y: &[f32]) {
    let mut e = Engine::new(device, s.clone()).unwrap();
    let p = e.forward(&r.volume).unwrap();
    let model: f64 = p.iter().map(|&v| f64::from(v)).sum();
    let counts: f64 = y.iter().map(|&v| f64::from(v)).sum();
    let last = r.records.last().unwrap().counts;
    assert_eq!(last.capped_ratios, 0, "{what}");
    assert_eq!(last.unexplained_rays, 0, "{what}");
    assert!(
        (model - counts).abs() <= 1e-4 * counts,
        "{what}: projected counts {model:.6e}, measured {counts:.6e}"
    );
}

/// Shepp-Logan shrunk to half its size about the origin.
fn half_size_shepp_logan() -> Phantom {
    let mut p = Phantom::shepp_logan();
    for e in &mut p.ellipsoids {
        e.semi_axes = e.semi_axes.map(|a| 0.5 * a);
        e.centre = e.centre.map(|c| 0.5 * c);
    }
    p
}

/// The error of a reconstruction that must be refused.
fn refusal(result: anyhow::Result<MlemResult>) -> String {
    match result {
        Ok(_) => panic!("accepted"),
        Err(e) => format!("{e:#}"),
    }
}

fn to_f32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

#[test]
fn counts_from_1e_minus_3_to_1e7_in_one_data_set() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let (s, exact) = problem(kind, 16, 8);
        // Each angle's projection scaled by 10^(-3 + 10 k / 7): ten decades.
        let per_angle = exact.len() / 8;
        let y: Vec<f64> = exact
            .iter()
            .enumerate()
            .map(|(i, &v)| v * 10f64.powf(-3.0 + 10.0 * (i / per_angle) as f64 / 7.0))
            .collect();
        let y32 = to_f32(&y);
        let r = mlem(&device, &s, &y32, &settings(8));
        assert_sound("ten decades", &r, &y32);
        assert_counts_kept("ten decades", &device, &s, &r, &y32);
        // The f64 CPU MLEM of the same f32 data.
        let cpu = reference::mlem(&s, &to_f64(&y32), 1.0, 8, &CorrectionPolicy::default());
        let (rel, _) = relative_l2(&to_f64(&r.volume), &cpu.volume);
        eprintln!(
            "{kind:?}: counts over ten decades, GPU vs f64 CPU MLEM after 8 iterations {rel:.2e}"
        );
        assert!(rel < 1e-4, "{kind:?}: {rel:.3e}");
    }
    assert_clean(&device);
}

#[test]
fn all_zero_projections_give_a_zero_volume_and_count_empty_rays() {
    let device = device();
    let (s, _) = problem(LatticeKind::Bcc, 12, 6);
    let y = vec![0.0f32; s.geometry.len()];
    let r = mlem(&device, &s, &y, &settings(4));
    assert_sound("all zero", &r, &y);
    assert!(r.volume.iter().all(|&v| v == 0.0));
    // Every ray measured 0: with the zero-ray skip (the default) none is
    // projected or corrected, so no rule fires.
    for rec in &r.records {
        assert_eq!(rec.skipped_rays, s.geometry.len() as u64);
        assert_eq!(rec.counts.empty_rays, 0);
    }
    for rec in &r.records[1..] {
        assert_eq!(rec.log_likelihood, 0.0);
    }
    // Without it, iterate 1 is zero, so from iteration 2 on every ray is
    // empty (y = 0 and p = 0: its correction set to 0).
    let options = EngineOptions {
        skip_zero_rays: false,
        ..Default::default()
    };
    let mut e = Engine::with_options(&device, s.clone(), options).unwrap();
    let r = e.reconstruct(&y, &settings(4), |_, _| {}).unwrap();
    assert!(r.volume.iter().all(|&v| v == 0.0));
    for rec in &r.records[1..] {
        assert_eq!(rec.counts.empty_rays, s.geometry.len() as u64);
        assert_eq!(rec.counts.unexplained_rays, 0);
        assert_eq!(rec.skipped_rays, 0);
        assert_eq!(rec.log_likelihood, 0.0);
    }
    drop(e);
    assert_clean(&device);
}

#[test]
fn a_single_nonzero_pixel_lights_only_its_ray() {
    let device = device();
    let (s, _) = problem(LatticeKind::Cc, 12, 6);
    let mut y = vec![0.0f32; s.geometry.len()];
    let pick = 3 * 12 * 12 + 5 * 12 + 7; // angle 3, row 5, pixel 7
    y[pick] = 50.0;
    let r = mlem(&device, &s, &y, &settings(6));
    assert_sound("single pixel", &r, &y);
    assert_counts_kept("single pixel", &device, &s, &r, &y);
    // Activity only where that ray's basis functions reach (f64 scatter).
    let mut indicator = vec![0.0; s.geometry.len()];
    indicator[pick] = 1.0;
    let reach = reference::back(&s, &indicator);
    let stray = r
        .volume
        .iter()
        .zip(&reach)
        .filter(|(&v, &a)| v > 0.0 && a == 0.0)
        .count();
    assert_eq!(stray, 0, "{stray} lit points the ray does not meet");
    assert!(r.volume.iter().any(|&v| v > 0.0));
    assert_clean(&device);
}

/// Values near the smallest normal f32 (1.2e-38) and near the largest: the
/// engine works in the data's own scale, so the iterates are the same as
/// for data of ordinary size, scaled.
#[test]
fn tiny_and_huge_data_reconstruct_like_ordinary_data() {
    let device = device();
    let (s, exact) = problem(LatticeKind::Cc, 12, 6);
    let y = to_f32(&exact);
    let truth = to_f32(&Phantom::shepp_logan().sample(&s.lattice));
    let with_figures = |scale: f32| {
        let options = EngineOptions {
            figures_of_merit: true,
            iterations_per_submit: 6,
            ..Default::default()
        };
        let mut e = Engine::with_options(&device, s.clone(), options).unwrap();
        let t: Vec<f32> = truth.iter().map(|&v| v * scale).collect();
        e.set_truth(&t, None).unwrap();
        e
    };
    let base = with_figures(1.0)
        .reconstruct(&y, &settings(6), |_, _| {})
        .unwrap();
    let base_rmse = base.records[5].figures.unwrap().rmse;
    for factor in [2f32.powi(-124), 2f32.powi(100)] {
        let scaled: Vec<f32> = y.iter().map(|&v| v * factor).collect();
        let mut e = with_figures(factor);
        // A start of 1 is too far from data of this scale; the error says so.
        let msg = refusal(e.reconstruct(&scaled, &settings(6), |_, _| {}));
        assert!(msg.contains("--initial matched"), "{msg}");
        let start = e.count_matched_start(&scaled).unwrap();
        let settings = MlemSettings {
            initial: start,
            ..settings(6)
        };
        let r = e.reconstruct(&scaled, &settings, |_, _| {}).unwrap();
        assert_sound("scaled", &r, &scaled);
        let back: Vec<f64> = r.volume.iter().map(|&v| f64::from(v / factor)).collect();
        let (rel, _) = relative_l2(&back, &to_f64(&base.volume));
        eprintln!("data scaled by {factor:e}: volume / scale vs the unscaled run {rel:.2e}");
        assert!(rel < 1e-5, "scale {factor:e}: {rel:.3e}");
        let last = r.records.last().unwrap();
        assert_eq!(last.counts.unexplained_rays, 0, "scale {factor:e}");
        // The figures of merit are the same, scaled (no f32 underflow in the
        // squared errors).
        let rmse = last.figures.unwrap().rmse / f64::from(factor);
        assert!(
            (rmse - base_rmse).abs() <= 1e-5 * base_rmse,
            "scale {factor:e}: RMSE {rmse:e} against {base_rmse:e}"
        );
    }
    assert_clean(&device);
}

/// Steps of a hundredth of a pitch and of three pitches: still an exact
/// transpose, still sound; with the large step some points are never
/// sampled, and they are counted as unseen exactly as the CPU counts them.
#[test]
fn very_small_and_very_large_steps() {
    let device = device();
    for (kind, fraction) in [
        (LatticeKind::Cc, 0.01),
        (LatticeKind::Bcc, 0.01),
        (LatticeKind::Cc, 3.0),
        (LatticeKind::Bcc, 3.0),
    ] {
        let (s0, _) = problem(kind, 12, 5);
        let pitch = s0.geometry.pixel_size[0];
        let s = Sampling::new(s0.geometry, s0.lattice, fraction * pitch).unwrap();
        let mut e = Engine::new(&device, s.clone()).unwrap();
        let rel = adjoint_check(&mut e, 3).mismatch;
        assert!(rel < 1e-5, "{kind:?} step {fraction}: adjoint {rel:.2e}");
        let y = to_f32(&Phantom::shepp_logan().project(&s.geometry));
        let r = mlem(&device, &s, &y, &settings(5));
        assert_sound("step", &r, &y);
        let cpu = reference::mlem(&s, &to_f64(&y), 1.0, 5, &CorrectionPolicy::default());
        let unseen = r.records[0].counts.unseen_lattice_points;
        assert_eq!(
            unseen, cpu.counts.unseen_lattice_points,
            "{kind:?} {fraction}"
        );
        eprintln!(
            "{kind:?} step {fraction} pitch: adjoint {rel:.2e}, unseen points {unseen} of {}",
            s.lattice.len()
        );
        if fraction > 1.0 {
            assert!(unseen > 0, "a step of 3 pitches leaves cells unsampled");
        }
    }
    assert_clean(&device);
}

/// A detector narrower than the lattice leaves points unseen; one wider
/// than it has rays that miss it, which are empty. Both are counted as the
/// CPU reference counts them, and the reconstructions agree with it.
#[test]
fn detectors_narrower_and_wider_than_the_volume() {
    let device = device();
    for (what, box_size) in [("narrower", 3.0), ("wider", 1.2)] {
        let geometry = ParallelBeam::unit_square(6, 12);
        let pitch = geometry.pixel_size[0];
        let lattice =
            Lattice::for_box(LatticeKind::Bcc, box_size, box_size, pitch * 2f64.cbrt()).unwrap();
        let s = Sampling::new(geometry, lattice, pitch / 2.0).unwrap();
        // A phantom inside both boxes.
        let y = to_f32(&half_size_shepp_logan().project(&s.geometry));
        let r = mlem(&device, &s, &y, &settings(5));
        assert_sound(what, &r, &y);
        let cpu = reference::mlem(&s, &to_f64(&y), 1.0, 5, &CorrectionPolicy::default());
        let (rel, _) = relative_l2(&to_f64(&r.volume), &cpu.volume);
        let c = r.records[0].counts;
        eprintln!(
            "detector {what} than the volume: unseen points {}, empty rays {}, GPU vs CPU {rel:.2e}",
            c.unseen_lattice_points, c.empty_rays
        );
        assert!(rel < 1e-4, "{what}: {rel:.3e}");
        assert_eq!(c.unseen_lattice_points, cpu.counts.unseen_lattice_points);
        match what {
            "narrower" => assert!(c.unseen_lattice_points > 0),
            // Rays that miss the lattice measure 0: skipped by default.
            _ => assert!(c.empty_rays + r.records[0].skipped_rays > 0),
        }
    }
    assert_clean(&device);
}

/// Every angle twice, with its data twice: the back-projection and the
/// sensitivity both double, so MLEM gives the same iterates.
#[test]
fn repeated_angles_give_the_same_reconstruction() {
    let device = device();
    let (s, exact) = problem(LatticeKind::Bcc, 12, 5);
    let y = to_f32(&exact);
    let once = mlem(&device, &s, &y, &settings(5));
    let mut geometry = s.geometry.clone();
    geometry.angles = s.geometry.angles.iter().flat_map(|&a| [a, a]).collect();
    let per_angle = (s.geometry.nu * s.geometry.nv) as usize;
    let y2: Vec<f32> = y
        .chunks_exact(per_angle)
        .flat_map(|c| c.iter().chain(c.iter()).copied())
        .collect();
    let s2 = Sampling::new(geometry, s.lattice.clone(), s.dt).unwrap();
    let twice = mlem(&device, &s2, &y2, &settings(5));
    assert_sound("repeated angles", &twice, &y2);
    let (rel, _) = relative_l2(&to_f64(&twice.volume), &to_f64(&once.volume));
    eprintln!("repeated angles: volume vs the single set {rel:.2e}");
    assert!(rel < 1e-6, "{rel:.3e}");
    assert_clean(&device);
}

/// f32 accumulation at size: the GPU forward projection of a 256^3 volume
/// against the f64 reference (512 samples per ray summed in f32).
#[test]
fn forward_projection_of_a_256_cube_agrees_with_f64() {
    let device = device();
    let mut geometry = ParallelBeam::unit_square(2, 256);
    geometry.angles = vec![0.3, 1.9];
    let pitch = geometry.pixel_size[0];
    let lattice = Lattice::for_box(LatticeKind::Cc, 2.0, 2.0, pitch).unwrap();
    assert_eq!(lattice.dims, [256, 256, 256]);
    let s = Sampling::new(geometry, lattice, pitch / 2.0).unwrap();
    let volume = Phantom::shepp_logan().sample(&s.lattice);
    let mut e = Engine::new(&device, s.clone()).unwrap();
    let gpu = to_f64(&e.forward(&to_f32(&volume)).unwrap());
    let cpu = reference::forward(&s, &to_f64(&to_f32(&volume)));
    let (rel, largest) = relative_l2(&gpu, &cpu);
    let max = cpu.iter().fold(0.0f64, |m, &v| m.max(v));
    eprintln!(
        "256^3 forward, f32 on the GPU vs f64: relative L2 {rel:.2e}, largest error {:.2e} of the largest value",
        largest / max
    );
    assert!(
        rel < 1e-5 && largest < 1e-4 * max,
        "{rel:.3e} {largest:.3e}"
    );
    assert_clean(&device);
}

/// A start volume: continuing from iterate 4 for 4 more iterations gives
/// iterate 8 bit for bit; the start's zeros stay zero; bad starts are
/// refused with the first offending texel and the count.
#[test]
fn start_volumes_continue_runs_and_bad_ones_are_refused() {
    let device = device();
    let (s, exact) = problem(LatticeKind::Bcc, 12, 6);
    let y = to_f32(&exact);
    let eight = mlem(&device, &s, &y, &settings(8));
    let four = mlem(&device, &s, &y, &settings(4));
    let mut e = Engine::with_slots(&device, s.clone(), 9).unwrap();
    let more = e
        .reconstruct_from(&y, &four.volume, &settings(4), |_, _| {})
        .unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&more.volume), bits(&eight.volume));
    assert_eq!(
        more.initial_log_likelihood.to_bits(),
        four.records[3].log_likelihood.to_bits()
    );
    // A support: zeros stay zero, the rest is sound.
    let mut start = vec![1.0f32; s.lattice.len()];
    for v in start.iter_mut().step_by(3) {
        *v = 0.0;
    }
    let r = e
        .reconstruct_from(&y, &start, &settings(3), |_, _| {})
        .unwrap();
    assert_sound("support", &r, &y);
    assert!(r.volume.iter().step_by(3).all(|&v| v == 0.0));
    let mut bad = vec![1.0f32; s.lattice.len()];
    bad[17] = -2.0;
    bad[40] = f32::NAN;
    let msg = refusal(e.reconstruct_from(&y, &bad, &settings(2), |_, _| {}));
    let texel = s.lattice.texel(17);
    assert!(
        msg.contains("2 negative or non-finite values")
            && msg.contains(&format!("-2 at texel {texel:?} (index 17)")),
        "{msg}"
    );
    let zero = vec![0.0f32; s.lattice.len()];
    let msg = refusal(e.reconstruct_from(&y, &zero, &settings(2), |_, _| {}));
    assert!(msg.contains("zero everywhere"), "{msg}");
    let msg = refusal(e.reconstruct_from(&y, &zero[1..], &settings(2), |_, _| {}));
    assert!(msg.contains("values but the lattice"), "{msg}");
    assert_clean(&device);
}
