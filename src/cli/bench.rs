//! `vkem bench`: run time against error for every projector pair.

use super::{check_validation, open_device, DeviceArgs};
use crate::model::lattice::LatticeKind;
use anyhow::Result;
use clap::Args;
use std::io::{IsTerminal, Write as _};
use std::path::PathBuf;

#[derive(Args)]
pub struct BenchArgs {
    /// Folder for bench.csv, bench.md and bench.png.
    #[arg(long, default_value = "vkem-bench")]
    pub out: PathBuf,
    /// CC lattice N^3 and N x N detector (BCC at equal density).
    #[arg(long, default_value_t = 24)]
    pub size: u32,
    #[arg(long, default_value_t = 48)]
    pub angles: u32,
    #[arg(long, default_value_t = 10)]
    pub iterations: u32,
    /// Steps as fractions of the pixel pitch.
    #[arg(long, value_delimiter = ',', default_values_t = [0.5])]
    pub steps: Vec<f64>,
    /// Target PSNRs of noisy sets; the noiseless set always runs.
    #[arg(long, value_delimiter = ',', default_values_t = [32.9])]
    pub psnr: Vec<f64>,
    /// Lattices.
    #[arg(long, value_delimiter = ',', default_values_t = ["cc".to_string(), "bcc".to_string()])]
    pub lattices: Vec<String>,
    /// Forward models: sampled (every kernel at every step) and chord
    /// (nearest neighbour's exact chords, no step).
    #[arg(long, value_delimiter = ',', default_values_t = ["sampled".to_string(), "chord".to_string()])]
    pub models: Vec<String>,
    /// Kernels by name (each lattice runs those it has; default: all).
    #[arg(long, value_delimiter = ',')]
    pub kernels: Vec<String>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub device: DeviceArgs,
}

pub fn run(args: &BenchArgs) -> Result<()> {
    let lattices = args
        .lattices
        .iter()
        .map(|l| LatticeKind::parse(l))
        .collect::<Result<Vec<_>>>()?;
    let models = args
        .models
        .iter()
        .map(|m| crate::model::chord::Model::parse(m))
        .collect::<Result<Vec<_>>>()
        .map_err(|e| anyhow::anyhow!("--models: {e}"))?;
    let mut noise = vec![None];
    noise.extend(args.psnr.iter().map(|&d| Some(d)));
    let config = crate::experiments::bench::BenchConfig {
        size: args.size,
        angles: args.angles,
        iterations: args.iterations,
        steps: args.steps.clone(),
        noise,
        lattices,
        models,
        kernels: args.kernels.clone(),
        seed: args.seed,
        out: args.out.clone(),
    };
    let device = open_device(&args.device)?;
    println!("device: {}", device.info.name);
    let tty = std::io::stderr().is_terminal();
    let rows = crate::experiments::bench::run(&device, &config, |label| {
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
        "{:<5} {:<11} {:<8} {:>9} {:>10} {:>9} {:>9} {:>10} {:>10} {:>9}",
        "lat", "kernel", "back", "model", "noise", "s/iter", "total s", "RMSE", "best", "mismatch"
    );
    for r in &rows {
        println!(
            "{:<5} {:<11} {:<8} {:>9} {:>10} {:>9.4} {:>9.3} {:>10.5} {:>10.5} {:>9.2e}{}",
            r.lattice.name(),
            r.kernel.name(),
            r.back.name(),
            crate::experiments::bench::step_label(r.model, r.step),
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
