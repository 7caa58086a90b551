//! The `vkem` command line: `info`, `reconstruct`, `simulate`, `render`,
//! `experiment`, `bench` and `demo` (the built-in default job).

use anyhow::{bail, ensure, Result};
use clap::{Args, Parser, Subcommand};
use std::io::{IsTerminal, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use vkem::engine::{Engine, EngineOptions, MlemSettings};
use vkem::geometry::{ParallelBeam, Sampling};
use vkem::lattice::{Lattice, LatticeKind};
use vkem::mlem::IterationRecord;
use vkem::phantom::Phantom;
use vkem::vk::{choose_adapter, list_adapters, Device, DeviceOptions};

#[derive(Parser)]
#[command(
    name = "vkem",
    version,
    about = "MLEM emission tomography on CC and BCC lattices, on Vulkan"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the Vulkan devices, the one vkem would choose, and the limits that matter.
    Info(DeviceArgs),
    /// Reconstruct a volume from a projection stack (NAME.raw + NAME.json).
    Reconstruct(ReconstructArgs),
    /// The built-in default job: a small version of `experiment` (about two
    /// minutes on lavapipe), report and pictures in one folder.
    Demo(DemoArgs),
    /// Reproduce the paper's nearest-neighbour experiments (Section 5):
    /// CC against BCC, three noise levels, report, tables and pictures.
    Experiment(ExperimentArgs),
    /// Simulate projections of a phantom (exact line integrals, optional
    /// Poisson noise) and, optionally, its ground truth on a lattice.
    Simulate(SimulateArgs),
    /// Pictures of a volume: the axial slice, a maximum-intensity projection
    /// and an emission rendering, as PNG (BCC shown through its
    /// nearest-neighbour function on a CC display grid).
    Render(RenderArgs),
    /// Run time against error for every projector pair (lattice, forward
    /// kernel, matched or voxel-driven back-projector, step, noise level).
    Bench(BenchArgs),
}

#[derive(Args)]
struct BenchArgs {
    /// Folder for bench.csv, bench.md and bench.png.
    #[arg(long, default_value = "vkem-bench")]
    out: PathBuf,
    /// CC lattice N^3 and N x N detector (BCC at equal density).
    #[arg(long, default_value_t = 24)]
    size: u32,
    #[arg(long, default_value_t = 48)]
    angles: u32,
    #[arg(long, default_value_t = 10)]
    iterations: u32,
    /// Steps as fractions of the pixel pitch.
    #[arg(long, value_delimiter = ',', default_values_t = [0.5])]
    steps: Vec<f64>,
    /// Target PSNRs of noisy sets; the noiseless set always runs.
    #[arg(long, value_delimiter = ',', default_values_t = [32.9])]
    psnr: Vec<f64>,
    /// Lattices.
    #[arg(long, value_delimiter = ',', default_values_t = ["cc".to_string(), "bcc".to_string()])]
    lattices: Vec<String>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    device: DeviceArgs,
}

#[derive(Args)]
struct RenderArgs {
    /// Volume: NAME, or NAME with its data or sidecar extension.
    volume: PathBuf,
    /// Output prefix: PREFIX-slice.png, PREFIX-mip.png, PREFIX-render.png.
    #[arg(short, long)]
    output: PathBuf,
    /// Display pixels across x.
    #[arg(long, default_value_t = 256)]
    pixels: u32,
    /// Height z of the slice (world units).
    #[arg(long, default_value_t = 0.0)]
    z: f64,
    /// Grey window "black,white" of the slice and the MIP; default: the value range.
    #[arg(long, value_delimiter = ',')]
    window: Option<Vec<f32>>,
}

#[derive(Args)]
struct SimulateArgs {
    /// Output projection stack (NAME.raw + NAME.json).
    #[arg(short, long)]
    output: PathBuf,
    /// `shepp-logan`, `small-spheres` (radius 2 pixel pitches) or a phantom
    /// file (one ellipsoid per line: a b c x0 y0 z0 phi rho).
    #[arg(long, default_value = "shepp-logan")]
    phantom: String,
    /// Number of angles, evenly over 360 degrees.
    #[arg(long, default_value_t = 256)]
    angles: u32,
    /// Explicit angles in degrees (replaces --angles).
    #[arg(long, value_delimiter = ',')]
    angle_list: Option<Vec<f64>>,
    /// Detector "Nu,Nv".
    #[arg(long, value_delimiter = ',', default_values_t = [128, 128])]
    detector: Vec<u32>,
    /// Pixel pitch "du,dv". Default: the detector spans [-1, 1] in u, square pixels.
    #[arg(long, value_delimiter = ',')]
    pixel_size: Option<Vec<f64>>,
    /// Centre offset "u,v".
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.0])]
    center_offset: Vec<f64>,
    /// Each datum is the mean of r x r rays through its pixel.
    #[arg(long, default_value_t = 1)]
    rays_per_pixel: u32,
    /// Poisson noise with count scale n: datum = Poisson(n p) / n.
    #[arg(long, conflicts_with = "psnr")]
    counts: Option<f64>,
    /// Poisson noise at this PSNR in dB (the paper: 32.9 and 22.9).
    #[arg(long)]
    psnr: Option<f64>,
    /// Seed of the noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write the phantom point-sampled on a lattice to this volume.
    #[arg(long)]
    truth: Option<PathBuf>,
    #[command(flatten)]
    lattice: LatticeArgs,
}

#[derive(Args, Clone)]
struct DeviceArgs {
    /// Device index (see `vkem info`) or part of its name.
    #[arg(long)]
    device: Option<String>,
    /// Enable the Vulkan validation layer; its errors fail the run.
    #[arg(long)]
    validate: bool,
}

#[derive(Args, Clone)]
struct LatticeArgs {
    /// Lattice of the reconstruction.
    #[arg(long, default_value = "cc", value_parser = ["cc", "bcc"])]
    lattice: String,
    /// Lattice spacing (h for CC, cubic cell side a for BCC). Default: CC at the
    /// pixel pitch; BCC at equal sample density, a = 2^(1/3) h.
    #[arg(long)]
    spacing: Option<f64>,
    /// BCC with 29% fewer samples than CC (a = sqrt(2) h) instead of equal density.
    #[arg(long)]
    bcc_fewer: bool,
    /// Storage shape "Nz,Ny,Nx" (BCC: Nz counts interleaved slices). Default:
    /// the box the detector sees, Nu du wide and Nv dv high.
    #[arg(long, value_delimiter = ',')]
    shape: Option<Vec<u32>>,
}

#[derive(Args)]
struct ReconstructArgs {
    /// Projection stack: NAME, NAME.raw or NAME.json.
    projections: PathBuf,
    /// Output volume (NAME.raw + NAME.json are written).
    #[arg(short, long)]
    output: PathBuf,
    /// Set negative projection values to 0 (counted, and recorded in the
    /// output's sidecar) instead of refusing the file.
    #[arg(long)]
    clamp_negative: bool,
    #[command(flatten)]
    lattice: LatticeArgs,
    /// Step along each ray (world units). Default: half the pixel pitch.
    #[arg(long)]
    step: Option<f64>,
    /// Forward projector's kernel: nn (the discrete EM model); on CC
    /// trilinear, cubic (B-spline) or cubic-prefiltered; on BCC linear-box,
    /// quintic-box or quintic-box-prefiltered.
    #[arg(long, default_value = "nn")]
    forward: String,
    /// Back-projector: matched (the exact transpose of the forward kernel,
    /// by gather) or voxel (unmatched, voxel-driven bilinear).
    #[arg(long, default_value = "matched")]
    back: String,
    /// Each datum is modelled as the mean of r x r rays through its pixel.
    #[arg(long, default_value_t = 1)]
    rays_per_pixel: u32,
    /// Start: a positive number, `matched` for the constant whose
    /// projection has the data's total counts, or a volume file on the
    /// reconstruction's lattice (finite, non-negative, not all zero; its
    /// zeros stay zero).
    #[arg(long, default_value = "1", allow_hyphen_values = true)]
    initial: String,
    /// MLEM iterations.
    #[arg(long, default_value_t = 20)]
    iterations: u32,
    /// Iterations recorded into one command buffer per submit.
    #[arg(long, default_value_t = 8)]
    iterations_per_submit: u32,
    /// Per-iteration log (CSV). Default: OUTPUT.log.csv.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Ground truth on the reconstruction's lattice (a volume file): adds
    /// RMSE and PSNR per iteration to the log.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Homogeneous region for the noise variance: `shepp-logan-brain` (brain
    /// matter, 3 spacings from every edge) or a mask volume (non-zero inside)
    /// on the reconstruction's lattice. Needs --truth.
    #[arg(long, requires = "truth")]
    region: Option<String>,
    #[command(flatten)]
    device: DeviceArgs,
}

#[derive(Args)]
struct ExperimentArgs {
    /// Folder for the report, tables and pictures.
    #[arg(long, default_value = "vkem-experiment")]
    out: PathBuf,
    /// CC lattice N^3 on [-1, 1]^3 and an N x N detector.
    #[arg(long, default_value_t = 128)]
    size: u32,
    /// Angles over 360 degrees.
    #[arg(long, default_value_t = 256)]
    angles: u32,
    /// Detector rows (default: N, the paper's square detector).
    #[arg(long)]
    detector_rows: Option<u32>,
    #[arg(long, default_value_t = 30)]
    iterations: u32,
    /// Target PSNRs (dB) of the noisy sets; the noiseless set always runs.
    #[arg(long, value_delimiter = ',', default_values_t = [32.9, 22.9])]
    psnr: Vec<f64>,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Skip the small-spheres test.
    #[arg(long)]
    no_spheres: bool,
    #[command(flatten)]
    device: DeviceArgs,
}

#[derive(Args)]
struct DemoArgs {
    /// Folder for the results.
    #[arg(long, default_value = "vkem-demo")]
    out: PathBuf,
    #[command(flatten)]
    device: DeviceArgs,
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = vkem::interrupt::install() {
        eprintln!("vkem: warning: Ctrl-C will end the process at once: {e:#}");
    }
    let result = match cli.command {
        Command::Info(a) => info(&a),
        Command::Reconstruct(a) => reconstruct(&a),
        Command::Demo(a) => demo(&a),
        Command::Experiment(a) => experiment(&a),
        Command::Simulate(a) => simulate(&a),
        Command::Render(a) => render(&a),
        Command::Bench(a) => bench(&a),
    };
    if let Err(e) = result {
        eprintln!("vkem: error: {e:#}");
        std::process::exit(if vkem::interrupt::requested() { 130 } else { 1 });
    }
}

fn open_device(args: &DeviceArgs) -> Result<Arc<Device>> {
    Device::new(&DeviceOptions {
        selector: args.device.clone(),
        validation: args.validate,
        ..Default::default()
    })
}

fn check_validation(device: &Device) -> Result<()> {
    let errors = device.validation_errors();
    if !errors.is_empty() {
        bail!(
            "the validation layer reported {} error(s); the first: {}",
            errors.len(),
            errors[0]
        );
    }
    Ok(())
}

fn info(args: &DeviceArgs) -> Result<()> {
    let list = list_adapters()?;
    let chosen = choose_adapter(&list, args.device.as_deref())?;
    for a in &list {
        let mark = if a.index == chosen { "*" } else { " " };
        let l = &a.limits;
        println!(
            "{mark} {}: {} ({}), Vulkan {}.{}.{}",
            a.index,
            a.name,
            a.type_name(),
            ash::vk::api_version_major(a.api_version),
            ash::vk::api_version_minor(a.api_version),
            ash::vk::api_version_patch(a.api_version)
        );
        println!(
            "      maxImageDimension3D {}, maxStorageBufferRange {} MiB, device-local heap {} MiB",
            l.max_image_dimension3_d,
            l.max_storage_buffer_range >> 20,
            a.heap_bytes >> 20
        );
        println!(
            "      maxComputeWorkGroupCount {:?}, maxComputeWorkGroupInvocations {}, push constants {} B, timestamps {}",
            l.max_compute_work_group_count,
            l.max_compute_work_group_invocations,
            l.max_push_constants_size,
            if l.timestamp_compute_and_graphics == ash::vk::TRUE { "yes" } else { "no" }
        );
    }
    println!("(* = the device vkem uses; choose another with --device INDEX or --device NAME)");
    Ok(())
}

/// The lattice for a detector: explicit shape and spacing, or the default box.
fn choose_lattice(args: &LatticeArgs, geometry: &ParallelBeam) -> Result<Lattice> {
    let kind = LatticeKind::parse(&args.lattice)?;
    let pitch = geometry.pixel_size[0];
    let spacing = match args.spacing {
        Some(s) => {
            ensure!(s.is_finite() && s > 0.0, "--spacing {s}: must be positive");
            s
        }
        None => kind.comparable_spacing(pitch, args.bcc_fewer),
    };
    match &args.shape {
        Some(s) => {
            count("--shape", s, 3)?;
            Lattice::centred(kind, [s[2], s[1], s[0]], spacing)
        }
        None => {
            let (w, h) = geometry.extent();
            Lattice::for_box(kind, w, h, spacing)
        }
    }
}

fn step(step: Option<f64>, geometry: &ParallelBeam) -> Result<f64> {
    let dt = step.unwrap_or(geometry.pixel_size[0] / 2.0);
    ensure!(dt.is_finite() && dt > 0.0, "--step {dt}: must be positive");
    Ok(dt)
}

/// A progress line on stderr, only when it is a terminal.
fn progress(label: &str) -> impl FnMut(u32, u32) + '_ {
    let tty = std::io::stderr().is_terminal();
    move |done, total| {
        if tty {
            eprint!("\r{label}: iteration {done}/{total}");
            if done == total {
                eprintln!();
            }
            let _ = std::io::stderr().flush();
        }
    }
}

fn write_log(path: &Path, records: &[IterationRecord]) -> Result<()> {
    let mut text = String::from(IterationRecord::CSV_HEADER);
    text.push('\n');
    for r in records {
        text.push_str(&r.csv_row());
        text.push('\n');
    }
    vkem::io::write_atomic(path, text.as_bytes())
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// The start of a reconstruction.
enum Start {
    Constant(f32),
    Volume(Vec<f32>),
}

fn reconstruct(args: &ReconstructArgs) -> Result<()> {
    ensure!(args.iterations > 0, "--iterations must be at least 1");
    let negatives = if args.clamp_negative {
        vkem::io::NegativeData::Clamp
    } else {
        vkem::io::NegativeData::Reject
    };
    let (geometry, data, clamped) = vkem::io::read_projections_with(&args.projections, negatives)?;
    if clamped > 0 {
        println!(
            "{}: {clamped} negative values set to 0 (--clamp-negative)",
            args.projections.display()
        );
    }
    let inputs = vkem::io::input_paths(&args.projections)?;
    let outputs = vkem::io::output_paths(&args.output);
    for o in [&outputs.0, &outputs.1] {
        for i in [&inputs.0, &inputs.1] {
            ensure!(
                !same_file(o, i) && o != i,
                "output {} would overwrite the input {}",
                o.display(),
                i.display()
            );
        }
    }
    let lattice = choose_lattice(&args.lattice, &geometry)?;
    let dt = step(args.step, &geometry)?;
    let kernel = vkem::kernel::Kernel::parse(&args.forward, lattice.kind)
        .map_err(|e| anyhow::anyhow!("--forward: {e}"))?;
    let back = vkem::kernel::BackProjector::parse(&args.back)
        .map_err(|e| anyhow::anyhow!("--back: {e}"))?;
    let sampling = Sampling::with_kernel(geometry, lattice.clone(), dt, kernel)?
        .with_rays_per_pixel(args.rays_per_pixel)
        .map_err(|e| anyhow::anyhow!("--rays-per-pixel: {e}"))?;
    let device = open_device(&args.device)?;
    println!(
        "device: {}; lattice {} {:?} (spacing {:.6}), {} angles of {} x {}, step {:.6}",
        device.info.name,
        lattice.kind.name(),
        lattice.dims,
        lattice.spacing,
        sampling.geometry.angles.len(),
        sampling.geometry.nu,
        sampling.geometry.nv,
        dt
    );
    let settings = MlemSettings {
        iterations: args.iterations,
        iterations_per_submit: args.iterations_per_submit.max(1),
        ..Default::default()
    };
    let truth = match &args.truth {
        Some(path) => Some(vkem::io::read_volume_on(path, &lattice, "--truth")?),
        None => None,
    };
    let region = match args.region.as_deref() {
        Some("shepp-logan-brain") => {
            Some(Phantom::shepp_logan_brain(&lattice, 3.0 * lattice.spacing))
        }
        Some(path) => Some(vkem::io::read_volume_on(
            Path::new(path),
            &lattice,
            "--region",
        )?),
        None => None,
    };
    let options = EngineOptions {
        iterations_per_submit: settings.iterations_per_submit,
        figures_of_merit: truth.is_some(),
        back_projector: back,
    };
    let mut engine = Engine::with_options(&device, sampling, options)?;
    if let Some(t) = &truth {
        engine.set_truth(t, region.as_deref())?;
    }
    let start = match args.initial.as_str() {
        "matched" => Start::Constant(engine.count_matched_start(&data)?),
        v => match v.parse::<f32>() {
            Ok(x) if x.is_finite() && x > 0.0 => Start::Constant(x),
            Ok(_) => bail!("--initial {v:?}: a start value must be positive and finite"),
            Err(_)
                if Path::new(v).exists() || vkem::io::sibling(Path::new(v), ".json").exists() =>
            {
                Start::Volume(vkem::io::read_volume_on(
                    Path::new(v),
                    &lattice,
                    "--initial",
                )?)
            }
            Err(_) => bail!(
                "--initial {v:?}: expected a positive number, \"matched\" or a volume file \
                 (no such file)"
            ),
        },
    };
    let result = match &start {
        Start::Constant(initial) => {
            let settings = MlemSettings {
                initial: *initial,
                ..settings
            };
            engine.reconstruct(&data, &settings, progress("reconstruct"))?
        }
        Start::Volume(v) => {
            let zeros = v.iter().filter(|&&x| x == 0.0).count();
            if zeros > 0 {
                println!(
                    "--initial {}: {zeros} start values are 0 and stay 0",
                    args.initial
                );
            }
            engine.reconstruct_from(&data, v, &settings, progress("reconstruct"))?
        }
    };
    let initial = match start {
        Start::Constant(x) => serde_json::json!(x),
        Start::Volume(_) => serde_json::json!(args.initial),
    };
    drop(engine);
    check_validation(&device)?;
    let log = args
        .log
        .clone()
        .unwrap_or_else(|| vkem::io::sibling(&args.output, ".log.csv"));
    let extra = serde_json::json!({
        "iterations": args.iterations,
        "step": dt,
        "initial": initial,
        "forward": kernel.name(),
        "rays_per_pixel": args.rays_per_pixel,
        "back": back.name(),
        "negative_values_clamped": clamped,
        "projections": args.projections.display().to_string(),
        "device": device.info.name,
    });
    let (raw, json) = vkem::io::write_volume(
        &args.output,
        &lattice,
        &result.volume,
        &format!(
            "MLEM reconstruction ({} forward, {} back-projection)",
            kernel.name(),
            back.name()
        ),
        Some(extra),
    )?;
    write_log(&log, &result.records)?;
    let last = result.records.last().expect("at least one iteration");
    let total: f64 = result.records.iter().map(|r| r.seconds).sum();
    println!(
        "{} iterations in {:.3} s on the device; log-likelihood {:.6e} -> {:.6e}",
        args.iterations, total, result.initial_log_likelihood, last.log_likelihood
    );
    if let Some(f) = last.figures {
        let variance = f.region_variance.map_or(String::new(), |v| {
            format!(", variance in the region {v:.4e}")
        });
        println!(
            "against the truth: RMSE {:.5e}, PSNR {:.2} dB{variance}",
            f.rmse, f.psnr_db
        );
    }
    println!(
        "wrote {}, {} and {}",
        raw.display(),
        json.display(),
        log.display()
    );
    Ok(())
}

fn demo(args: &DemoArgs) -> Result<()> {
    let config = vkem::experiment::ExperimentConfig {
        size: 40,
        angles: 80,
        iterations: 20,
        ..vkem::experiment::ExperimentConfig::paper(args.out.clone())
    };
    println!(
        "vkem demo: the paper's nearest-neighbour experiment at a small size \
         (CC {}^3, {} angles of {} x {}, {} iterations; `vkem experiment` runs it at full size)",
        config.size, config.angles, config.size, config.size, config.iterations
    );
    run_experiment(&args.device, &config)
}

fn experiment(args: &ExperimentArgs) -> Result<()> {
    let config = vkem::experiment::ExperimentConfig {
        size: args.size,
        angles: args.angles,
        detector_rows: args.detector_rows,
        iterations: args.iterations,
        noise_psnr: args.psnr.clone(),
        seed: args.seed,
        small_spheres: !args.no_spheres,
        out: args.out.clone(),
    };
    run_experiment(&args.device, &config)
}

fn run_experiment(
    device_args: &DeviceArgs,
    config: &vkem::experiment::ExperimentConfig,
) -> Result<()> {
    let device = open_device(device_args)?;
    println!("device: {}", device.info.name);
    let started = std::time::Instant::now();
    let tty = std::io::stderr().is_terminal();
    let report = vkem::experiment::run(&device, config, |label, done, total| {
        if tty {
            let width = 30;
            let filled = (done * width / total.max(1)) as usize;
            eprint!(
                "\r{label:<28} [{}{}] {done}/{total}",
                "#".repeat(filled),
                " ".repeat(width as usize - filled)
            );
            if done == total {
                eprintln!();
            }
        }
    })?;
    check_validation(&device)?;
    let text = std::fs::read_to_string(&report)?;
    // Echo the claims section: the report's point.
    if let Some(i) = text.find("## The paper's claims") {
        let end = text[i..].find("## Pictures").map_or(text.len(), |e| i + e);
        println!("{}", text[i..end].trim_end());
    }
    println!(
        "\nfinished in {:.0} s; report, tables (rmse.csv) and pictures (PNG) in {}; open {}",
        started.elapsed().as_secs_f64(),
        config.out.display(),
        report.display()
    );
    Ok(())
}

/// Checks that a comma-separated option has `n` values.
fn count(name: &str, values: &[impl std::fmt::Debug], n: usize) -> Result<()> {
    ensure!(
        values.len() == n,
        "{name} takes {n} comma-separated values, got {values:?}"
    );
    Ok(())
}

fn simulate(args: &SimulateArgs) -> Result<()> {
    count("--detector", &args.detector, 2)?;
    count("--center-offset", &args.center_offset, 2)?;
    if let Some(p) = &args.pixel_size {
        count("--pixel-size", p, 2)?;
    }
    let nu = args.detector[0];
    let nv = args.detector[1];
    ensure!(
        nu > 0 && nv > 0,
        "--detector {nu},{nv}: both must be positive"
    );
    let pixel_size = match &args.pixel_size {
        Some(p) => [p[0], p[1]],
        None => [2.0 / f64::from(nu), 2.0 / f64::from(nu)],
    };
    let angles = match &args.angle_list {
        Some(list) => list.iter().map(|d| d.to_radians()).collect(),
        None => {
            ensure!(args.angles > 0, "--angles must be at least 1");
            ParallelBeam::full_circle(args.angles)
        }
    };
    let geometry = ParallelBeam {
        angles,
        nu,
        nv,
        pixel_size,
        center_offset: [args.center_offset[0], args.center_offset[1]],
    };
    geometry.validate()?;
    ensure!(
        (1..=64).contains(&args.rays_per_pixel),
        "--rays-per-pixel {}: must be 1 to 64",
        args.rays_per_pixel
    );
    let phantom = Phantom::from_name(&args.phantom, pixel_size[0])?;
    let clean = phantom.project_supersampled(&geometry, args.rays_per_pixel);
    let mut extra = serde_json::json!({
        "phantom": args.phantom,
        "ellipsoids": phantom.ellipsoids.len(),
        "rays_per_pixel": args.rays_per_pixel,
    });
    let data = match (args.counts, args.psnr) {
        (Some(n), _) => {
            let noisy = vkem::simulate::poisson_noise(&clean, n, args.seed)?;
            let realised = vkem::simulate::psnr(&clean, &noisy);
            extra["noise"] = serde_json::json!({"model": "Poisson(n p)/n", "n": n, "seed": args.seed, "psnr_db": realised});
            println!("Poisson noise at n = {n:.4e}: PSNR {realised:.2} dB");
            noisy
        }
        (None, Some(db)) => {
            let (n, noisy, realised) = vkem::simulate::noise_for_psnr(&clean, db, args.seed)?;
            extra["noise"] = serde_json::json!({"model": "Poisson(n p)/n", "n": n, "seed": args.seed, "psnr_db": realised, "target_psnr_db": db});
            println!("Poisson noise for {db} dB: n = {n:.4e}, realised PSNR {realised:.3} dB");
            noisy
        }
        (None, None) => clean,
    };
    let data32: Vec<f32> = data.iter().map(|&v| v as f32).collect();
    let (raw, json) = vkem::io::write_projections(
        &args.output,
        &geometry,
        &data32,
        &format!("simulated projections of {}", args.phantom),
        Some(extra),
    )?;
    println!(
        "wrote {} angles of {nu} x {nv} to {} and {}",
        geometry.angles.len(),
        raw.display(),
        json.display()
    );
    if let Some(truth) = &args.truth {
        let lattice = choose_lattice(&args.lattice, &geometry)?;
        let values: Vec<f32> = phantom.sample(&lattice).iter().map(|&v| v as f32).collect();
        let (raw, json) = vkem::io::write_volume(
            truth,
            &lattice,
            &values,
            &format!(
                "{} point-sampled on the {} lattice",
                args.phantom,
                lattice.kind.name()
            ),
            Some(serde_json::json!({"phantom": args.phantom})),
        )?;
        println!(
            "wrote the ground truth on {} {:?} to {} and {}",
            lattice.kind.name(),
            lattice.dims,
            raw.display(),
            json.display()
        );
    }
    Ok(())
}

fn render(args: &RenderArgs) -> Result<()> {
    use vkem::picture;
    ensure!(
        (8..=4096).contains(&args.pixels),
        "--pixels {}: must be 8 to 4096",
        args.pixels
    );
    let (lattice, values) = vkem::io::read_volume(&args.volume)?;
    let window = match &args.window {
        Some(w) => {
            count("--window", w, 2)?;
            ensure!(
                w[1] > w[0],
                "--window {},{}: white must exceed black",
                w[0],
                w[1]
            );
            Some((w[0], w[1]))
        }
        None => None,
    };
    let out = |what: &str| vkem::io::sibling(&args.output, &format!("-{what}.png"));
    let slice = picture::axial_slice(&lattice, &values, args.z, args.pixels);
    let mip = picture::project_along_y(&lattice, &values, args.pixels, true);
    let emission = picture::project_along_y(&lattice, &values, args.pixels, false);
    picture::write_grey_png(
        &out("slice"),
        &slice,
        window.unwrap_or(picture::range(&slice)),
        1,
    )?;
    picture::write_grey_png(&out("mip"), &mip, window.unwrap_or(picture::range(&mip)), 1)?;
    picture::write_grey_png(&out("render"), &emission, picture::range(&emission), 1)?;
    println!(
        "wrote {}, {} and {} ({} lattice {:?} shown through its nearest-neighbour function)",
        out("slice").display(),
        out("mip").display(),
        out("render").display(),
        lattice.kind.name(),
        lattice.dims
    );
    Ok(())
}

fn bench(args: &BenchArgs) -> Result<()> {
    let lattices = args
        .lattices
        .iter()
        .map(|l| LatticeKind::parse(l))
        .collect::<Result<Vec<_>>>()?;
    let mut noise = vec![None];
    noise.extend(args.psnr.iter().map(|&d| Some(d)));
    let config = vkem::bench::BenchConfig {
        size: args.size,
        angles: args.angles,
        iterations: args.iterations,
        steps: args.steps.clone(),
        noise,
        lattices,
        seed: args.seed,
        out: args.out.clone(),
    };
    let device = open_device(&args.device)?;
    println!("device: {}", device.info.name);
    let tty = std::io::stderr().is_terminal();
    let rows = vkem::bench::run(&device, &config, |label| {
        if tty {
            eprint!("\r{label:<60}");
            let _ = std::io::stderr().flush();
        }
    })?;
    if tty {
        eprintln!();
    }
    check_validation(&device)?;
    println!(
        "{:<5} {:<11} {:<8} {:>5} {:>10} {:>9} {:>9} {:>10} {:>10} {:>9}",
        "lat", "kernel", "back", "step", "noise", "s/iter", "total s", "RMSE", "best", "mismatch"
    );
    for r in &rows {
        println!(
            "{:<5} {:<11} {:<8} {:>5} {:>10} {:>9.4} {:>9.3} {:>10.5} {:>10.5} {:>9.2e}{}",
            r.lattice.name(),
            r.kernel.name(),
            r.back.name(),
            r.step,
            r.noise
                .map_or("noiseless".to_string(), |d| format!("{d} dB")),
            r.seconds_per_iteration,
            r.total_seconds,
            r.final_rmse,
            r.best_rmse,
            r.mismatch,
            if r.likelihood_fell {
                "  (log-likelihood fell)"
            } else {
                ""
            }
        );
    }
    println!(
        "wrote bench.csv, bench.md, bench.png and figure5.png to {}",
        args.out.display()
    );
    Ok(())
}
