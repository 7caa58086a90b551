//! The collimator-detector response of parallel-hole SPECT in the pair
//! (DESIGN section 12): the device's pair against the f64 twin (the
//! reference projector per depth plane, blurred by the same discrete
//! Gaussians in f64) on CC and BCC, both models; the adjoint identity with
//! the response alone and with attenuation and the PSF; a point source's
//! projected width at several depths is 2.355 sigma(d); MLEM and OSEM
//! (stored and recomputed sensitivities) against the f64 twin; the skips
//! on and off; what it refuses.

use crate::common::*;
use crate::rng::Rng;
use vkem::engine::{Engine, EngineOptions, MlemSettings};
use vkem::mlem::CorrectionPolicy;
use vkem::model::chord::Model;
use vkem::model::collimator::{Collimator, CollimatorOrbit, DetectorResponse};
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::phantom::Ellipsoid;
use vkem::model::psf::Psf;
use vkem::reference::{self, DataTerms};

/// A response that grows quickly with depth (several planes on the
/// awkward lattices), the face 0.3 beyond the support.
fn orbit(sampling: &Sampling) -> CollimatorOrbit {
    let rho = vkem::model::collimator::support_radius(&sampling.lattice);
    CollimatorOrbit {
        collimator: Collimator::new(0.08, 0.12).unwrap(),
        radius: rho + 0.3,
    }
}

fn collimated(sampling: &Sampling, options: EngineOptions) -> EngineOptions {
    EngineOptions {
        collimator: Some(orbit(sampling)),
        ..options
    }
}

fn response(sampling: &Sampling) -> DetectorResponse {
    let o = orbit(sampling);
    DetectorResponse::new(sampling, o.collimator, &[o.radius]).unwrap()
}

#[test]
fn the_collimated_pair_equals_its_f64_twin_and_is_the_exact_transpose() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let base = awkward_sampling(kind);
        for sampling in [base.clone(), base.with_model(Model::Chord).unwrap()] {
            let r = response(&sampling);
            assert!(r.planes > 2, "{kind:?}: {} planes", r.planes);
            let mut engine = Engine::with_options(
                &device,
                sampling.clone(),
                collimated(&sampling, Default::default()),
            )
            .unwrap();
            let a = adjoint_check(&mut engine, 5);
            assert!(a.mismatch <= 1e-5, "{kind:?}: adjoint {:.2e}", a.mismatch);
            let all: Vec<usize> = (0..sampling.geometry.angles.len()).collect();
            let cpu = reference::forward_angles_collimated(&sampling, &a.x, &all, None, &r);
            let (rel, _) = relative_l2(&a.ax, &cpu);
            assert!(
                rel <= 2e-5,
                "{kind:?} {:?}: forward vs f64 {rel:.2e}",
                sampling.model
            );
            let cpu = reference::back_angles_collimated(&sampling, &a.y, &all, None, &r);
            let (rel, _) = relative_l2(&a.aty, &cpu);
            assert!(
                rel <= 2e-5,
                "{kind:?} {:?}: back vs f64 {rel:.2e}",
                sampling.model
            );
            // It blurs: far from the plain projection.
            let plain = reference::forward_angles(&sampling, &a.x, &all);
            let (rel, _) = relative_l2(&a.ax, &plain);
            assert!(
                rel > 0.02,
                "{kind:?}: the response changed the projection by {rel:.2e}"
            );
            // With attenuation and the PSF too, and a response that does
            // not grow (one plane).
            for (slope, every) in [(0.12, true), (0.0, false)] {
                let o = CollimatorOrbit {
                    collimator: Collimator::new(0.08, slope).unwrap(),
                    ..orbit(&sampling)
                };
                let options = EngineOptions {
                    collimator: Some(o),
                    attenuation: every,
                    psf: every.then(|| Psf::new(1.5 * sampling.lattice.spacing).unwrap()),
                    ..Default::default()
                };
                let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
                if every {
                    let mu = Rng::new(8).values(sampling.lattice.len(), 0.5, 2.0);
                    engine.set_attenuation(&mu).unwrap();
                }
                let a = adjoint_check(&mut engine, 6);
                assert!(
                    a.mismatch <= 1e-5,
                    "{kind:?} slope {slope}: adjoint {:.2e}",
                    a.mismatch
                );
            }
        }
    }
    assert_clean(&device);
}

/// Point sources at several depths: the variance of each one's projection
/// along u grows by sigma(d)^2 over the plain pair's (the width 2.355
/// sigma(d)), d the point's distance from the detector face, within 1.5%
/// of sigma; in two views, one with the face at another radius.
#[test]
fn a_point_sources_projected_width_is_2_355_sigma_of_its_depth() {
    let device = device();
    let collimator = Collimator::new(0.02, 0.06).unwrap();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let geometry = ParallelBeam {
            angles: deg(&[0.0, 90.0]),
            nu: 160,
            nv: 40,
            pixel_size: [0.01, 0.04],
            center_offset: [0.0, 0.0],
        };
        let h = kind.comparable_spacing(0.05, false);
        let lattice = Lattice::for_box(kind, 1.0, 0.6, h).unwrap();
        let sampling = Sampling::new(geometry, lattice.clone(), h / 4.0)
            .unwrap()
            .with_model(Model::Chord)
            .unwrap();
        let radii = [1.2, 1.6];
        let options = EngineOptions {
            collimator: Some(CollimatorOrbit {
                collimator,
                radius: radii[0],
            }),
            ..Default::default()
        };
        let mut blurred = Engine::with_orbit(&device, sampling.clone(), options, &radii).unwrap();
        let mut plain = Engine::new(&device, sampling.clone()).unwrap();
        let g = &sampling.geometry;
        // Points on the y axis (seen at 0 degrees at depths R - y) and
        // the x axis (at 90 degrees, e_d = -x: depths R + x).
        for (view, axis, sign) in [(0usize, 1usize, 1.0), (1, 0, -1.0)] {
            for target in [-0.3, 0.0, 0.3] {
                let p = (0..lattice.len())
                    .min_by(|&a, &b| {
                        let d = |p: usize| {
                            let x = lattice.position(lattice.texel(p));
                            let mut want = [0.0; 3];
                            want[axis] = target;
                            (0..3).map(|c| (x[c] - want[c]).powi(2)).sum::<f64>()
                        };
                        d(a).total_cmp(&d(b))
                    })
                    .unwrap();
                let x = lattice.position(lattice.texel(p));
                let depth = radii[view] - sign * x[axis];
                let mut volume = vec![0.0f32; lattice.len()];
                volume[p] = 1.0;
                let variance = |engine: &mut Engine| {
                    let proj = to_f64(&engine.forward(&volume).unwrap());
                    crate::profile::u_variance(&proj, g, view)
                };
                let (vb, tb) = variance(&mut blurred);
                let (vp, tp) = variance(&mut plain);
                let sigma = collimator.sigma(depth);
                let grown = (vb - vp).sqrt();
                assert!(
                    (grown - sigma).abs() <= 0.015 * sigma,
                    "{kind:?} view {view} depth {depth:.3}: width {:.4}, 2.355 sigma(d) {:.4}",
                    2.355 * grown,
                    2.355 * sigma
                );
                // The detector holds the whole spread: nothing is lost.
                assert!((tb - tp).abs() <= 1e-4 * tp, "{kind:?}: {tb} vs {tp}");
            }
        }
    }
    assert_clean(&device);
}

fn scan(kind: LatticeKind, model: Model) -> (Sampling, Vec<f32>) {
    ellipsoid_scan(
        kind,
        model,
        Ellipsoid {
            semi_axes: [0.5, 0.35, 0.3],
            centre: [0.1, -0.05, -0.2],
            phi_degrees: 25.0,
            density: 1.0,
        },
    )
}

#[test]
fn mlem_and_osem_with_the_response_equal_the_f64_twin() {
    let device = device();
    for (kind, model, subsets, store) in [
        (LatticeKind::Cc, Model::Chord, 1, true),
        (LatticeKind::Bcc, Model::Sampled, 1, true),
        (LatticeKind::Cc, Model::Sampled, 3, false),
        (LatticeKind::Bcc, Model::Chord, 2, true),
    ] {
        let (sampling, y) = scan(kind, model);
        let options = collimated(
            &sampling,
            EngineOptions {
                subsets,
                store_subset_sensitivities: store,
                ..Default::default()
            },
        );
        let gpu = mlem_run(&device, &sampling, options, &y, 3);
        let terms = DataTerms {
            response: Some(response(&sampling)),
            ..Default::default()
        };
        let policy = CorrectionPolicy::default();
        let cpu = reference::osem_with(&sampling, &to_f64(&y), &terms, 1.0, 3, subsets, &policy);
        let (rel, _) = relative_l2(&to_f64(&gpu.volume), &cpu.volume);
        assert!(
            rel <= 3e-5,
            "{kind:?} {model:?} {subsets} subsets (stored {store}): GPU vs f64 {rel:.2e}"
        );
    }
    assert_clean(&device);
}

/// OSEM with factors and a recomputed subset sensitivity equals the stored
/// one's: the sensitivity's gather of the factors runs before the
/// sub-iteration's own ratios and back-projection.
#[test]
fn a_recomputed_sensitivity_with_factors_equals_the_stored_one() {
    let device = device();
    let (sampling, y) = scan(LatticeKind::Cc, Model::Chord);
    let n: Vec<f32> = Rng::new(3).values(y.len(), 0.5, 1.5);
    let result = |store: bool, collimator: bool| {
        let options = EngineOptions {
            subsets: 3,
            ray_factors: true,
            store_subset_sensitivities: store,
            collimator: collimator.then(|| orbit(&sampling)),
            ..Default::default()
        };
        let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
        engine.set_ray_factors(&n).unwrap();
        let settings = MlemSettings {
            iterations: 2,
            ..Default::default()
        };
        engine.reconstruct(&y, &settings, |_, _| {}).unwrap().volume
    };
    for collimator in [false, true] {
        let (a, b) = (result(true, collimator), result(false, collimator));
        let (rel, _) = relative_l2(&to_f64(&a), &to_f64(&b));
        assert!(
            rel <= 1e-6,
            "collimator {collimator}: recomputed vs stored {rel:.2e}"
        );
    }
    assert_clean(&device);
}

/// The skips with the response: the zero-point skip and the occupancy clip
/// stay exact (the same estimate bit for bit with them off, from a start
/// with zeros); the zero-ray skip is off with it, so asking for it changes
/// nothing either.
#[test]
fn the_skips_stay_exact_with_the_response() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let (sampling, y) = scan(kind, Model::Chord);
        let lattice = &sampling.lattice;
        let start: Vec<f32> = (0..lattice.len())
            .map(|p| {
                let x = lattice.position(lattice.texel(p));
                if x[2] < 0.3 && x[0] > -0.6 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let settings = MlemSettings {
            iterations: 3,
            iterations_per_submit: 2,
            ..Default::default()
        };
        let go = |options: EngineOptions| {
            let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
            engine
                .reconstruct_from(&y, &start, &settings, |_, _| {})
                .unwrap()
                .volume
        };
        let on = go(collimated(&sampling, Default::default()));
        let off = go(collimated(
            &sampling,
            EngineOptions {
                skip_zero_points: false,
                skip_zero_rays: false,
                clip_rays_to_occupancy: false,
                ..Default::default()
            },
        ));
        let changed = on
            .iter()
            .zip(&off)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(changed, 0, "{kind:?}: a skip changed {changed} points");
    }
    assert_clean(&device);
}

#[test]
fn what_the_response_cannot_take_is_refused() {
    let device = device();
    let sampling = awkward_sampling(LatticeKind::Cc);
    let inside = EngineOptions {
        collimator: Some(CollimatorOrbit {
            radius: 0.2,
            ..orbit(&sampling)
        }),
        ..Default::default()
    };
    let e = Engine::with_options(&device, sampling.clone(), inside)
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("cuts the reconstruction's support"), "{e}");
    let voxel = collimated(
        &sampling,
        EngineOptions {
            back_projector: vkem::model::kernel::BackProjector::VoxelDriven,
            ..Default::default()
        },
    );
    let e = Engine::with_options(&device, sampling.clone(), voxel)
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("matched"), "{e}");
    let wrong = Engine::with_orbit(
        &device,
        sampling.clone(),
        collimated(&sampling, Default::default()),
        &[2.0, 2.0],
    )
    .err()
    .expect("refused")
    .to_string();
    assert!(wrong.contains("2 radii"), "{wrong}");
    assert!(Collimator::new(0.0, 0.0).is_err());
    assert_clean(&device);
}

/// `vkem simulate --collimator --radius` gives exact, depth-resolved,
/// blurred (and attenuated) data and records the orbit's radii;
/// `vkem project --like` of the point-sampled truth through the same
/// response (radii from the sidecar) agrees with them to the lattice's
/// staircase (as the attenuated case; 1.2% on average over the rays that
/// see the activity, asserted 4%; without the response in the model more
/// than twice that); `reconstruct --collimator` takes the sidecar's
/// radii and records the response; what it cannot take is refused.
#[test]
fn the_cli_simulates_projects_and_reconstructs_with_the_response() {
    let dir = scratch("collimator-cli");
    let activity = write_text(&dir, "activity.txt", HOT_BALL_IN_WATER);
    let mu = write_text(&dir, "mu.txt", "0.7 0.7 0.7 0 0 0 0 1.5\n");
    let scan = dir.join("scan");
    let out = vkem_command()
        .args(["simulate", "-o"])
        .arg(&scan)
        .arg("--phantom")
        .arg(&activity)
        .arg("--mu-phantom")
        .arg(&mu)
        .args(["--detector", "40,20", "--angles", "8"])
        .args(["--collimator", "0.03,0.05", "--radius", "1.6"])
        .args(["--shape", "20,40,40", "--rays-per-pixel", "3"])
        .arg("--truth")
        .arg(dir.join("truth"))
        .arg("--mu-truth")
        .arg(dir.join("mu"))
        .output()
        .unwrap();
    check_run("simulate", &out);
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("scan.json")).unwrap()).unwrap();
    assert_eq!(sidecar["radii"], serde_json::json!(vec![1.6; 8]));
    let (truth, mu_truth) = (dir.join("truth"), dir.join("mu"));
    let attenuated: [&std::ffi::OsStr; 4] = [
        "--attenuation".as_ref(),
        mu_truth.as_os_str(),
        "--rays-per-pixel".as_ref(),
        "3".as_ref(),
    ];
    let collimated = [
        &attenuated[..],
        &[
            "--collimator".as_ref(),
            "0.03,0.05".as_ref(),
            "--validate".as_ref(),
        ],
    ]
    .concat();
    let model = project_like(&dir, "projected", &truth, &scan, &collimated);
    let exact = projection_values(&scan);
    let (mean, n) = mean_relative_error_where_bright(&exact, &model, 0.3);
    eprintln!("exact collimated data against the sampled scene's projection: {mean:.4} over {n}");
    assert!(n > 100 && mean <= 0.04, "mean {mean} over {n} rays");
    // Without the response in the model the same comparison is far worse.
    let plain = project_like(&dir, "plain", &truth, &scan, &attenuated);
    let (worst, _) = mean_relative_error_where_bright(&exact, &plain, 0.3);
    assert!(worst > 2.0 * mean, "unblurred {worst} vs blurred {mean}");

    let (out_path, out) = reconstruct_three(
        &scan,
        &dir,
        "rec",
        &["--collimator".as_ref(), "0.03,0.05".as_ref()],
    );
    check_run("reconstruct --collimator", &out);
    let (_, side) = vkem::io::output_paths(&out_path);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(side).unwrap()).unwrap();
    let c = &json["vkem"]["data_model"]["collimator"];
    assert_eq!(c["slope"], serde_json::json!(0.05), "{json}");
    assert_eq!(c["radii"], serde_json::json!(vec![1.6; 8]), "{json}");

    for (args, says) in [
        (vec!["--collimator", "0.03"], "SIGMA0,SLOPE"),
        (vec!["--collimator", "0.03,0.05", "--radius", "0.5"], "cuts"),
        (vec!["--radius", "2"], "--collimator"),
        (vec!["--collimator=-1,0.05"], "non-negative"),
    ] {
        let extra: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_ref()).collect();
        let (_, out) = reconstruct_three(&scan, &dir, "refused", &extra);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
}
