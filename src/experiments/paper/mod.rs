//! The paper's nearest-neighbour experiments (Section 5) at any size: RMSE
//! per iteration on CC, BCC at equal density and BCC with 29% fewer samples
//! for noiseless data and two Poisson noise levels; slices, profiles,
//! region variance, the small-spheres test; a Markdown report that states
//! which of the paper's claims these runs support.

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
use crate::model::phantom::{Ellipsoid, Phantom};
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
    /// Also reconstruct and render the small-spheres test.
    pub small_spheres: bool,
    pub out: PathBuf,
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
    noise: String,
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
    let phantom = Phantom::shepp_logan();
    ensure!(
        (1..=8).contains(&config.data_rays) && (1..=8).contains(&config.model_rays),
        "rays per pixel {} (data) and {} (model) must be 1 to 8",
        config.data_rays,
        config.model_rays
    );
    let clean = if config.data_rays > 1 {
        phantom.project_supersampled(&geometry, config.data_rays)
    } else {
        phantom.project(&geometry)
    };
    let setup = Setup {
        device,
        config,
        geometry: geometry.clone(),
        dt,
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
    for (psnr, data, _) in &noise_sets {
        let data32: Vec<f32> = data.iter().map(|&v| v as f32).collect();
        for case in CASES {
            let label = format!("{} {}", case.label, noise_name(*psnr));
            let lattice = Lattice::for_box(
                case.kind,
                2.0,
                2.0,
                case.kind.comparable_spacing(pitch, case.fewer),
            )?;
            let run = reconstruct(&setup, &phantom, lattice, &data32, |d, t| {
                progress(&label, d, t)
            })?;
            runs.push(Run {
                case,
                noise: noise_name(*psnr),
                ..run
            });
        }
    }
    write_outputs(config, &runs, &noise_sets)?;
    let spheres = if config.small_spheres {
        Some(small_spheres(&setup, &mut progress)?)
    } else {
        None
    };
    write_report(
        config,
        &geometry,
        dt,
        &runs,
        &noise_sets,
        spheres.as_deref(),
    )
}

/// What every reconstruction of one experiment shares.
struct Setup<'a> {
    device: &'a Arc<Device>,
    config: &'a ExperimentConfig,
    geometry: ParallelBeam,
    dt: f64,
}

fn reconstruct(
    setup: &Setup,
    phantom: &Phantom,
    lattice: Lattice,
    data: &[f32],
    progress: impl FnMut(u32, u32),
) -> Result<Run> {
    let Setup {
        device,
        config,
        geometry,
        dt,
    } = setup;
    let truth: Vec<f32> = phantom.sample(&lattice).iter().map(|&v| v as f32).collect();
    // The same physical region on every lattice: three CC spacings from every edge.
    let clearance = 3.0 * 2.0 / f64::from(config.size);
    let region = phantom.region_mask(&lattice, &[0, 1], clearance);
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
    let hot = contrast_region();
    for i in 0..config.iterations {
        let mut r = engine.reconstruct_from(data, &volume, &one, |_, _| {})?;
        let mut record = r.records.remove(0);
        record.iteration = i + 1;
        figures.push(record.figures.unwrap_or_default());
        records.push(record);
        volume = r.volume;
        contrast.extend(contrast_noise(&lattice, &volume, phantom, &hot, &region));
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
        phantom,
        &b,
        sigma,
        0.01,
        config.function_grid_cubes,
    );
    Ok(Run {
        case: CASES[0],
        noise: String::new(),
        lattice,
        volume,
        truth,
        figures,
        records,
        contrast,
        function,
    })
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

/// The central axial slice, and the profile line y = 0.35 across it, which
/// crosses the skull, the brain and ellipsoid 5.
const SLICE_Z: f64 = 0.0;
const PROFILE_Y: f64 = 0.35;
const WINDOW: (f32, f32) = (0.8, 1.2);
