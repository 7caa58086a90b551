//! The image-space PSF in the pair (DESIGN section 12), `A C` and `C A^T`:
//! the device's pair against the f64 twin (the brute-force sum of
//! src/model/psf.rs composed with the reference projector) on CC and BCC;
//! the adjoint identity with the PSF, alone and with every other term, on
//! both lattices, both models and every gather form; the blur keeps the
//! back-projection's sum; a point's projected variance grows by sigma^2;
//! MLEM and OSEM with the PSF against the f64 twin; the skips on and off.

use crate::common::*;
use crate::rng::Rng;
use vkem::engine::{Engine, EngineOptions, MlemSettings};
use vkem::mlem::CorrectionPolicy;
use vkem::model::chord::Model;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::kernel::Kernel;
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::phantom::Ellipsoid;
use vkem::model::psf::Psf;
use vkem::reference::{self, DataTerms};

/// A PSF of 1.8 spacings: its kernel (radius 4) reaches past the edges of
/// the awkward lattices, so the edge's diagonal is exercised too.
fn psf_for(sampling: &Sampling) -> Psf {
    Psf::new(1.8 * sampling.lattice.spacing).unwrap()
}

fn with_psf(sampling: &Sampling, options: EngineOptions) -> EngineOptions {
    EngineOptions {
        psf: Some(psf_for(sampling)),
        ..options
    }
}

#[test]
fn the_blurred_pair_equals_its_f64_twin_and_keeps_the_sum() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let sampling = awkward_sampling(kind);
        let psf = psf_for(&sampling);
        let mut engine = Engine::with_options(
            &device,
            sampling.clone(),
            with_psf(&sampling, Default::default()),
        )
        .unwrap();
        let a = adjoint_check(&mut engine, 3);
        let all: Vec<usize> = (0..sampling.geometry.angles.len()).collect();
        let blurred = psf.apply(&sampling.lattice, &a.x).unwrap();
        let cpu = reference::forward_angles(&sampling, &blurred, &all);
        let (rel, _) = relative_l2(&a.ax, &cpu);
        assert!(rel <= 2e-5, "{kind:?}: forward vs f64 {rel:.2e}");
        let plain_back = reference::back_angles(&sampling, &a.y, &all);
        let cpu = psf.apply(&sampling.lattice, &plain_back).unwrap();
        let (rel, _) = relative_l2(&a.aty, &cpu);
        assert!(rel <= 2e-5, "{kind:?}: back vs f64 {rel:.2e}");
        // C keeps every sum: the blurred gather's total is the plain one's.
        let (blurred_sum, plain_sum) = (a.aty.iter().sum::<f64>(), plain_back.iter().sum::<f64>());
        assert!(
            (blurred_sum - plain_sum).abs() <= 1e-5 * plain_sum,
            "{kind:?}: sum {blurred_sum} vs {plain_sum}"
        );
        // And it blurs: far from the plain gather.
        let (rel, _) = relative_l2(&a.aty, &plain_back);
        assert!(
            rel > 0.01,
            "{kind:?}: the PSF changed the gather by {rel:.2e} only"
        );
    }
    assert_clean(&device);
}

#[test]
fn the_blurred_pair_is_the_exact_transpose() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let base = awkward_sampling(kind);
        let smooth = *Kernel::available(kind)
            .iter()
            .rev()
            .find(|k| !k.prefiltered())
            .unwrap();
        let problems = [
            base.clone(),
            base.clone().with_model(Model::Chord).unwrap(),
            Sampling::with_kernel(base.geometry.clone(), base.lattice.clone(), base.dt, smooth)
                .unwrap(),
        ];
        for (n, sampling) in problems.into_iter().enumerate() {
            for (columns, attenuation) in [(true, false), (false, false), (true, true)] {
                let options = with_psf(
                    &sampling,
                    EngineOptions {
                        column_gather: columns,
                        column_forward: columns,
                        attenuation,
                        ..Default::default()
                    },
                );
                let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
                if attenuation {
                    let mu: Vec<f32> = Rng::new(9).values(sampling.lattice.len(), 0.5, 2.0);
                    engine.set_attenuation(&mu).unwrap();
                }
                let a = adjoint_check(&mut engine, 21 + n as u64);
                assert!(a.lhs > 0.0);
                assert!(
                    a.mismatch <= 1e-5,
                    "{kind:?} problem {n} columns {columns} attenuation {attenuation}: \
                     adjoint mismatch {:.2e}",
                    a.mismatch
                );
            }
        }
    }
    assert_clean(&device);
}

/// A point source's projection: its variance along the detector's u axis
/// grows by sigma^2 with the PSF, in every view (variances add under a
/// convolution; the lattice's sampled Gaussian has sigma^2 to 0.1%). The
/// chord model and fine pixels keep the plain cell's footprint exact.
#[test]
fn a_point_sources_projected_variance_grows_by_sigma_squared() {
    let device = device();
    let (fwhm, pitch) = (0.15, 0.01);
    let sigma = fwhm / vkem::model::psf::FWHM_PER_SIGMA;
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let geometry = ParallelBeam {
            angles: deg(&[0.0, 30.0, 45.0, 110.0]),
            nu: 120,
            nv: 24,
            pixel_size: [pitch, 0.04],
            center_offset: [0.0, 0.0],
        };
        let h = kind.comparable_spacing(0.05, false);
        // Room for the kernel (radius 6 spacings) on every side.
        let lattice = Lattice::for_box(kind, 0.9, 0.9, h).unwrap();
        let sampling = Sampling::new(geometry, lattice.clone(), h / 4.0)
            .unwrap()
            .with_model(Model::Chord)
            .unwrap();
        let distance = |p: usize| {
            let x = lattice.position(lattice.texel(p));
            x[0] * x[0] + x[1] * x[1] + x[2] * x[2]
        };
        let centre = (0..lattice.len())
            .min_by(|&a, &b| distance(a).total_cmp(&distance(b)))
            .unwrap();
        let mut x = vec![0.0f32; lattice.len()];
        x[centre] = 1.0;
        let g = &sampling.geometry;
        let variances = |options: EngineOptions| -> Vec<f64> {
            let mut e = Engine::with_options(&device, sampling.clone(), options).unwrap();
            let p = to_f64(&e.forward(&x).unwrap());
            (0..g.angles.len())
                .map(|k| crate::profile::u_variance(&p, g, k).0)
                .collect()
        };
        let plain = variances(EngineOptions::default());
        let blurred = variances(EngineOptions {
            psf: Some(Psf::new(fwhm).unwrap()),
            ..Default::default()
        });
        for (k, (b, p)) in blurred.iter().zip(&plain).enumerate() {
            let grown = (b - p).sqrt();
            assert!(
                (grown - sigma).abs() <= 0.01 * sigma,
                "{kind:?} view {k}: the variance grew by {grown}^2, not {sigma}^2"
            );
        }
    }
    assert_clean(&device);
}

/// A scan of a small flat ellipsoid low in the box.
fn scan(kind: LatticeKind, model: Model) -> (Sampling, Vec<f32>) {
    ellipsoid_scan(
        kind,
        model,
        Ellipsoid {
            semi_axes: [0.35, 0.25, 0.15],
            centre: [0.1, -0.05, -0.3],
            phi_degrees: 25.0,
            density: 1.0,
        },
    )
}

#[test]
fn mlem_and_osem_with_the_psf_equal_the_f64_twin() {
    let device = device();
    for (kind, model, subsets) in [
        (LatticeKind::Cc, Model::Chord, 1),
        (LatticeKind::Bcc, Model::Sampled, 1),
        (LatticeKind::Cc, Model::Sampled, 3),
        (LatticeKind::Bcc, Model::Chord, 2),
    ] {
        let (sampling, y) = scan(kind, model);
        let options = with_psf(
            &sampling,
            EngineOptions {
                subsets,
                ..Default::default()
            },
        );
        let gpu = mlem_run(&device, &sampling, options, &y, 4);
        let terms = DataTerms {
            psf: Some(psf_for(&sampling)),
            ..Default::default()
        };
        let policy = CorrectionPolicy::default();
        let cpu = reference::osem_with(&sampling, &to_f64(&y), &terms, 1.0, 4, subsets, &policy);
        let (rel, _) = relative_l2(&to_f64(&gpu.volume), &cpu.volume);
        assert!(
            rel <= 3e-5,
            "{kind:?} {model:?} {subsets} subsets: GPU vs f64 {rel:.2e}"
        );
        let scale = y.iter().map(|&v| f64::from(v)).sum::<f64>();
        let (ll_gpu, ll_cpu) = (
            gpu.records.last().unwrap().log_likelihood,
            *cpu.log_likelihood.last().unwrap(),
        );
        assert!(
            (ll_gpu - ll_cpu).abs() <= 1e-5 * scale,
            "{kind:?}: log-likelihood GPU {ll_gpu} vs f64 {ll_cpu}"
        );
    }
    assert_clean(&device);
}

/// The skips with the PSF: the zero-point skip and the occupancy clip are
/// off with it, because C spreads every point into its neighbours: a start
/// whose zeros (a support: the slices below z = -0.3 and a block beside
/// them) sit where the data are not 0 gives the same estimate bit for bit
/// with every skip asked for or none (with either skip on, the zeros'
/// gathers and the blurred volume's slices there would be cut). The
/// zero-ray skip stays exact. The opposite pairs stay (C is applied before
/// the projection, whose mirror holds): the same matrix summed in another
/// order.
#[test]
fn the_skips_stay_exact_with_the_psf() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let (sampling, y) = scan(kind, Model::Chord);
        let lattice = &sampling.lattice;
        let start: Vec<f32> = (0..lattice.len())
            .map(|p| {
                let x = lattice.position(lattice.texel(p));
                let support = x[2] >= -0.3 && !(x[0] > 0.2 && x[2] < 0.0);
                if support {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let settings = MlemSettings {
            iterations: 4,
            iterations_per_submit: 2,
            ..Default::default()
        };
        let run = |options: EngineOptions| {
            let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
            engine
                .reconstruct_from(&y, &start, &settings, |_, _| {})
                .unwrap()
        };
        let on = with_psf(&sampling, Default::default());
        let reference = run(on);
        let off = run(EngineOptions {
            skip_zero_points: false,
            skip_zero_rays: false,
            clip_rays_to_occupancy: false,
            ..on
        });
        let changed = off
            .volume
            .iter()
            .zip(&reference.volume)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(
            changed, 0,
            "{kind:?}: a skip changed {changed} points of the estimate"
        );
        let unpaired = run(EngineOptions {
            pair_opposite_angles: false,
            ..on
        });
        let (rel, _) = relative_l2(&to_f64(&unpaired.volume), &to_f64(&reference.volume));
        assert!(
            rel <= 1e-5,
            "{kind:?}: opposite pairs changed the estimate by {rel:.2e}"
        );
    }
    assert_clean(&device);
}

#[test]
fn a_psf_with_a_prefiltered_kernel_or_beyond_the_kernel_limit_is_refused() {
    let device = device();
    let base = awkward_sampling(LatticeKind::Cc);
    let prefiltered = Sampling::with_kernel(
        base.geometry.clone(),
        base.lattice.clone(),
        base.dt,
        Kernel::CubicPrefiltered,
    )
    .unwrap();
    let e = Engine::with_options(
        &device,
        prefiltered.clone(),
        with_psf(&prefiltered, Default::default()),
    )
    .err()
    .expect("refused")
    .to_string();
    assert!(e.contains("prefilter"), "{e}");
    let wide = EngineOptions {
        psf: Some(Psf::new(20.0 * base.lattice.spacing).unwrap()),
        ..Default::default()
    };
    let e = Engine::with_options(&device, base, wide)
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("limit of 16"), "{e}");
    assert_clean(&device);
}

/// `vkem project --psf` gives the device's blurred projection, which is
/// the f64 twin's `A C l`; `vkem reconstruct --psf` records the width in
/// its sidecar and reconstructs otherwise than without it; a width of 0
/// (with a collimator of 0,0) is the plain pair bit for bit; a negative
/// width, one beyond the kernel's limit, and a PSF with a prefiltered
/// kernel are refused naming --psf.
#[test]
fn the_cli_projects_and_reconstructs_with_a_psf() {
    let dir = scratch("psf-cli");
    let scan = simulated_scan(&dir, &["--detector", "12,8", "--angles", "5"]);
    let (geometry, y, _) =
        vkem::io::read_projections_with(&scan, vkem::io::NegativeData::Reject).unwrap();
    let lattice = Lattice::for_box(LatticeKind::Bcc, 2.0, 1.2, 0.21).unwrap();
    let sampling = Sampling::new(
        geometry.clone(),
        lattice.clone(),
        geometry.pixel_size[0] / 2.0,
    )
    .unwrap()
    .with_model(Model::Chord)
    .unwrap();
    let volume: Vec<f32> = Rng::new(31).values(lattice.len(), 0.0, 2.0);
    let vol = dir.join("volume");
    vkem::io::write_volume(&vol, &lattice, &volume, "volume", None).unwrap();
    let fwhm = 0.4;
    let projected = dir.join("projected");
    let out = vkem_command()
        .arg("project")
        .arg(&vol)
        .arg("-o")
        .arg(&projected)
        .arg("--like")
        .arg(&scan)
        .args(["--psf", &fwhm.to_string(), "--validate"])
        .output()
        .unwrap();
    check_run("project", &out);
    let (_, got, _) =
        vkem::io::read_projections_with(&projected, vkem::io::NegativeData::Reject).unwrap();
    let psf = Psf::new(fwhm).unwrap();
    let blurred = psf.apply(&lattice, &to_f64(&volume)).unwrap();
    let all: Vec<usize> = (0..geometry.angles.len()).collect();
    let want = reference::forward_angles(&sampling, &blurred, &all);
    let (rel, _) = relative_l2(&to_f64(&got), &want);
    assert!(rel <= 2e-5, "project --psf vs f64 {rel:.2e}");

    // reconstruct --psf on the scan's own lattice (as the sidecar says).
    let (out_path, out) = reconstruct_three(
        &scan,
        &dir,
        "blurred",
        &["--psf".as_ref(), fwhm.to_string().as_ref()],
    );
    check_run("reconstruct --psf", &out);
    let (_, sidecar) = vkem::io::output_paths(&out_path);
    let text = std::fs::read_to_string(&sidecar).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        json["vkem"]["data_model"]["psf_fwhm"],
        serde_json::json!(fwhm),
        "{text}"
    );
    let (_, plain) = reconstruct_three(&scan, &dir, "plain", &[]);
    check_run("reconstruct", &plain);
    let (_, a) = vkem::io::read_volume(&out_path).unwrap();
    let (_, b) = vkem::io::read_volume(&dir.join("plain")).unwrap();
    let (rel, _) = relative_l2(&to_f64(&a), &to_f64(&b));
    assert!(
        rel > 1e-3,
        "--psf changed the reconstruction by {rel:.2e} only"
    );
    drop(y);

    // A width of 0 and a collimator of 0,0 blur nothing: the plain pair,
    // bit for bit.
    let (zero_path, zero) = reconstruct_three(
        &scan,
        &dir,
        "zero",
        &["--psf", "0", "--collimator", "0,0"].map(std::ffi::OsStr::new),
    );
    check_run("reconstruct --psf 0 --collimator 0,0", &zero);
    let (_, z) = vkem::io::read_volume(&zero_path).unwrap();
    assert_eq!(z, b, "--psf 0 --collimator 0,0 changed the reconstruction");
    for (args, says) in [
        (vec!["--psf=-1"], "positive"),
        (vec!["--psf", "50"], "limit of 16"),
        (
            vec!["--psf", "0.3", "--forward", "cubic-prefiltered"],
            "prefilter",
        ),
    ] {
        let extra: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_ref()).collect();
        let (_, out) = reconstruct_three(&scan, &dir, "refused", &extra);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("PSF") && stderr.contains(says),
            "{args:?}: {stderr}"
        );
    }
}
