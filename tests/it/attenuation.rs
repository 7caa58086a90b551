//! Attenuation inside the matched pair (DESIGN section 12): the device's
//! transmission table against its f64 twin and against exp(-mu l); the
//! pair's adjoint identity with attenuation on both lattices, both models
//! and every gather form; the uniform cylinder's analytic attenuated
//! projection; mu = 0 bit for bit the plain pair; MLEM and OSEM with
//! every term of the data model against the f64 twin; the skips on and
//! off; attenuation-corrected MLEM of a uniform cylinder flat where the
//! uncorrected one cups.

use crate::common::*;
use crate::rng::Rng;
use vkem::engine::{Engine, EngineOptions, MlemSettings};
use vkem::mlem::CorrectionPolicy;
use vkem::model::attenuation::transmission_table;
use vkem::model::chord::Model;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::reference::{self, DataTerms};

fn attenuated(options: EngineOptions) -> EngineOptions {
    EngineOptions {
        attenuation: true,
        ..options
    }
}

/// An engine of the attenuated pair with the map `mu` set.
fn attenuated_engine(
    device: &std::sync::Arc<vkem::vk::Device>,
    sampling: Sampling,
    mu: &[f32],
) -> Engine {
    let mut engine =
        Engine::with_options(device, sampling, attenuated(Default::default())).unwrap();
    engine.set_attenuation(mu).unwrap();
    engine
}

/// A map with structure: a disc of `mu` in a lower background, per point.
fn mu_map(sampling: &Sampling, mu: f32, seed: u64) -> Vec<f32> {
    let lattice = &sampling.lattice;
    let mut rng = Rng::new(seed);
    (0..lattice.len())
        .map(|p| {
            let x = lattice.position(lattice.texel(p));
            let inside = x[0] * x[0] + (x[1] - 0.1) * (x[1] - 0.1) < 0.5;
            let base = if inside { mu } else { 0.2 * mu };
            base * (0.8 + 0.4 * rng.uniform() as f32)
        })
        .collect()
}

#[test]
fn the_transmission_table_equals_its_f64_twin() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let sampling = awkward_sampling(kind);
        let mu = mu_map(&sampling, 1.5, 3);
        let options = attenuated(EngineOptions {
            subsets: 3,
            ..Default::default()
        });
        let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
        engine.set_attenuation(&mu).unwrap();
        let gpu = to_f64(&engine.transmission().unwrap());
        let cpu = transmission_table(&sampling, &mu);
        let worst = gpu
            .iter()
            .zip(&cpu)
            .map(|(g, c)| (g - c).abs() / c)
            .fold(0.0, f64::max);
        assert!(
            worst <= 1e-5,
            "{kind:?}: transmission GPU vs f64 {worst:.2e}"
        );
        // Attenuation takes something in every view but not everything.
        assert!(cpu.iter().all(|&t| t > 0.0 && t <= 1.0));
        assert!(cpu.iter().any(|&t| t < 0.5));
        drop(engine);
    }
    assert_clean(&device);
}

/// A uniform map: a point's transmission is exp(-mu l), l the length of
/// its half-line towards the detector inside the lattice's cells (found by
/// brute force), up to the march's step; the forward projection of a single point is its plain projection
/// times that, ray by ray.
#[test]
fn a_point_source_is_seen_through_exp_minus_mu_l() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let lattice = Lattice::for_box(kind, 2.0, 1.0, 0.1).unwrap();
        let geometry = ParallelBeam {
            angles: deg(&[0.0, 30.0, 90.0, 200.0, 333.0]),
            nu: 24,
            nv: 12,
            pixel_size: [0.1, 0.1],
            center_offset: [0.0, 0.0],
        };
        let sampling = Sampling::new(geometry, lattice.clone(), 0.05).unwrap();
        let mu = 1.5f32;
        let mut engine = attenuated_engine(&device, sampling.clone(), &vec![mu; lattice.len()]);
        let table = engine.transmission().unwrap();
        let points = lattice.len();
        let inv = (1.0 / lattice.spacing) as f32;
        let stored = |x: [f64; 3]| {
            let q = [0, 1, 2].map(|c| ((x[c] - lattice.origin[c]) as f32) * inv);
            lattice.nearest_texel(q).is_some()
        };
        for (k, &theta) in sampling.geometry.angles.iter().enumerate() {
            let d = [-theta.sin(), theta.cos()];
            for p in (0..points).step_by(37) {
                let x = lattice.position(lattice.texel(p));
                // l by brute force: the length of the half-line inside the
                // stored points' Voronoi cells, in steps of dt / 50.
                let fine = 0.05 / 50.0;
                let inside = (0..4000)
                    .filter(|&m| {
                        let s = (f64::from(m) + 0.5) * fine;
                        stored([x[0] + s * d[0], x[1] + s * d[1], x[2]])
                    })
                    .count();
                let want = (-f64::from(mu) * inside as f64 * fine).exp();
                let got = f64::from(table[k * points + p]);
                // The march's midpoints decide each boundary crossing to
                // within half a step; BCC's ragged faces (truncated
                // octahedra) can be crossed a few times on the way out.
                let steps = if kind == LatticeKind::Cc { 1.0 } else { 2.0 };
                let slack = f64::from(mu) * 0.05 * steps + 1e-5;
                assert!(
                    (got.ln() - want.ln()).abs() <= slack,
                    "{kind:?} angle {k} point {p}: T = {got}, exp(-mu l) = {want}"
                );
            }
        }
        // One point source: its attenuated rays are its plain rays times T.
        let centre = lattice.len() / 2 + 3;
        let mut source = vec![0.0f32; points];
        source[centre] = 1.0;
        let seen = engine.forward(&source).unwrap();
        let plain = {
            let mut e = Engine::new(&device, sampling.clone()).unwrap();
            e.forward(&source).unwrap()
        };
        let view = sampling.geometry.pixels_per_view();
        for k in 0..sampling.geometry.angles.len() {
            let t = table[k * points + centre];
            for i in k * view..(k + 1) * view {
                let want = plain[i] * t;
                assert!(
                    (seen[i] - want).abs() <= 1e-6 * plain[i].max(1e-3),
                    "{kind:?}: ray {i}: {} vs {want}",
                    seen[i]
                );
            }
        }
        drop(engine);
    }
    assert_clean(&device);
}

/// <A_mu x, y> = <x, A_mu^T y> on both lattices, both models, with the
/// column and per-point forms of both passes and a prefiltered kernel.
#[test]
fn the_attenuated_pair_is_the_exact_transpose() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let base = awkward_sampling(kind);
        let mut problems = vec![base.clone(), base.clone().with_model(Model::Chord).unwrap()];
        let kernels = vkem::model::kernel::Kernel::available(kind);
        let smooth = *kernels.last().unwrap();
        problems.push(
            Sampling::with_kernel(base.geometry.clone(), base.lattice.clone(), base.dt, smooth)
                .unwrap(),
        );
        for (n, sampling) in problems.into_iter().enumerate() {
            let mu = mu_map(&sampling, 2.0, 5 + n as u64);
            for columns in [true, false] {
                let options = attenuated(EngineOptions {
                    column_gather: columns,
                    column_forward: columns,
                    ..Default::default()
                });
                let mut engine = Engine::with_options(&device, sampling.clone(), options).unwrap();
                engine.set_attenuation(&mu).unwrap();
                let a = adjoint_check(&mut engine, 11 + n as u64);
                assert!(a.lhs > 0.0);
                assert!(
                    a.mismatch <= 1e-5,
                    "{kind:?} problem {n} columns {columns}: adjoint mismatch {:.2e}",
                    a.mismatch
                );
                // And the f64 twin's attenuated pair agrees with the device's.
                let t = transmission_table(&sampling, &mu);
                let all: Vec<usize> = (0..sampling.geometry.angles.len()).collect();
                let cpu = reference::forward_angles_with(&sampling, &a.x, &all, Some(&t));
                let (rel, _) = relative_l2(&a.ax, &cpu);
                assert!(
                    rel <= 2e-5,
                    "{kind:?} problem {n}: forward vs f64 {rel:.2e}"
                );
                let cpu = reference::back_angles_with(&sampling, &a.y, &all, Some(&t));
                let (rel, _) = relative_l2(&a.aty, &cpu);
                assert!(rel <= 2e-5, "{kind:?} problem {n}: back vs f64 {rel:.2e}");
            }
        }
    }
    assert_clean(&device);
}

/// The uniform cylinder (activity f0, attenuation mu, radius R, axis z)
/// projects to f0 (1 - exp(-2 mu sqrt(R^2 - s^2))) / mu in every view.
/// Both maps are sampled at the lattice points, so the staircase of their
/// edges is the error: within 4% inside 0.8 R (the bound of the plain
/// chord projection of the same lattice disc is about as wide).
#[test]
fn the_uniform_cylinder_projects_to_its_analytic_profile() {
    let device = device();
    let (f0, mu, r) = (1.0f64, 1.5f64, 0.7f64);
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let geometry = ParallelBeam {
            angles: deg(&[0.0, 25.0, 60.0, 90.0, 135.0, 270.0]),
            nu: 40,
            nv: 4,
            pixel_size: [0.05, 0.05],
            center_offset: [0.0, 0.0],
        };
        let spacing = kind.comparable_spacing(0.05, false);
        let lattice = Lattice::for_box(kind, 2.0, 0.4, spacing).unwrap();
        let sampling = Sampling::new(geometry, lattice.clone(), 0.025)
            .unwrap()
            .with_model(Model::Chord)
            .unwrap();
        let inside: Vec<bool> = (0..lattice.len())
            .map(|p| {
                let x = lattice.position(lattice.texel(p));
                x[0] * x[0] + x[1] * x[1] <= r * r
            })
            .collect();
        let activity: Vec<f32> = inside
            .iter()
            .map(|&i| if i { f0 as f32 } else { 0.0 })
            .collect();
        let mu_map: Vec<f32> = inside
            .iter()
            .map(|&i| if i { mu as f32 } else { 0.0 })
            .collect();
        let mut engine = attenuated_engine(&device, sampling.clone(), &mu_map);
        let p = engine.forward(&activity).unwrap();
        let g = &sampling.geometry;
        let (mut worst, mut sum, mut n) = (0.0f64, 0.0f64, 0);
        for k in 0..g.angles.len() {
            for b in 1..g.nv - 1 {
                for a in 0..g.nu {
                    let s = g.u(a);
                    if s.abs() > 0.8 * r {
                        continue;
                    }
                    let want = f0 * (1.0 - (-2.0 * mu * (r * r - s * s).sqrt()).exp()) / mu;
                    let got = f64::from(
                        p[((k * g.nv as usize) + b as usize) * g.nu as usize + a as usize],
                    );
                    let rel = (got - want).abs() / want;
                    worst = worst.max(rel);
                    sum += rel;
                    n += 1;
                }
            }
        }
        eprintln!(
            "{kind:?}: cylinder, relative error mean {:.2e}, worst {worst:.2e}",
            sum / n as f64
        );
        assert!(worst <= 0.04, "{kind:?}: worst relative error {worst:.3}");
        assert!(
            sum / (n as f64) <= 0.015,
            "{kind:?}: mean relative error {:.3}",
            sum / n as f64
        );
        drop(engine);
    }
    assert_clean(&device);
}

/// mu = 0 is the plain pair bit for bit (T = exp(0) = 1 and x * 1 = x).
#[test]
fn zero_attenuation_is_the_plain_pair_bit_for_bit() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        for model in [Model::Sampled, Model::Chord] {
            let sampling = awkward_sampling(kind).with_model(model).unwrap();
            // The mirror of opposite pairs sums in another order: off in both.
            let plain_options = EngineOptions {
                pair_opposite_angles: false,
                ..Default::default()
            };
            let mut plain = Engine::with_options(&device, sampling.clone(), plain_options).unwrap();
            let mut zero =
                Engine::with_options(&device, sampling.clone(), attenuated(plain_options)).unwrap();
            zero.set_attenuation(&vec![0.0; sampling.lattice.len()])
                .unwrap();
            let y = Rng::new(4).values(sampling.geometry.len(), 0.0, 3.0);
            let settings = MlemSettings {
                iterations: 3,
                ..Default::default()
            };
            let a = plain.reconstruct(&y, &settings, |_, _| {}).unwrap();
            let b = zero.reconstruct(&y, &settings, |_, _| {}).unwrap();
            assert_eq!(
                a.volume, b.volume,
                "{kind:?} {model:?}: mu = 0 changed MLEM"
            );
            for (ra, rb) in a.records.iter().zip(&b.records) {
                assert_eq!(ra.log_likelihood, rb.log_likelihood);
            }
        }
    }
    assert_clean(&device);
}

/// A scan with every term: attenuation, factors (gaps among them) and a
/// background; ybar = n (A_mu l) + b of an ellipsoid, a few rays 0.
fn full_scan(
    kind: LatticeKind,
    model: Model,
) -> (Sampling, Vec<f32>, DataTerms, Vec<f32>, Vec<f32>, Vec<f32>) {
    let geometry = ParallelBeam::unit_square(12, 12);
    let pitch = geometry.pixel_size[0];
    let lattice = Lattice::for_box(kind, 2.0, 2.0, kind.comparable_spacing(pitch, false)).unwrap();
    let sampling = Sampling::new(geometry, lattice.clone(), pitch / 2.0)
        .unwrap()
        .with_model(model)
        .unwrap();
    let mu = mu_map(&sampling, 1.2, 9);
    let t = transmission_table(&sampling, &mu);
    let truth: Vec<f64> = (0..lattice.len())
        .map(|p| {
            let x = lattice.position(lattice.texel(p));
            if (x[0] / 0.6).powi(2) + (x[1] / 0.45).powi(2) + (x[2] / 0.5).powi(2) <= 1.0 {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    let all: Vec<usize> = (0..sampling.geometry.angles.len()).collect();
    let p = reference::forward_angles_with(&sampling, &truth, &all, Some(&t));
    let mut rng = Rng::new(13);
    let n: Vec<f32> = (0..p.len())
        .map(|i| {
            if i % 19 == 2 {
                0.0
            } else {
                0.5 + rng.uniform() as f32
            }
        })
        .collect();
    let mean = p.iter().sum::<f64>() / p.len() as f64;
    let b: Vec<f32> = (0..p.len())
        .map(|_| (0.1 * mean * (0.5 + rng.uniform())) as f32)
        .collect();
    let y: Vec<f32> = (0..p.len())
        .map(|i| {
            if i % 29 == 7 {
                0.0
            } else {
                n[i] * p[i] as f32 + b[i]
            }
        })
        .collect();
    let terms = DataTerms {
        factors: Some(to_f64(&n)),
        background: Some(to_f64(&b)),
        transmission: Some(t),
        psf: None,
        response: None,
        prior: None,
        bsrem: None,
    };
    (sampling, mu, terms, n, b, y)
}

fn every_term(subsets: u32) -> EngineOptions {
    EngineOptions {
        subsets,
        ray_factors: true,
        background: true,
        attenuation: true,
        ..Default::default()
    }
}

fn run(
    engine: &mut Engine,
    mu: &[f32],
    n: &[f32],
    b: &[f32],
    y: &[f32],
    iterations: u32,
) -> vkem::engine::MlemResult {
    engine.set_attenuation(mu).unwrap();
    engine.set_ray_factors(n).unwrap();
    engine.set_background(b).unwrap();
    let settings = MlemSettings {
        iterations,
        iterations_per_submit: 2,
        ..Default::default()
    };
    engine.reconstruct(y, &settings, |_, _| {}).unwrap()
}

#[test]
fn mlem_and_osem_with_every_term_equal_the_f64_twin() {
    let device = device();
    for (kind, model, subsets) in [
        (LatticeKind::Cc, Model::Chord, 1),
        (LatticeKind::Bcc, Model::Chord, 1),
        (LatticeKind::Cc, Model::Sampled, 3),
        (LatticeKind::Bcc, Model::Sampled, 2),
    ] {
        let (sampling, mu, terms, n, b, y) = full_scan(kind, model);
        let mut engine =
            Engine::with_options(&device, sampling.clone(), every_term(subsets)).unwrap();
        let policy = CorrectionPolicy::default();
        let ll_scale = to_f64(&y).iter().sum::<f64>();
        for iterations in [1, 4] {
            let gpu = run(&mut engine, &mu, &n, &b, &y, iterations);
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
                rel <= 3e-5,
                "{kind:?} {model:?} {subsets} subsets, {iterations} iterations: GPU vs f64 {rel:.2e}"
            );
            let ll_gpu = gpu.records.last().unwrap().log_likelihood;
            let ll_cpu = *cpu.log_likelihood.last().unwrap();
            assert!(
                (ll_gpu - ll_cpu).abs() <= 1e-5 * ll_scale,
                "{kind:?}: log-likelihood GPU {ll_gpu} vs f64 {ll_cpu}"
            );
        }
        drop(engine);
    }
    assert_clean(&device);
}

/// The zero-point, zero-ray and occupancy skips with attenuation: the same
/// estimate bit for bit; the opposite pairs are not taken (their mirror
/// does not hold), so turning them off changes nothing at all.
#[test]
fn the_skips_stay_exact_with_attenuation() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let (sampling, mu, _, n, b, y) = full_scan(kind, Model::Chord);
        let mut e = Engine::with_options(&device, sampling.clone(), every_term(1)).unwrap();
        let reference = run(&mut e, &mu, &n, &b, &y, 4);
        for exact in [
            EngineOptions {
                skip_zero_points: false,
                skip_zero_rays: false,
                clip_rays_to_occupancy: false,
                ..every_term(1)
            },
            EngineOptions {
                pair_opposite_angles: false,
                ..every_term(1)
            },
        ] {
            let mut e = Engine::with_options(&device, sampling.clone(), exact).unwrap();
            let other = run(&mut e, &mu, &n, &b, &y, 4);
            assert_eq!(
                other.volume, reference.volume,
                "{kind:?}: a skip changed the estimate"
            );
            for (a, r) in other.records.iter().zip(&reference.records) {
                let d = (a.log_likelihood - r.log_likelihood).abs();
                assert!(
                    d <= 1e-6 * r.log_likelihood.abs(),
                    "{kind:?}: log-likelihood {d}"
                );
            }
        }
    }
    assert_clean(&device);
}

/// Analytic data of a uniform attenuating cylinder: MLEM with the
/// attenuation in its pair is flat inside (centre and rim within 6%), the
/// plain pair's cups (centre below 80% of the rim).
#[test]
fn attenuation_corrected_mlem_of_a_uniform_cylinder_is_flat() {
    let device = device();
    let (mu, r) = (1.5f64, 0.7f64);
    let geometry = ParallelBeam {
        angles: ParallelBeam::full_circle(32),
        nu: 32,
        nv: 2,
        pixel_size: [2.0 / 32.0, 2.0 / 32.0],
        center_offset: [0.0, 0.0],
    };
    let lattice = Lattice::for_box(LatticeKind::Cc, 2.0, 2.0 / 16.0, 2.0 / 32.0).unwrap();
    let sampling = Sampling::new(geometry, lattice.clone(), 1.0 / 32.0)
        .unwrap()
        .with_model(Model::Chord)
        .unwrap();
    let g = &sampling.geometry;
    let y: Vec<f32> = (0..g.len())
        .map(|i| {
            let s = g.u((i % g.nu as usize) as u32);
            if s.abs() >= r {
                0.0
            } else {
                ((1.0 - (-2.0 * mu * (r * r - s * s).sqrt()).exp()) / mu) as f32
            }
        })
        .collect();
    let mu_map: Vec<f32> = (0..lattice.len())
        .map(|p| {
            let x = lattice.position(lattice.texel(p));
            if x[0] * x[0] + x[1] * x[1] <= r * r {
                mu as f32
            } else {
                0.0
            }
        })
        .collect();
    let settings = MlemSettings {
        iterations: 60,
        ..Default::default()
    };
    let ring = |l: &[f32], lo: f64, hi: f64| {
        let (mut sum, mut n) = (0.0, 0);
        for (p, &v) in l.iter().enumerate() {
            let x = lattice.position(lattice.texel(p));
            let rr = (x[0] * x[0] + x[1] * x[1]).sqrt();
            if rr >= lo * r && rr < hi * r {
                sum += f64::from(v);
                n += 1;
            }
        }
        sum / n as f64
    };
    let mut corrected = attenuated_engine(&device, sampling.clone(), &mu_map);
    let with = corrected
        .reconstruct(&y, &settings, |_, _| {})
        .unwrap()
        .volume;
    let mut plain = Engine::new(&device, sampling.clone()).unwrap();
    let without = plain.reconstruct(&y, &settings, |_, _| {}).unwrap().volume;
    let (c_with, rim_with) = (ring(&with, 0.0, 0.3), ring(&with, 0.55, 0.8));
    let (c_without, rim_without) = (ring(&without, 0.0, 0.3), ring(&without, 0.55, 0.8));
    eprintln!(
        "cylinder: centre/rim with attenuation {:.3}, without {:.3}; centre {c_with:.3}",
        c_with / rim_with,
        c_without / rim_without
    );
    assert!(
        (c_with / rim_with - 1.0).abs() <= 0.06,
        "corrected: centre/rim {}",
        c_with / rim_with
    );
    assert!(
        (c_with - 1.0).abs() <= 0.08,
        "corrected: centre {c_with} for f0 = 1"
    );
    assert!(
        c_without / rim_without <= 0.8,
        "uncorrected: centre/rim {}",
        c_without / rim_without
    );
    drop(corrected);
    drop(plain);
    assert_clean(&device);
}

/// `vkem reconstruct --attenuation MU` as a user runs it: a NIfTI map on a
/// coarser grid of its own gives the engine's reconstruction with that map
/// resampled onto the lattice, bit for bit; a map of zeros is the plain run;
/// a negative value is refused naming the file and the index; the sidecar
/// records the map.
#[test]
fn the_cli_reads_an_attenuation_map_on_its_own_grid() {
    let dir = scratch("attenuation-cli");
    let scan = simulated_scan(&dir, &["--detector", "10,10", "--angles", "6"]);
    let reconstruct =
        |name: &str, extra: &[&std::ffi::OsStr]| reconstruct_three(&scan, &dir, name, extra);
    let (plain, out) = reconstruct("plain", &[]);
    check_run("plain", &out);
    let (lattice, plain) = vkem::io::read_volume(&plain).unwrap();
    let grid = Lattice {
        kind: LatticeKind::Cc,
        dims: [7, 6, 5],
        spacing: 0.35,
        origin: [-1.05, -0.9, -0.66],
    };
    let values: Vec<f32> = (0..grid.len())
        .map(|p| {
            let x = grid.position(grid.texel(p));
            (1.5 - 0.4 * x[0] * x[0] - 0.3 * x[1]).max(0.0) as f32
        })
        .collect();
    let map = dir.join("mu.nii");
    vkem::io::medical::write_viewer_volume(&map, &grid, &values, "mu").unwrap();
    let (with, out) = reconstruct("with", &["--attenuation".as_ref(), map.as_os_str()]);
    check_run("attenuation", &out);
    let (_, with) = vkem::io::read_volume(&with).unwrap();
    // The same reconstruction through the engine.
    let mu = vkem::model::attenuation::resample_onto(&grid, &values, &lattice).unwrap();
    let (geometry, y, _) =
        vkem::io::read_projections_with(&scan, vkem::io::NegativeData::Reject).unwrap();
    let sampling = Sampling::new(
        geometry.clone(),
        lattice.clone(),
        geometry.pixel_size[0] / 2.0,
    )
    .unwrap()
    .with_model(Model::Chord)
    .unwrap();
    let device = device();
    let mut engine = attenuated_engine(&device, sampling, &mu);
    let settings = MlemSettings {
        iterations: 3,
        ..Default::default()
    };
    let want = engine.reconstruct(&y, &settings, |_, _| {}).unwrap().volume;
    let (rel, _) = relative_l2(&to_f64(&with), &to_f64(&want));
    assert!(
        rel <= 1e-6,
        "CLI vs engine with the resampled map: {rel:.2e}"
    );
    let (rel, _) = relative_l2(&to_f64(&with), &to_f64(&plain));
    assert!(rel > 1e-2, "attenuation changed nothing ({rel:.2e})");
    drop(engine);
    assert_clean(&device);
    // Zeros: the plain run, bit for bit.
    let zeros = dir.join("zeros.nii");
    vkem::io::medical::write_viewer_volume(&zeros, &grid, &vec![0.0; grid.len()], "mu").unwrap();
    let (same, out) = reconstruct("same", &["--attenuation".as_ref(), zeros.as_os_str()]);
    check_run("zero map", &out);
    assert_eq!(vkem::io::read_volume(&same).unwrap().1, plain);
    let sidecar: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("with").with_extension("json")).unwrap(),
    )
    .unwrap();
    let model = &sidecar["vkem"]["data_model"];
    assert!(
        model["attenuation"].as_str().unwrap().ends_with("mu.nii"),
        "{model}"
    );
    // A negative value: refused before any work, naming the file and where.
    let mut bad = values.clone();
    bad[9] = -0.5;
    let negative = dir.join("negative.nii");
    vkem::io::medical::write_viewer_volume(&negative, &grid, &bad, "mu").unwrap();
    let (_, out) = reconstruct("refused", &["--attenuation".as_ref(), negative.as_os_str()]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--attenuation")
            && stderr.contains("negative.nii")
            && stderr.contains("index 9"),
        "{stderr}"
    );
}

/// `vkem project VOLUME --like SCAN --attenuation MU --factors N
/// --background B`: the engine's attenuated forward projection of the
/// volume, times n, plus b, bit for bit, on the scan's geometry; a volume
/// with a negative value is refused naming it.
#[test]
fn vkem_project_gives_n_a_mu_l_plus_b_on_a_scans_geometry() {
    let dir = scratch("attenuation-project");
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
    let volume: Vec<f32> = Rng::new(21).values(lattice.len(), 0.0, 2.0);
    let mu = mu_map(&sampling, 1.0, 22);
    let n: Vec<f32> = Rng::new(23).values(y.len(), 0.5, 1.5);
    let b: Vec<f32> = Rng::new(24).values(y.len(), 0.0, 0.2);
    let write_volume = |name: &str, v: &[f32]| {
        let p = dir.join(name);
        vkem::io::write_volume(&p, &lattice, v, name, None).unwrap();
        p
    };
    let write_term = |name: &str, v: &[f32]| {
        let p = dir.join(name);
        vkem::io::write_projections(&p, &geometry, v, name, None).unwrap();
        p
    };
    let (vol, mu_path) = (write_volume("volume", &volume), write_volume("mu", &mu));
    let (n_path, b_path) = (write_term("n", &n), write_term("b", &b));
    let projected = dir.join("projected");
    let out = vkem_command()
        .arg("project")
        .arg(&vol)
        .arg("-o")
        .arg(&projected)
        .arg("--like")
        .arg(&scan)
        .arg("--attenuation")
        .arg(&mu_path)
        .arg("--factors")
        .arg(&n_path)
        .arg("--background")
        .arg(&b_path)
        .arg("--validate")
        .output()
        .unwrap();
    check_run("project", &out);
    let (g, got, _) =
        vkem::io::read_projections_with(&projected, vkem::io::NegativeData::Reject).unwrap();
    assert_eq!(g, geometry);
    let device = device();
    let mut engine = attenuated_engine(&device, sampling, &mu);
    let p = engine.forward(&volume).unwrap();
    let want: Vec<f32> = (0..p.len()).map(|i| n[i] * p[i] + b[i]).collect();
    assert_eq!(got, want);
    drop(engine);
    assert_clean(&device);
    let mut negative = volume.clone();
    negative[7] = -1.0;
    let bad = write_volume("negative", &negative);
    let out = vkem_command()
        .arg("project")
        .arg(&bad)
        .arg("-o")
        .arg(dir.join("refused"))
        .arg("--like")
        .arg(&scan)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("negative") && stderr.contains("index 7"),
        "{stderr}"
    );
}

/// `vkem simulate --mu-phantom --mu-truth --background-fraction` gives the
/// exact attenuated line integrals of ellipsoids plus the background it
/// writes; `vkem project` of the point-sampled truth through the sampled
/// mu, with that background, agrees with them to the lattice's staircase
/// (2.9% on average over the rays that see the activity; asserted 4%).
#[test]
fn exact_attenuated_data_agree_with_the_projection_of_the_sampled_scene() {
    let dir = scratch("attenuation-simulate");
    // An off-centre hot ball in a water ball, and a denser ball of mu.
    let activity = write_text(&dir, "activity.txt", HOT_BALL_IN_WATER);
    let mu = write_text(
        &dir,
        "mu.txt",
        "0.7 0.7 0.7 0 0 0 0 1.5\n0.15 0.15 0.15 -0.3 0 0 0 1.0\n",
    );
    let scan = dir.join("scan");
    let out = vkem_command()
        .args(["simulate", "-o"])
        .arg(&scan)
        .arg("--phantom")
        .arg(&activity)
        .arg("--mu-phantom")
        .arg(&mu)
        .args([
            "--detector",
            "40,20",
            "--angles",
            "12",
            "--background-fraction",
            "0.1",
        ])
        .args(["--shape", "20,40,40", "--rays-per-pixel", "3"])
        .arg("--truth")
        .arg(dir.join("truth"))
        .arg("--mu-truth")
        .arg(dir.join("mu"))
        .output()
        .unwrap();
    check_run("simulate", &out);
    let (truth, mu_truth) = (dir.join("truth"), dir.join("mu"));
    let background = dir.join("scan-background");
    let model = project_like(
        &dir,
        "projected",
        &truth,
        &scan,
        &[
            "--attenuation".as_ref(),
            mu_truth.as_os_str(),
            "--background".as_ref(),
            background.as_os_str(),
            "--rays-per-pixel".as_ref(),
            "3".as_ref(),
        ],
    );
    let exact = projection_values(&scan);
    let (mean, n) = mean_relative_error_where_bright(&exact, &model, 0.3);
    eprintln!(
        "exact attenuated data against the sampled scene's projection: {mean:.4} over {n} rays"
    );
    assert!(
        n > 100 && mean <= 0.04,
        "mean relative difference {mean:.4} over {n} rays"
    );
    // Without the attenuation the projection is far off: the test sees it.
    let plain = project_like(&dir, "plain", &truth, &scan, &[]);
    let (off, _) = mean_relative_error_where_bright(&exact, &plain, 0.3);
    assert!(off > 0.3, "the plain projection is only {off:.3} off");
}
