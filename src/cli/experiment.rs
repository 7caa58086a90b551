//! `vkem experiment` and `vkem demo` (the built-in default job): the
//! paper's nearest-neighbour experiment, report and pictures in one folder.

use super::{check_validation, open_device, DeviceArgs};
use crate::model::prior::PriorKind;
use anyhow::Result;
use clap::Args;
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Args)]
pub struct ExperimentArgs {
    /// Folder for the report, tables and pictures.
    #[arg(long, default_value = "vkem-experiment")]
    pub out: PathBuf,
    /// CC lattice N^3 on [-1, 1]^3 and an N x N detector.
    #[arg(long, default_value_t = 128)]
    pub size: u32,
    /// Angles over 360 degrees.
    #[arg(long, default_value_t = 256)]
    pub angles: u32,
    /// Detector rows (default: N, the paper's square detector; 2N puts
    /// rows at half the pitch).
    #[arg(long)]
    pub detector_rows: Option<u32>,
    /// Detector pixels that integrate over their area: each datum is
    /// simulated as the mean of r x r exact line integrals over its pixel.
    #[arg(long, default_value_t = 1)]
    pub data_rays: u32,
    /// Each datum modelled as the mean of r' x r' rays through its pixel
    /// (the reconstruction's `--rays-per-pixel`).
    #[arg(long, default_value_t = 1)]
    pub model_rays: u32,
    /// Forward model: sampled (the paper's ray march, step half the pitch)
    /// or chord (the exact chord of each ray through each Voronoi cell:
    /// the discrete model the march approaches, and cheaper on BCC).
    #[arg(long, default_value = "sampled", value_parser = ["sampled", "chord"])]
    pub model: String,
    #[arg(long, default_value_t = 30)]
    pub iterations: u32,
    /// Target PSNRs (dB) of the noisy sets (`--psnr` with no value: none).
    #[arg(long, value_delimiter = ',', num_args = 0.., default_values_t = [32.9, 22.9])]
    pub psnr: Vec<f64>,
    /// Leave out the noiseless set. Each set's data and noise do not depend
    /// on the others, so a long experiment can run one level per call.
    #[arg(long)]
    pub no_noiseless: bool,
    /// The finest grid of the function-space errors, in cubes over
    /// [-1, 1]^3 (default: (4N)^3, at least 2^24; about 1 s per 10^7 cubes
    /// and run, and 8 bytes per cube while it runs).
    #[arg(long)]
    pub function_grid_cubes: Option<usize>,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Skip the small-spheres test (run with Shepp-Logan only).
    #[arg(long)]
    pub no_spheres: bool,
    /// The object: `shepp-logan` (the paper's), `blobs` (five Gaussian
    /// blobs), `blobs:FILE`, `marschner-lobb` (the windowed band-limited
    /// test signal) or an ellipsoid file. Any other than Shepp-Logan has no
    /// flat background: its noise is measured against the noiseless
    /// reconstruction, so keep the noiseless set.
    #[arg(long, default_value = "shepp-logan")]
    pub phantom: String,
    /// MAP as well: one-step-late EM with this prior, each --beta its own
    /// reconstruction (the verdicts then add MAP along the sweep at matched
    /// contrast recovery).
    #[arg(long, value_parser = ["quadratic", "rdp"], requires = "beta")]
    pub prior: Option<String>,
    /// The betas of the MAP sweep (comma separated).
    #[arg(long, value_delimiter = ',', num_args = 1.., requires = "prior")]
    pub beta: Vec<f64>,
    /// The relative difference prior's gamma.
    #[arg(long, default_value_t = 2.0)]
    pub rdp_gamma: f64,
    /// The relative difference prior's epsilon.
    #[arg(long, default_value_t = 0.0)]
    pub rdp_epsilon: f64,
    /// Leave out plain MLEM (with --prior: the sweep alone).
    #[arg(long, requires = "prior")]
    pub no_mlem: bool,
    #[command(flatten)]
    pub device: DeviceArgs,
}

#[derive(Args)]
pub struct DemoArgs {
    /// Folder for the results.
    #[arg(long, default_value = "vkem-demo")]
    pub out: PathBuf,
    /// The SPECT scene instead: attenuated, noisy data with a background,
    /// reconstructed without and with each correction (cupping and its
    /// correction; about a minute on lavapipe).
    #[arg(long)]
    pub spect: bool,
    #[command(flatten)]
    pub device: DeviceArgs,
}

pub fn demo(args: &DemoArgs) -> Result<()> {
    if args.spect {
        let device = open_device(&args.device)?;
        let config = crate::experiments::spect::SpectConfig::demo(args.out.clone());
        crate::experiments::spect::run(&device, &config)?;
        return Ok(());
    }
    let config = crate::experiments::paper::ExperimentConfig {
        size: 40,
        angles: 80,
        iterations: 20,
        ..crate::experiments::paper::ExperimentConfig::paper(args.out.clone())
    };
    println!(
        "vkem demo: the paper's nearest-neighbour experiment at a small size \
         (CC {}^3, {} angles of {} x {}, {} iterations; `vkem experiment` runs it at full size)",
        config.size, config.angles, config.size, config.size, config.iterations
    );
    run_experiment(&args.device, &config)
}

pub fn run(args: &ExperimentArgs) -> Result<()> {
    let config = crate::experiments::paper::ExperimentConfig {
        size: args.size,
        angles: args.angles,
        detector_rows: args.detector_rows,
        data_rays: args.data_rays,
        model_rays: args.model_rays,
        model: crate::model::chord::Model::parse(&args.model)?,
        function_grid_cubes: args
            .function_grid_cubes
            .unwrap_or_else(|| (4 * args.size as usize).saturating_pow(3).max(1 << 24)),
        iterations: args.iterations,
        noise_psnr: args.psnr.clone(),
        noiseless: !args.no_noiseless,
        seed: args.seed,
        small_spheres: !args.no_spheres,
        object: args.phantom.clone(),
        map: args
            .prior
            .as_deref()
            .map(|name| crate::experiments::paper::MapSweep {
                kind: match name {
                    "quadratic" => PriorKind::Quadratic,
                    _ => PriorKind::RelativeDifference {
                        gamma: args.rdp_gamma,
                        epsilon: args.rdp_epsilon,
                    },
                },
                betas: args.beta.clone(),
            }),
        mlem: !args.no_mlem,
        out: args.out.clone(),
    };
    run_experiment(&args.device, &config)
}

fn run_experiment(
    device_args: &DeviceArgs,
    config: &crate::experiments::paper::ExperimentConfig,
) -> Result<()> {
    let device = open_device(device_args)?;
    println!("device: {}", device.info.name);
    let started = std::time::Instant::now();
    let tty = std::io::stderr().is_terminal();
    let report = crate::experiments::paper::run(&device, config, |label, done, total| {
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
