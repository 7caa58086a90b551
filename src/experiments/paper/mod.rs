//! The paper's nearest-neighbour experiments (Section 5) at any size: RMSE
//! per iteration on CC, BCC at equal density and BCC with 29% fewer samples
//! for noiseless data and two Poisson noise levels; slices, profiles,
//! region variance, the small-spheres test; a Markdown report that states
//! which of the paper's claims these runs support.
//!
//! The object is Shepp-Logan (the paper's) or any other test object with
//! exact or precisely integrated projections (Gaussian blobs, the
//! Marschner-Lobb signal: the smooth objects on which sampling theory
//! expects BCC to win), reconstructed by MLEM and, where asked, by MAP
//! (one-step-late EM with a prior) at a sweep of beta.

mod outputs;
mod report;

use crate::engine::{Engine, EngineOptions, MlemSettings};
use crate::mlem::function_space::{
    contrast_noise, function_space_errors, ContrastNoise, Estimate, WorldBox,
};
use crate::mlem::IterationRecord;
use crate::mlem::{host_figures, Figures};
use crate::model::chord::Model;
use crate::model::geometry::{ParallelBeam, Sampling};
use crate::model::lattice::{Lattice, LatticeKind};
use crate::model::objects::TestObject;
use crate::model::phantom::{Ellipsoid, Phantom};
use crate::model::prior::{Prior, PriorKind};
use crate::report::markdown::Table;
use crate::report::picture::{self, Plane};
use crate::report::plot::{self, Series, PALETTE};
use crate::vk::Device;
use anyhow::{ensure, Result};
use outputs::{small_spheres, write_outputs};
use report::write_report;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

/// What to run.
#[derive(Clone, Debug)]
pub struct ExperimentConfig {
    /// CC lattice N^3 on [-1, 1]^3; detector N x N unless `detector_rows`.
    pub size: u32,
    pub angles: u32,
    /// Detector rows (v), default N: the paper's square detector.
    pub detector_rows: Option<u32>,
    /// Each datum simulated as the mean of r x r exact line integrals over
    /// its pixel (1: the pixel's centre line).
    pub data_rays: u32,
    /// Each datum modelled as the mean of r' x r' rays through its pixel.
    pub model_rays: u32,
    /// The forward model: the paper's ray march (step half the pitch) or
    /// the exact chords of the Voronoi cells.
    pub model: Model,
    /// The finest grid of the function-space errors, in cubes over
    /// [-1, 1]^3 (their cost: about 1 s per 10^7 cubes and run).
    pub function_grid_cubes: usize,
    pub iterations: u32,
    /// Target PSNRs of the noisy sets (dB).
    pub noise_psnr: Vec<f64>,
    /// Also run the noiseless set (each set's data and noise do not
    /// depend on the others, so an experiment can be run one noise level
    /// per call and the results are those of one call).
    pub noiseless: bool,
    pub seed: u64,
    /// Also reconstruct and render the small-spheres test (Shepp-Logan
    /// only).
    pub small_spheres: bool,
    /// The object, by [`TestObject::from_name`]'s names.
    pub object: String,
    /// MAP at each beta of a sweep, after (or, with `mlem: false`, instead
    /// of) MLEM.
    pub map: Option<MapSweep>,
    /// Run plain MLEM.
    pub mlem: bool,
    pub out: PathBuf,
}

/// MAP reconstructions at a sweep of beta: one-step-late EM with one
/// prior, every beta run as its own reconstruction from the same start.
#[derive(Clone, Debug, PartialEq)]
pub struct MapSweep {
    pub kind: PriorKind,
    pub betas: Vec<f64>,
}

impl ExperimentConfig {
    /// The paper's setting: CC 128^3, 256 angles of 128 x 128, 30 iterations.
    pub fn paper(out: PathBuf) -> Self {
        ExperimentConfig {
            size: 128,
            angles: 256,
            detector_rows: None,
            data_rays: 1,
            model_rays: 1,
            model: Model::Sampled,
            function_grid_cubes: 1 << 24,
            iterations: 30,
            noise_psnr: vec![32.9, 22.9],
            noiseless: true,
            seed: 1,
            small_spheres: true,
            object: "shepp-logan".into(),
            map: None,
            mlem: true,
            out,
        }
    }
}

/// One lattice of the comparison.
#[derive(Clone, Copy, Debug)]
struct Case {
    tag: &'static str,
    label: &'static str,
    kind: LatticeKind,
    fewer: bool,
}

const CASES: [Case; 3] = [
    Case {
        tag: "cc",
        label: "CC",
        kind: LatticeKind::Cc,
        fewer: false,
    },
    Case {
        tag: "bcc-equal",
        label: "BCC equal",
        kind: LatticeKind::Bcc,
        fewer: false,
    },
    Case {
        tag: "bcc-fewer",
        label: "BCC -29%",
        kind: LatticeKind::Bcc,
        fewer: true,
    },
];

/// The result of one reconstruction.
struct Run {
    case: Case,
    /// The noise level's name.
    noise: String,
    /// The noise level and the regulariser: what runs are grouped by.
    setting: String,
    /// MAP's beta; `None` for MLEM.
    beta: Option<f64>,
    lattice: Lattice,
    volume: Vec<f32>,
    truth: Vec<f32>,
    /// Figures of iterate 0..=iterations.
    figures: Vec<Figures>,
    records: Vec<IterationRecord>,
    /// Contrast recovery and background noise of iterate 1..=iterations.
    contrast: Vec<ContrastNoise>,
    /// Function-space RMSE of the final iterate, plain and smoothed.
    function: (Estimate, Estimate),
}

impl Run {
    fn final_rmse(&self) -> f64 {
        self.figures.last().map_or(f64::NAN, |f| f.rmse)
    }
    fn best_rmse(&self) -> f64 {
        self.figures
            .iter()
            .map(|f| f.rmse)
            .fold(f64::INFINITY, f64::min)
    }
    fn region_rmse(&self) -> f64 {
        self.figures
            .last()
            .and_then(|f| f.region_rmse)
            .unwrap_or(f64::NAN)
    }
    fn variance(&self) -> f64 {
        self.figures
            .last()
            .and_then(|f| f.region_variance)
            .unwrap_or(f64::NAN)
    }
}

fn noise_name(psnr: Option<f64>) -> String {
    psnr.map_or("noiseless".to_string(), |p| format!("PSNR {p}"))
}

/// Runs everything and writes the report; returns the report's path.
pub fn run(
    device: &Arc<Device>,
    config: &ExperimentConfig,
    mut progress: impl FnMut(&str, u32, u32),
) -> Result<PathBuf> {
    ensure!(
        config.size >= 8,
        "experiment size {} is below 8",
        config.size
    );
    ensure!(
        config.angles >= 1 && config.iterations >= 1,
        "angles and iterations must be at least 1"
    );
    ensure!(
        config.function_grid_cubes <= 1 << 30,
        "function grid of {} cubes is above the limit of 2^30 (8 bytes per cube while it runs)",
        config.function_grid_cubes
    );
    ensure!(
        config.noiseless || !config.noise_psnr.is_empty(),
        "nothing to run: no noiseless set and no PSNR given"
    );
    ensure!(
        config.mlem || config.map.as_ref().is_some_and(|m| !m.betas.is_empty()),
        "nothing to run: no MLEM and no beta of MAP"
    );
    // The priors, checked before anything runs.
    let mut regularisers: Vec<Option<Prior>> = Vec::new();
    if config.mlem {
        regularisers.push(None);
    }
    if let Some(map) = &config.map {
        for &beta in &map.betas {
            regularisers.push(Some(
                Prior::new(map.kind, beta).map_err(|e| anyhow::anyhow!("--beta: {e:#}"))?,
            ));
        }
    }
    std::fs::create_dir_all(&config.out)?;
    let n = config.size;
    let rows = config.detector_rows.unwrap_or(n);
    let pitch = 2.0 / f64::from(n);
    let geometry = ParallelBeam {
        angles: ParallelBeam::full_circle(config.angles),
        nu: n,
        nv: rows,
        pixel_size: [pitch, 2.0 / f64::from(rows)],
        center_offset: [0.0, 0.0],
    };
    let dt = pitch / 2.0;
    geometry.validate()?;
    let object = TestObject::from_name(&config.object, pitch)
        .map_err(|e| anyhow::anyhow!("--phantom: {e:#}"))?;
    ensure!(
        (1..=8).contains(&config.data_rays) && (1..=8).contains(&config.model_rays),
        "rays per pixel {} (data) and {} (model) must be 1 to 8",
        config.data_rays,
        config.model_rays
    );
    let clean = object.project(&geometry, config.data_rays);
    let judging = Judging::of(&object, pitch);
    let setup = Setup {
        device,
        config,
        geometry: geometry.clone(),
        dt,
        object: &object,
        judging: &judging,
    };

    let mut runs = Vec::new();
    let mut noise_sets = Vec::new();
    if config.noiseless {
        noise_sets.push((None, clean.clone(), f64::INFINITY));
    }
    for &db in &config.noise_psnr {
        let (_, noisy, realised) = crate::model::simulate::noise_for_psnr(&clean, db, config.seed)?;
        noise_sets.push((Some(db), noisy, realised));
    }
    for prior in &regularisers {
        // The noiseless iterates of each lattice: the noisy runs' noise is
        // their difference from these where the background is not flat.
        let mut references: Vec<Option<Vec<Vec<f32>>>> = vec![None; CASES.len()];
        for (psnr, data, _) in &noise_sets {
            let data32: Vec<f32> = data.iter().map(|&v| v as f32).collect();
            let setting = setting_name(*psnr, prior.as_ref());
            for (c, case) in CASES.into_iter().enumerate() {
                let label = format!("{} {setting}", case.label);
                let lattice = Lattice::for_box(
                    case.kind,
                    2.0,
                    2.0,
                    case.kind.comparable_spacing(pitch, case.fewer),
                )?;
                let keep = psnr.is_none() && !judging.homogeneous;
                let (run, iterates) = reconstruct(
                    &setup,
                    &object,
                    lattice,
                    &data32,
                    *prior,
                    references[c].as_deref(),
                    keep,
                    |d, t| progress(&label, d, t),
                )?;
                if keep {
                    references[c] = Some(iterates);
                }
                runs.push(Run {
                    case,
                    noise: noise_name(*psnr),
                    setting: setting.clone(),
                    beta: prior.map(|p| p.beta),
                    ..run
                });
            }
        }
    }
    write_outputs(&setup, &runs)?;
    let spheres = if config.small_spheres && judging.shepp_logan {
        Some(small_spheres(&setup, &mut progress)?)
    } else {
        None
    };
    write_report(&setup, &runs, &noise_sets, spheres.as_deref())
}

/// A run's group: the noise level, and the regulariser where there is one.
fn setting_name(psnr: Option<f64>, prior: Option<&Prior>) -> String {
    match prior {
        None => noise_name(psnr),
        Some(p) => format!("{}, {} beta {}", noise_name(psnr), prior_name(p), p.beta),
    }
}

fn prior_name(p: &Prior) -> &'static str {
    match p.kind {
        PriorKind::Quadratic => "quadratic",
        PriorKind::RelativeDifference { .. } => "RDP",
    }
}

/// Where each reconstruction is judged: the contrast's hot region, the
/// background of the noise, and how the pictures show the object.
struct Judging {
    /// The contrast-recovery region, where the object has one.
    hot: Option<Region>,
    /// Shepp-Logan: the paper's object, its brain matter a homogeneous
    /// background (the noise is the values' own spread there).
    shepp_logan: bool,
    /// Whether the background is flat; otherwise the noise is measured
    /// against the noiseless reconstruction.
    homogeneous: bool,
    /// The pictures' grey window.
    window: (f32, f32),
    /// The profile line's y (at z = SLICE_Z).
    profile_y: f64,
}

/// A region of the contrast recovery.
#[derive(Clone, Copy, Debug)]
enum Region {
    Ellipsoid(Ellipsoid),
    Ball { centre: [f64; 3], radius: f64 },
}

impl Region {
    fn contains(&self, x: [f64; 3]) -> bool {
        match self {
            Region::Ellipsoid(e) => e.contains(x),
            Region::Ball { centre, radius } => {
                (0..3).map(|i| (x[i] - centre[i]).powi(2)).sum::<f64>() <= radius * radius
            }
        }
    }
}

impl Judging {
    /// `pitch`: the CC spacing.
    fn of(object: &TestObject, pitch: f64) -> Judging {
        match object {
            TestObject::Ellipsoids(p) if *p == Phantom::shepp_logan() => Judging {
                hot: Some(Region::Ellipsoid(contrast_region())),
                shepp_logan: true,
                homogeneous: true,
                window: (0.8, 1.2),
                profile_y: 0.35,
            },
            _ => {
                // The hottest blob's ball of one sigma (at least 1.5 CC
                // spacings, so that every lattice has a few tens of points
                // there); the Marschner-Lobb signal and other ellipsoids
                // have no region of their own.
                let hot = match object {
                    TestObject::Blobs(b) => b
                        .blobs
                        .iter()
                        .max_by(|a, b| a.amplitude.total_cmp(&b.amplitude))
                        .map(|b| Region::Ball {
                            centre: b.centre,
                            radius: b.sigma.max(1.5 * pitch),
                        }),
                    _ => None,
                };
                // The grey window: 0 to a little over the object's peak,
                // sampled on a 64^3 grid.
                let peak = (0..64 * 64 * 64)
                    .map(|i| {
                        let c = |k: usize| -1.0 + (k as f64 + 0.5) / 32.0;
                        object.density([c(i % 64), c(i / 64 % 64), c(i / 4096)])
                    })
                    .fold(0.0f64, f64::max);
                Judging {
                    hot,
                    shepp_logan: false,
                    homogeneous: false,
                    window: (0.0, (1.1 * peak) as f32),
                    profile_y: 0.0,
                }
            }
        }
    }

    /// The background mask on `lattice`: Shepp-Logan's brain matter three
    /// CC spacings from every edge; for any other object the points within
    /// 0.6 of the centre where it is at least a quarter of its peak there,
    /// outside the hot region.
    fn background(&self, object: &TestObject, lattice: &Lattice, size: u32) -> Vec<f32> {
        if let (true, Some(p)) = (self.shepp_logan, object.ellipsoids()) {
            return p.region_mask(lattice, &[0, 1], 3.0 * 2.0 / f64::from(size));
        }
        let inner = |x: [f64; 3]| x.iter().map(|v| v * v).sum::<f64>() <= 0.36;
        let values: Vec<(bool, f64)> = (0..lattice.len())
            .map(|j| {
                let x = lattice.position(lattice.texel(j));
                let hot = self.hot.is_some_and(|h| h.contains(x));
                (inner(x) && !hot, object.density(x))
            })
            .collect();
        let peak = values
            .iter()
            .filter(|v| v.0)
            .map(|v| v.1)
            .fold(0.0f64, f64::max);
        values
            .iter()
            .map(|&(inside, v)| f32::from(u8::from(inside && v >= 0.25 * peak && v > 0.0)))
            .collect()
    }
}

/// What every reconstruction of one experiment shares.
struct Setup<'a> {
    device: &'a Arc<Device>,
    config: &'a ExperimentConfig,
    geometry: ParallelBeam,
    dt: f64,
    object: &'a TestObject,
    judging: &'a Judging,
}

/// One reconstruction, one iteration per call (every iterate is judged);
/// with `keep`, also every iterate's volume.
#[allow(clippy::too_many_arguments)]
fn reconstruct(
    setup: &Setup,
    object: &TestObject,
    lattice: Lattice,
    data: &[f32],
    prior: Option<Prior>,
    reference: Option<&[Vec<f32>]>,
    keep: bool,
    progress: impl FnMut(u32, u32),
) -> Result<(Run, Vec<Vec<f32>>)> {
    let Setup {
        device,
        config,
        geometry,
        dt,
        judging,
        ..
    } = setup;
    let truth: Vec<f32> = object.sample(&lattice).iter().map(|&v| v as f32).collect();
    let region = judging.background(object, &lattice, config.size);
    let sampling = Sampling::new(geometry.clone(), lattice.clone(), *dt)?
        .with_model(config.model)?
        .with_rays_per_pixel(config.model_rays)?;
    let settings = MlemSettings {
        iterations: config.iterations,
        ..Default::default()
    };
    let options = EngineOptions {
        iterations_per_submit: settings.iterations_per_submit,
        figures_of_merit: true,
        prior,
        ..Default::default()
    };
    let mut engine = Engine::with_options(device, sampling, options)?;
    engine.set_truth(&truth, Some(&region))?;
    let start = vec![settings.initial; lattice.len()];
    let mut figures = vec![host_figures(&start, &truth, Some(&region))];
    // One iteration per call, each from the last one's volume (the start
    // and the data go in divided by a power of two and come out
    // multiplied by it, exactly, so the iterates are those of one call of
    // all the iterations): the contrast recovery needs every iterate.
    let mut progress = progress;
    let one = MlemSettings {
        iterations: 1,
        ..settings
    };
    let mut volume = start;
    let mut records = Vec::new();
    let mut contrast = Vec::new();
    let mut iterates = Vec::new();
    let density = |x: [f64; 3]| object.density(x);
    let hot = |x: [f64; 3]| judging.hot.is_some_and(|h| h.contains(x));
    for i in 0..config.iterations {
        let mut r = engine.reconstruct_from(data, &volume, &one, |_, _| {})?;
        let mut record = r.records.remove(0);
        record.iteration = i + 1;
        figures.push(record.figures.unwrap_or_default());
        records.push(record);
        volume = r.volume;
        let against = reference.and_then(|r| r.get(i as usize)).map(Vec::as_slice);
        // Without a flat background, noise needs the noiseless iterate:
        // without one, the contrast alone (the noise is unknown here).
        let noise_known = judging.homogeneous || against.is_some();
        contrast.extend(
            contrast_noise(&lattice, &volume, &density, &hot, &region, against).map(|c| {
                ContrastNoise {
                    background_relative_sd: if noise_known {
                        c.background_relative_sd
                    } else {
                        f64::NAN
                    },
                    ..c
                }
            }),
        );
        if keep {
            iterates.push(volume.clone());
        }
        progress(i + 1, config.iterations);
    }
    // The function-space errors of the final iterate, on one grid for
    // every lattice: from half the lattice spacing, halved while under
    // function_grid_cubes cubes, to 1% where that is reached; smoothed by
    // a Gaussian of the CC spacing.
    let b: WorldBox = ([-1.0; 3], [1.0; 3]);
    let sigma = 2.0 / f64::from(config.size);
    let function = function_space_errors(
        &lattice,
        &volume,
        &density,
        &b,
        sigma,
        0.01,
        config.function_grid_cubes,
    );
    Ok((
        Run {
            case: CASES[0],
            noise: String::new(),
            setting: String::new(),
            beta: None,
            lattice,
            volume,
            truth,
            figures,
            records,
            contrast,
            function,
        },
        iterates,
    ))
}

/// The contrast-recovery region: ellipsoid 5 of the Shepp-Logan table
/// (0.21 x 0.25 x 0.5, +0.02 over the brain), shrunk to 70% to stay off
/// its edges and off ellipsoid 6 beside it. The background is the region
/// of the variance: the brain matter three CC spacings from every edge.
fn contrast_region() -> Ellipsoid {
    let e = Phantom::shepp_logan().ellipsoids[4];
    Ellipsoid {
        semi_axes: e.semi_axes.map(|a| a * 0.7),
        ..e
    }
}

/// The central axial slice; the profile line along x at the object's
/// `profile_y` in it (on Shepp-Logan y = 0.35, which crosses the skull,
/// the brain and ellipsoid 5).
const SLICE_Z: f64 = 0.0;
