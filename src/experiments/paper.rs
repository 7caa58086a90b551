//! The paper's nearest-neighbour experiments (Section 5) at any size: RMSE
//! per iteration on CC, BCC at equal density and BCC with 29% fewer samples
//! for noiseless data and two Poisson noise levels; slices, profiles,
//! region variance, the small-spheres test; a Markdown report that states
//! which of the paper's claims these runs support.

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

fn write_outputs(
    config: &ExperimentConfig,
    runs: &[Run],
    noise_sets: &[(Option<f64>, Vec<f64>, f64)],
) -> Result<()> {
    let out = &config.out;
    // RMSE per iteration, CSV.
    let mut csv = String::from(
        "noise,lattice,points,iteration,rmse,psnr_db,region_variance,region_rmse,log_likelihood,seconds\n",
    );
    for r in runs {
        for (i, f) in r.figures.iter().enumerate() {
            let (ll, s) = match i.checked_sub(1).and_then(|k| r.records.get(k)) {
                Some(rec) => (
                    format!("{:.10e}", rec.log_likelihood),
                    format!("{:.6}", rec.seconds),
                ),
                None => (String::new(), String::new()),
            };
            writeln!(
                csv,
                "{},{},{},{i},{:.8e},{:.4},{},{},{ll},{s}",
                r.noise,
                r.case.tag,
                r.lattice.len(),
                f.rmse,
                f.psnr_db,
                f.region_variance
                    .map_or(String::new(), |v| format!("{v:.8e}")),
                f.region_rmse.map_or(String::new(), |v| format!("{v:.8e}"))
            )?;
        }
    }
    crate::io::write_atomic(&out.join("rmse.csv"), csv.as_bytes())?;

    // Function-space errors of the final iterates, and contrast recovery
    // against noise per iteration.
    let mut fs = String::from(
        "noise,lattice,points,function_rmse,function_rmse_change,function_grid,smoothed_rmse,smoothed_rmse_change,smoothed_grid\n",
    );
    let mut crc =
        String::from("noise,lattice,iteration,contrast_recovery,background_relative_sd\n");
    for r in runs {
        let (plain, smooth) = r.function;
        writeln!(
            fs,
            "{},{},{},{:.8e},{:.3e},{:.6},{:.8e},{:.3e},{:.6}",
            r.noise,
            r.case.tag,
            r.lattice.len(),
            plain.value,
            plain.change,
            plain.grid_spacing,
            smooth.value,
            smooth.change,
            smooth.grid_spacing
        )?;
        for (i, c) in r.contrast.iter().enumerate() {
            writeln!(
                crc,
                "{},{},{},{:.6e},{:.6e}",
                r.noise,
                r.case.tag,
                i + 1,
                c.contrast_recovery,
                c.background_relative_sd
            )?;
        }
    }
    crate::io::write_atomic(&out.join("function_space.csv"), fs.as_bytes())?;
    crate::io::write_atomic(&out.join("contrast_noise.csv"), crc.as_bytes())?;
    plot_per_noise(
        out,
        runs,
        noise_sets,
        (
            "contrast-noise",
            "contrast recovery against background noise",
        ),
        ("background relative SD", "contrast recovery"),
        |r| {
            r.contrast
                .iter()
                .map(|c| (c.background_relative_sd, c.contrast_recovery))
                .collect()
        },
    )?;

    // Figure 6: RMSE curves, one plot per noise level.
    plot_per_noise(
        out,
        runs,
        noise_sets,
        ("rmse", "RMSE per iteration"),
        ("iteration", "RMSE"),
        |r| {
            r.figures
                .iter()
                .enumerate()
                .map(|(i, f)| (i as f64, f.rmse))
                .collect()
        },
    )?;

    // Figure 8: slices and profiles of every run, and of the truths (once,
    // with the first noise level's runs).
    let n = config.size;
    let first_level = noise_sets.first().map(|s| noise_name(s.0));
    for r in runs {
        let base = format!("{}-{}", r.case.tag, file_tag(&r.noise));
        let slice = picture::axial_slice(&r.lattice, &r.volume, SLICE_Z, n);
        let zoom = (512 / n).max(1);
        picture::write_grey_png(&out.join(format!("slice-{base}.png")), &slice, WINDOW, zoom)?;
        if r.case.kind == LatticeKind::Bcc {
            let native = native_slice(&r.lattice, &r.volume, SLICE_Z);
            picture::write_grey_png(
                &out.join(format!("slice-{base}-native.png")),
                &native,
                WINDOW,
                zoom,
            )?;
        }
        if first_level.as_ref() == Some(&r.noise) {
            let t = picture::axial_slice(&r.lattice, &r.truth, SLICE_Z, n);
            picture::write_grey_png(
                &out.join(format!("slice-truth-{}.png", r.case.tag)),
                &t,
                WINDOW,
                zoom,
            )?;
        }
    }
    for (psnr, _, _) in noise_sets {
        let name = noise_name(*psnr);
        let mut series = vec![Series {
            label: "truth".into(),
            points: profile(|p| Phantom::shepp_logan().density(p) as f32, n),
            colour: [0, 0, 0],
            markers: false,
        }];
        for (k, r) in runs.iter().filter(|r| r.noise == name).enumerate() {
            series.push(Series {
                label: r.case.label.to_string(),
                points: profile(|p| picture::sample_nn(&r.lattice, &r.volume, p), n),
                colour: PALETTE[k],
                markers: false,
            });
        }
        plot::write_plot(
            &out.join(format!("profile-{}.png", file_tag(&name))),
            &format!("profile at y = {PROFILE_Y}, z = {SLICE_Z}, {name}"),
            "x",
            "activity",
            &series,
        )?;
    }
    Ok(())
}

/// One plot per noise level, `FILE-NOISE.png` titled `TITLE, NOISE`, of
/// one series per lattice: `points` of each run of that noise level.
fn plot_per_noise(
    out: &std::path::Path,
    runs: &[Run],
    noise_sets: &[(Option<f64>, Vec<f64>, f64)],
    (file, title): (&str, &str),
    (x, y): (&str, &str),
    points: impl Fn(&Run) -> Vec<(f64, f64)>,
) -> Result<()> {
    for (psnr, _, _) in noise_sets {
        let name = noise_name(*psnr);
        let series: Vec<Series> = runs
            .iter()
            .filter(|r| r.noise == name)
            .enumerate()
            .map(|(k, r)| Series {
                label: r.case.label.to_string(),
                points: points(r),
                colour: PALETTE[k],
                markers: true,
            })
            .collect();
        plot::write_plot(
            &out.join(format!("{file}-{}.png", file_tag(&name))),
            &format!("{title}, {name}"),
            x,
            y,
            &series,
        )?;
    }
    Ok(())
}

/// The stored even BCC slice nearest to `z`, one texel per pixel (the
/// paper's "same pixel size" view).
fn native_slice(lattice: &Lattice, values: &[f32], z: f64) -> Plane {
    let [nx, ny, nz] = lattice.dims;
    let k = (((z - lattice.origin[2]) / (lattice.spacing / 2.0))
        .round()
        .max(0.0) as u32)
        .min(nz - 1)
        & !1;
    let mut data = Vec::with_capacity((nx * ny) as usize);
    for row in 0..ny {
        let j = ny - 1 - row;
        for i in 0..nx {
            data.push(values[lattice.index([i, j, k])]);
        }
    }
    Plane {
        width: nx,
        height: ny,
        data,
    }
}

/// A profile along x at (PROFILE_Y, SLICE_Z), four samples per CC pixel.
fn profile(f: impl Fn([f64; 3]) -> f32, n: u32) -> Vec<(f64, f64)> {
    let m = 4 * n;
    (0..m)
        .map(|i| {
            let x = -1.0 + 2.0 * (f64::from(i) + 0.5) / f64::from(m);
            (x, f64::from(f([x, PROFILE_Y, SLICE_Z])))
        })
        .collect()
}

fn file_tag(noise: &str) -> String {
    noise.to_lowercase().replace(' ', "-")
}

/// Small-spheres test: noiseless data, CC and BCC at equal density, MIP and
/// emission rendering of each. Returns a Markdown paragraph.
fn small_spheres(setup: &Setup, progress: &mut impl FnMut(&str, u32, u32)) -> Result<String> {
    let (config, geometry) = (setup.config, &setup.geometry);
    let pitch = 2.0 / f64::from(config.size);
    let phantom = Phantom::small_spheres(pitch);
    let data: Vec<f32> = phantom
        .project(geometry)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let mut text = format!(
        "{} spheres of radius 2 CC spacings, noiseless data, {} iterations:\n\n",
        phantom.ellipsoids.len(),
        config.iterations
    );
    let mut table = Table::new(&["lattice", "RMSE", "images"]);
    for case in &CASES[..2] {
        let lattice = Lattice::for_box(
            case.kind,
            2.0,
            2.0,
            case.kind.comparable_spacing(pitch, false),
        )?;
        let label = format!("small spheres {}", case.label);
        let run = reconstruct(setup, &phantom, lattice, &data, |d, t| {
            progress(&label, d, t)
        })?;
        let n = config.size;
        let zoom = (512 / n).max(1);
        let mip = picture::project_along_y(&run.lattice, &run.volume, n, true);
        let render = picture::project_along_y(&run.lattice, &run.volume, n, false);
        let (mip_name, render_name) = (
            format!("spheres-{}-mip.png", case.tag),
            format!("spheres-{}-render.png", case.tag),
        );
        picture::write_grey_png(&config.out.join(&mip_name), &mip, (0.0, 1.2), zoom)?;
        picture::write_grey_png(
            &config.out.join(&render_name),
            &render,
            picture::range(&render),
            zoom,
        )?;
        table.row(&[
            case.label.to_string(),
            format!("{:.5}", run.final_rmse()),
            format!("![MIP]({mip_name}) ![emission]({render_name})"),
        ]);
    }
    text.push_str(&table.finish());
    Ok(text)
}

fn verdict(ok: bool) -> &'static str {
    if ok {
        "supported"
    } else {
        "**not supported**"
    }
}

fn write_report(
    config: &ExperimentConfig,
    geometry: &ParallelBeam,
    dt: f64,
    runs: &[Run],
    noise_sets: &[(Option<f64>, Vec<f64>, f64)],
    spheres: Option<&str>,
) -> Result<PathBuf> {
    let mut md = String::new();
    writeln!(md, "# vkem experiment: NN-MLEM on CC and BCC\n")?;
    writeln!(
        md,
        "3D Shepp-Logan, {} angles over 360 degrees on a {} x {} detector (pitch {:.5} x {:.5}), \
         step {:.5}, {} MLEM iterations from a constant 1. RMSE is over every lattice point \
         against the phantom point-sampled on the same lattice; the region variance is over the \
         brain matter three CC spacings from every edge. Noise: Poisson(n p)/n with n set for the \
         target PSNR (seed {}).\n",
        geometry.angles.len(),
        geometry.nu,
        geometry.nv,
        geometry.pixel_size[0],
        geometry.pixel_size[1],
        dt,
        config.iterations,
        config.seed
    )?;
    writeln!(
        md,
        "Detector model: each datum simulated as the mean of {r} x {r} exact line integrals \
         over its pixel and modelled as the mean of {m} x {m} rays. Forward model: {f}.\n",
        r = config.data_rays,
        m = config.model_rays,
        f = match config.model {
            Model::Sampled => format!("the ray march with step {dt:.5} (the paper's)"),
            Model::Chord => "the exact chord of each ray through each Voronoi cell".to_string(),
        }
    )?;
    let mut table = Table::new(&[
        "noise",
        "realised PSNR",
        "lattice",
        "storage",
        "points",
        "RMSE final",
        "RMSE best",
        "region RMSE",
        "region variance",
        "s / iteration",
    ]);
    for r in runs {
        let realised = noise_sets
            .iter()
            .find(|(p, _, _)| noise_name(*p) == r.noise)
            .map_or(f64::NAN, |s| s.2);
        let secs = r.records.iter().map(|x| x.seconds).sum::<f64>() / r.records.len() as f64;
        table.row(&[
            r.noise.clone(),
            if realised.is_finite() {
                format!("{realised:.2} dB")
            } else {
                "-".into()
            },
            r.case.label.to_string(),
            format!("{:?}", r.lattice.dims),
            r.lattice.len().to_string(),
            format!("{:.5}", r.final_rmse()),
            format!("{:.5}", r.best_rmse()),
            format!("{:.5}", r.region_rmse()),
            format!("{:.3e}", r.variance()),
            format!("{secs:.3}"),
        ]);
    }
    md.push_str(&table.finish());
    writeln!(md, "\n## The paper's claims\n")?;
    let by = |noise: &str, tag: &str| runs.iter().find(|r| r.noise == noise && r.case.tag == tag);
    let levels: Vec<String> = noise_sets.iter().map(|(p, _, _)| noise_name(*p)).collect();
    let mut equal_better = true;
    let mut fewer_ok = true;
    let mut lines = String::new();
    for l in &levels {
        let (Some(cc), Some(be), Some(bf)) = (by(l, "cc"), by(l, "bcc-equal"), by(l, "bcc-fewer"))
        else {
            continue;
        };
        equal_better &= be.final_rmse() < cc.final_rmse();
        fewer_ok &= bf.final_rmse() <= cc.final_rmse();
        writeln!(
            lines,
            "- {l}: region RMSE CC {:.5}, BCC equal {:.5}, BCC -29% {:.5}",
            cc.region_rmse(),
            be.region_rmse(),
            bf.region_rmse()
        )?;
        writeln!(
            lines,
            "- {l}: final RMSE CC {:.5}, BCC equal {:.5} ({:+.1}%), BCC -29% {:.5} ({:+.1}%)",
            cc.final_rmse(),
            be.final_rmse(),
            100.0 * (be.final_rmse() / cc.final_rmse() - 1.0),
            bf.final_rmse(),
            100.0 * (bf.final_rmse() / cc.final_rmse() - 1.0)
        )?;
    }
    writeln!(
        md,
        "1. *BCC is more accurate than CC at every noise level*: {}.",
        verdict(equal_better)
    )?;
    writeln!(
        md,
        "2. *BCC with 29% fewer samples is still at least as accurate as CC*: {}.\n",
        verdict(fewer_ok)
    )?;
    md.push_str(&lines);
    let mut ratios = Vec::new();
    for l in levels.iter().filter(|l| l.as_str() != "noiseless") {
        if let (Some(cc), Some(be)) = (by(l, "cc"), by(l, "bcc-equal")) {
            ratios.push((l.clone(), be.variance() / cc.variance()));
        }
    }
    let lower = !ratios.is_empty() && ratios.iter().all(|(_, r)| *r < 1.0);
    writeln!(
        md,
        "\n3. *Lower noise variance on BCC (the paper saw about half)*: {}.\n",
        verdict(lower)
    )?;
    for (l, r) in &ratios {
        writeln!(md, "- {l}: variance BCC equal / CC = {r:.3}")?;
    }
    md.push_str(&metric_claims(runs, &levels)?);
    writeln!(
        md,
        "\nThese verdicts are what this run measured, at this size; nothing was tuned to agree. \
         With a detector of N rows for N CC slices, each detector row meets the interleaved BCC \
         slices (a/2 apart) at varying heights, so some BCC cells are cut only near their tips; \
         `--detector-rows` samples z more finely.\n"
    )?;
    writeln!(md, "## Pictures\n")?;
    writeln!(md, "RMSE per iteration (Figure 6): ")?;
    for l in &levels {
        write!(md, "![{l}](rmse-{}.png) ", file_tag(l))?;
    }
    writeln!(
        md,
        "\n\nSlices at z = {SLICE_Z} (window {:.2} to {:.2}), each lattice shown through its own \
         nearest-neighbour function on the CC display grid (same physical size); BCC also as its \
         stored even slice, one texel per pixel (`*-native.png`, same pixel size):\n",
        WINDOW.0, WINDOW.1
    )?;
    for r in runs {
        let base = format!("{}-{}", r.case.tag, file_tag(&r.noise));
        write!(md, "![{} {}](slice-{base}.png) ", r.case.label, r.noise)?;
    }
    writeln!(
        md,
        "\n\nTruths: ![CC](slice-truth-cc.png) ![BCC](slice-truth-bcc-equal.png)\n"
    )?;
    writeln!(
        md,
        "Profiles at y = {PROFILE_Y}, z = {SLICE_Z} (Figure 8, bottom row): "
    )?;
    for l in &levels {
        write!(md, "![{l}](profile-{}.png) ", file_tag(l))?;
    }
    if let Some(s) = spheres {
        writeln!(md, "\n\n## Small spheres\n\n{s}")?;
    }
    writeln!(
        md,
        "\nAll numbers per iteration are in `rmse.csv`; the function-space errors in \
         `function_space.csv`, the contrast recovery and noise per iteration in \
         `contrast_noise.csv` (plots `contrast-noise-*.png`)."
    )?;
    let path = config.out.join("report.md");
    crate::io::write_atomic(&path, md.as_bytes())?;
    Ok(path)
}

/// The background noise of a run's curve where it last passes contrast
/// recovery `c`, by linear interpolation between its iterates (early
/// MLEM iterates overshoot the contrast of a small region while they are
/// still blurred, so the last passage is the one at the resolution the
/// run ends at); `None` where it does not reach `c`.
fn noise_at_contrast(curve: &[ContrastNoise], c: f64) -> Option<f64> {
    if let Some(last) = curve.last().filter(|l| l.contrast_recovery == c) {
        return Some(last.background_relative_sd);
    }
    curve.windows(2).rev().find_map(|w| {
        let (a, b) = (w[0], w[1]);
        let (lo, hi) = (
            a.contrast_recovery.min(b.contrast_recovery),
            a.contrast_recovery.max(b.contrast_recovery),
        );
        (lo <= c && c <= hi && hi > lo).then(|| {
            let t = (c - a.contrast_recovery) / (b.contrast_recovery - a.contrast_recovery);
            a.background_relative_sd + t * (b.background_relative_sd - a.background_relative_sd)
        })
    })
}

/// The table of which claim each metric supports: per noise level, BCC
/// (equal density, and 29% fewer) against CC by whole-volume RMSE,
/// function-space RMSE, smoothed function-space RMSE and background noise
/// at equal contrast recovery; computed, never written by hand.
fn metric_claims(runs: &[Run], levels: &[String]) -> Result<String> {
    let mut md = String::new();
    writeln!(md, "\n### Each metric's verdict\n")?;
    writeln!(
        md,
        "The function-space RMSE judges each reconstruction as the function it stands for \
         (each point's value over its Voronoi cell) against the continuous phantom on one grid \
         of [-1, 1]^3 for every lattice (± its last refinement's change); the smoothed one \
         after both are convolved with a Gaussian of the CC spacing. Noise at equal contrast: \
         the background's relative SD where each curve of contrast recovery (ellipsoid 5, \
         +2% over the brain, shrunk to 70%) against background noise (the brain matter of \
         the variance) last passes the lowest final contrast recovery of the three (early \
         iterates overshoot a small region's contrast while still blurred).\n"
    )?;
    let mut table = Table::new(&[
        "noise",
        "lattice",
        "RMSE (points)",
        "function RMSE",
        "smoothed RMSE",
        "final CRC",
        "noise at equal CRC",
    ]);
    let mut verdicts = Table::new(&[
        "noise",
        "metric",
        "BCC equal better than CC",
        "BCC -29% at least as good as CC",
    ]);
    for l in levels {
        let of = |tag: &str| runs.iter().find(|r| &r.noise == l && r.case.tag == tag);
        let (Some(cc), Some(be), Some(bf)) = (of("cc"), of("bcc-equal"), of("bcc-fewer")) else {
            continue;
        };
        // The lowest final contrast recovery of the three: each curve
        // passes it on its way there.
        let reach = |r: &Run| r.contrast.last().map_or(f64::NAN, |c| c.contrast_recovery);
        let common = reach(cc).min(reach(be)).min(reach(bf));
        let noise = |r: &Run| noise_at_contrast(&r.contrast, common);
        for r in [cc, be, bf] {
            let last = r.contrast.last();
            table.row(&[
                l.clone(),
                r.case.label.to_string(),
                format!("{:.5}", r.final_rmse()),
                format!(
                    "{:.5} ± {:.1}%",
                    r.function.0.value,
                    100.0 * r.function.0.change
                ),
                format!(
                    "{:.5} ± {:.1}%",
                    r.function.1.value,
                    100.0 * r.function.1.change
                ),
                last.map_or("-".into(), |c| format!("{:.3}", c.contrast_recovery)),
                noise(r).map_or("-".into(), |v| format!("{v:.4} at CRC {common:.3}")),
            ]);
        }
        let says = |better: Option<bool>| match better {
            Some(true) => "yes",
            Some(false) => "no",
            None => "-",
        };
        let compare = |a: Option<f64>, b: Option<f64>, strict: bool| match (a, b) {
            (Some(a), Some(b)) if a.is_finite() && b.is_finite() => {
                Some(if strict { a < b } else { a <= b })
            }
            _ => None,
        };
        for (metric, value) in [
            (
                "RMSE (points)",
                &(|r: &Run| Some(r.final_rmse())) as &dyn Fn(&Run) -> Option<f64>,
            ),
            ("function RMSE", &|r: &Run| Some(r.function.0.value)),
            ("smoothed RMSE", &|r: &Run| Some(r.function.1.value)),
            ("noise at equal CRC", &|r: &Run| noise(r)),
        ] {
            verdicts.row(&[
                l.clone(),
                metric.to_string(),
                says(compare(value(be), value(cc), true)).to_string(),
                says(compare(value(bf), value(cc), false)).to_string(),
            ]);
        }
    }
    md.push_str(&table.finish());
    md.push('\n');
    md.push_str(&verdicts.finish());
    Ok(md)
}
