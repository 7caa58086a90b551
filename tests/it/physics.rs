//! The data model ybar = n (A l) + b (DESIGN section 12): MLEM and OSEM
//! with per-ray factors (detector gaps among them) and a background
//! against the f64 CPU twin at every iteration, on CC and BCC; the
//! skips on and off; n -> c n gives l -> l / c; the count-matched start.

use crate::common::*;
use crate::rng::Rng;
use vkem::engine::{Engine, EngineOptions, MlemSettings};
use vkem::mlem::CorrectionPolicy;
use vkem::model::chord::Model;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::phantom::{Ellipsoid, Phantom};
use vkem::reference::{self, DataTerms};

/// A small scan of an ellipsoid: its sampling (chord model), factors in
/// [0.5, 1.5] with every 17th ray a gap (0), a background of a tenth of
/// the mean count, and data ybar with a few rays set to 0.
fn scan(kind: LatticeKind) -> (Sampling, Vec<f32>, Vec<f32>, Vec<f32>) {
    let geometry = ParallelBeam::unit_square(12, 12);
    let pitch = geometry.pixel_size[0];
    let lattice = Lattice::for_box(kind, 2.0, 2.0, kind.comparable_spacing(pitch, false)).unwrap();
    let sampling = Sampling::new(geometry, lattice, pitch / 2.0)
        .unwrap()
        .with_model(Model::Chord)
        .unwrap();
    let phantom = Phantom::single(Ellipsoid {
        semi_axes: [0.6, 0.45, 0.5],
        centre: [0.05, -0.04, 0.0],
        phi_degrees: 20.0,
        density: 1.0,
    });
    let p = phantom.project(&sampling.geometry);
    let mut rng = Rng::new(7);
    let factors: Vec<f32> = (0..p.len())
        .map(|i| {
            if i % 17 == 3 {
                0.0
            } else {
                0.5 + rng.uniform() as f32
            }
        })
        .collect();
    let mean = p.iter().sum::<f64>() / p.len() as f64;
    let background: Vec<f32> = (0..p.len())
        .map(|_| (0.1 * mean * (0.5 + rng.uniform())) as f32)
        .collect();
    let measured: Vec<f32> = p
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            if i % 23 == 5 {
                0.0
            } else {
                factors[i] * v as f32 + background[i]
            }
        })
        .collect();
    (sampling, factors, background, measured)
}

fn options(subsets: u32) -> EngineOptions {
    EngineOptions {
        subsets,
        ray_factors: true,
        background: true,
        ..Default::default()
    }
}

fn run(
    engine: &mut Engine,
    factors: &[f32],
    background: &[f32],
    y: &[f32],
    iterations: u32,
) -> vkem::engine::MlemResult {
    engine.set_ray_factors(factors).unwrap();
    engine.set_background(background).unwrap();
    let settings = MlemSettings {
        iterations,
        iterations_per_submit: 2,
        ..Default::default()
    };
    engine.reconstruct(y, &settings, |_, _| {}).unwrap()
}

fn against_the_reference(kind: LatticeKind, subsets: u32) {
    let (sampling, n, b, y) = scan(kind);
    let device = device();
    let mut engine = Engine::with_options(&device, sampling.clone(), options(subsets)).unwrap();
    let terms = DataTerms {
        factors: Some(to_f64(&n)),
        background: Some(to_f64(&b)),
        transmission: None,
        psf: None,
        response: None,
        prior: None,
        bsrem: None,
    };
    let policy = CorrectionPolicy::default();
    let ll_scale = to_f64(&y).iter().sum::<f64>();
    for iterations in [1, 3, 6] {
        let gpu = run(&mut engine, &n, &b, &y, iterations);
        let cpu = reference::osem_with(
            &sampling,
            &to_f64(&y),
            &terms,
            1.0,
            iterations,
            subsets,
            &policy,
        );
        let (rel, _) = relative_l2(&to_f64(&gpu.volume), &cpu.volume);
        assert!(
            rel <= 2e-5,
            "{kind:?}, {subsets} subsets, {iterations} iterations: GPU vs f64 {rel:.2e}"
        );
        let ll_gpu = gpu.records.last().unwrap().log_likelihood;
        let ll_cpu = *cpu.log_likelihood.last().unwrap();
        assert!(
            (ll_gpu - ll_cpu).abs() <= 1e-5 * ll_scale,
            "{kind:?}: log-likelihood GPU {ll_gpu} vs f64 {ll_cpu}"
        );
        // The gaps see nothing: their counts are left out, so the fit is
        // to the measured rays only.
        assert!(gpu.volume.iter().all(|v| v.is_finite() && *v >= 0.0));
    }
    drop(engine);
    assert_clean(&device);
}

#[test]
fn factors_and_background_mlem_equals_the_f64_twin_on_cc_and_bcc() {
    against_the_reference(LatticeKind::Cc, 1);
    against_the_reference(LatticeKind::Bcc, 1);
}

#[test]
fn factors_and_background_osem_equals_the_f64_twin() {
    against_the_reference(LatticeKind::Cc, 3);
    against_the_reference(LatticeKind::Bcc, 2);
}

/// Every skip off gives the same estimate: bit for bit for the zero-point,
/// zero-ray and occupancy skips, within f32 summation for the opposite
/// pairs (the gather's sums run in another order).
#[test]
fn the_skips_stay_exact_with_factors_and_background() {
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let (sampling, n, b, y) = scan(kind);
        let device = device();
        let reference = {
            let mut e = Engine::with_options(&device, sampling.clone(), options(1)).unwrap();
            run(&mut e, &n, &b, &y, 4)
        };
        let exact = EngineOptions {
            skip_zero_points: false,
            skip_zero_rays: false,
            clip_rays_to_occupancy: false,
            ..options(1)
        };
        let mut e = Engine::with_options(&device, sampling.clone(), exact).unwrap();
        let plain = run(&mut e, &n, &b, &y, 4);
        assert_eq!(
            plain.volume, reference.volume,
            "{kind:?}: skips change the estimate"
        );
        for (a, r) in plain.records.iter().zip(&reference.records) {
            let d = (a.log_likelihood - r.log_likelihood).abs();
            assert!(
                d <= 1e-6 * r.log_likelihood.abs(),
                "{kind:?}: log-likelihood {d}"
            );
        }
        let unpaired = EngineOptions {
            pair_opposite_angles: false,
            ..options(1)
        };
        let mut e = Engine::with_options(&device, sampling.clone(), unpaired).unwrap();
        let unpaired = run(&mut e, &n, &b, &y, 4);
        let (rel, _) = relative_l2(&to_f64(&unpaired.volume), &to_f64(&reference.volume));
        assert!(
            rel <= 1e-6,
            "{kind:?}: opposite pairs change the estimate by {rel:.2e}"
        );
        drop(e);
        assert_clean(&device);
    }
}

/// Scaling every factor by c scales the estimate by 1/c (the background
/// scaled with the data); the count-matched start matches the counts
/// above the background on the measured rays.
#[test]
fn scaled_factors_scale_the_estimate_inversely() {
    let (sampling, n, b, y) = scan(LatticeKind::Cc);
    let device = device();
    let mut engine = Engine::with_options(&device, sampling.clone(), options(1)).unwrap();
    let base = run(&mut engine, &n, &b, &y, 3);
    let n4: Vec<f32> = n.iter().map(|v| 4.0 * v).collect();
    engine.set_ray_factors(&n4).unwrap();
    engine.set_background(&b).unwrap();
    let settings = MlemSettings {
        iterations: 3,
        initial: 0.25,
        ..Default::default()
    };
    let scaled = engine.reconstruct(&y, &settings, |_, _| {}).unwrap();
    let times4: Vec<f64> = scaled.volume.iter().map(|&v| 4.0 * f64::from(v)).collect();
    let (rel, _) = relative_l2(&times4, &to_f64(&base.volume));
    assert!(rel <= 1e-5, "n -> 4 n: 4 l differs from l by {rel:.2e}");
    // sum over measured rays of (y - b) = c sum(n A 1).
    let start = engine.count_matched_start(&y).unwrap();
    let ones = vec![1.0; sampling.lattice.len()];
    let a1 = reference::forward(&sampling, &ones);
    let (mut counts, mut model) = (0.0, 0.0);
    for i in 0..y.len() {
        if n4[i] > 0.0 {
            counts += f64::from(y[i]) - f64::from(b[i]);
            model += f64::from(n4[i]) * a1[i];
        }
    }
    let want = counts / model;
    assert!(
        (f64::from(start) - want).abs() <= 1e-5 * want,
        "count-matched start {start} vs {want}"
    );
    // Bad terms are refused, naming what is wrong.
    let mut bad = b.clone();
    bad[4] = -1.0;
    let e = engine.set_background(&bad).unwrap_err().to_string();
    assert!(e.contains("background") && e.contains("index 4"), "{e}");
    let e = engine
        .set_ray_factors(&vec![0.0; n.len()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("every factor is 0"), "{e}");
    drop(engine);
    assert_clean(&device);
}

/// `vkem reconstruct --factors --background` as a user runs it: factors of
/// 2 everywhere halve the estimate; a background of zeros and factors of
/// ones are the plain run bit for bit; a term of another shape is refused
/// naming the file; the sidecar records the terms.
#[test]
fn the_cli_reads_factors_and_background_files() {
    let dir = scratch("physics-cli");
    let scan = simulated_scan(&dir, &["--detector", "10,10", "--angles", "6"]);
    let (geometry, y, _) =
        vkem::io::read_projections_with(&scan, vkem::io::NegativeData::Reject).unwrap();
    let term = |name: &str, value: f32| {
        let p = dir.join(name);
        vkem::io::write_projections(&p, &geometry, &vec![value; y.len()], name, None).unwrap();
        p
    };
    let (twos, ones, zeros) = (term("twos", 2.0), term("ones", 1.0), term("zeros", 0.0));
    let reconstruct =
        |name: &str, extra: &[&std::ffi::OsStr]| reconstruct_three(&scan, &dir, name, extra);
    let read = |o: &std::path::Path| vkem::io::read_volume(o).unwrap().1;
    let (plain, out) = reconstruct("plain", &[]);
    check_run("plain", &out);
    let (halved, out) = reconstruct("halved", &["--factors".as_ref(), twos.as_os_str()]);
    check_run("factors 2", &out);
    let doubled: Vec<f64> = read(&halved).iter().map(|&v| 2.0 * f64::from(v)).collect();
    let (rel, _) = relative_l2(&doubled, &to_f64(&read(&plain)));
    assert!(
        rel <= 1e-5,
        "factors 2: twice the estimate differs by {rel:.2e}"
    );
    let (same, out) = reconstruct(
        "same",
        &[
            "--factors".as_ref(),
            ones.as_os_str(),
            "--background".as_ref(),
            zeros.as_os_str(),
        ],
    );
    check_run("ones and zeros", &out);
    assert_eq!(read(&same), read(&plain));
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(halved.with_extension("json")).unwrap())
            .unwrap();
    let model = &sidecar["vkem"]["data_model"];
    assert!(
        model["factors"].as_str().unwrap().ends_with("twos"),
        "{model}"
    );
    assert_eq!(model["unmeasured_rays"], 0);
    // Another shape: refused, naming the file and both shapes.
    let small = ParallelBeam::unit_square(5, 10);
    let wrong = dir.join("wrong");
    vkem::io::write_projections(&wrong, &small, &vec![0.1; small.len()], "wrong", None).unwrap();
    let (_, out) = reconstruct("refused", &["--background".as_ref(), wrong.as_os_str()]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--background") && stderr.contains("wrong") && stderr.contains("5 angles"),
        "{stderr}"
    );
}
