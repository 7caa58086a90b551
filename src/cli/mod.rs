//! The `vkem` command line: one module per subcommand, each a thin shell
//! over library functions (`info`, `reconstruct`, `simulate`, `render`,
//! `experiment` and `demo`, `bench`). `src/main.rs` only calls [`main`].

mod batch;
mod bench;
mod experiment;
mod info;
pub mod reconstruct;
mod render;
pub mod scan;
mod simulate;

use crate::model::geometry::ParallelBeam;
use crate::model::lattice::{Lattice, LatticeKind};
use crate::vk::{Device, DeviceOptions};
use anyhow::{ensure, Result};
use clap::{Args, Parser, Subcommand};
use std::io::{IsTerminal, Write as _};
use std::sync::Arc;

#[derive(Parser)]
#[command(
    name = "vkem",
    version,
    about = "MLEM emission tomography on CC and BCC lattices, on Vulkan"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// List the Vulkan devices, the one vkem would choose, and the limits that matter.
    Info(DeviceArgs),
    /// Reconstruct a volume from a projection stack (NAME.raw + NAME.json).
    Reconstruct(reconstruct::ReconstructArgs),
    /// Reconstruct many scans (a manifest or a list of inputs) in one
    /// process: scans of the same problem share pipelines and
    /// sensitivities, cached on disk; resumable, shardable (Slurm arrays,
    /// Kubernetes Indexed Jobs), with a summary.
    Batch(batch::BatchArgs),
    /// The built-in default job: a small version of `experiment` (about two
    /// minutes on lavapipe), report and pictures in one folder.
    Demo(experiment::DemoArgs),
    /// Reproduce the paper's nearest-neighbour experiments (Section 5):
    /// CC against BCC, three noise levels, report, tables and pictures.
    Experiment(experiment::ExperimentArgs),
    /// Simulate projections of a phantom (exact line integrals, optional
    /// Poisson noise) and, optionally, its ground truth on a lattice.
    Simulate(simulate::SimulateArgs),
    /// Pictures of a volume: the axial slice, a maximum-intensity projection
    /// and an emission rendering, as PNG (BCC shown through its
    /// nearest-neighbour function on a CC display grid).
    Render(render::RenderArgs),
    /// Run time against error for every projector pair (lattice, forward
    /// kernel, matched or voxel-driven back-projector, step, noise level).
    Bench(bench::BenchArgs),
}

#[derive(Args, Clone)]
pub struct DeviceArgs {
    /// Device index (see `vkem info`) or part of its name.
    #[arg(long)]
    pub device: Option<String>,
    /// Enable the Vulkan validation layer; its errors fail the run.
    #[arg(long)]
    pub validate: bool,
}

#[derive(Args, Clone)]
pub struct LatticeArgs {
    /// Lattice of the reconstruction.
    #[arg(long, default_value = "cc", value_parser = ["cc", "bcc"])]
    pub lattice: String,
    /// Lattice spacing (h for CC, cubic cell side a for BCC). Default: CC at the
    /// pixel pitch; BCC at equal sample density, a = 2^(1/3) h.
    #[arg(long)]
    pub spacing: Option<f64>,
    /// BCC with 29% fewer samples than CC (a = sqrt(2) h) instead of equal density.
    #[arg(long)]
    pub bcc_fewer: bool,
    /// Storage shape "Nz,Ny,Nx" (BCC: Nz counts interleaved slices). Default:
    /// the box the detector sees, Nu du wide and Nv dv high.
    #[arg(long, value_delimiter = ',')]
    pub shape: Option<Vec<u32>>,
}

/// Parses the command line and runs the subcommand; on an error exits with
/// the status of its kind ([`crate::error::ErrorKind::exit_code`]: 2 for
/// input, 74 file system, 69 device, 70 vkem itself, 130 after Ctrl-C),
/// and `vkem batch` with 1 when some scans failed.
pub fn main() {
    let cli = Cli::parse();
    if let Err(e) = crate::interrupt::install() {
        eprintln!("vkem: warning: Ctrl-C will end the process at once: {e:#}");
    }
    let result = match cli.command {
        Command::Info(a) => info::run(&a),
        Command::Reconstruct(a) => reconstruct::run(&a),
        Command::Batch(a) => batch::run(&a),
        Command::Demo(a) => experiment::demo(&a),
        Command::Experiment(a) => experiment::run(&a),
        Command::Simulate(a) => simulate::run(&a),
        Command::Render(a) => render::run(&a),
        Command::Bench(a) => bench::run(&a),
    };
    if let Err(e) = result {
        eprintln!("vkem: error: {e:#}");
        let kind = if crate::interrupt::requested() {
            crate::error::ErrorKind::Interrupted
        } else {
            crate::error::kind(&e)
        };
        let code = match e.downcast_ref::<batch::ScansFailed>() {
            Some(_) => 1,
            None => kind.exit_code(),
        };
        std::process::exit(code);
    }
}

pub(crate) fn open_device(args: &DeviceArgs) -> Result<Arc<Device>> {
    Device::new(&DeviceOptions {
        selector: args.device.clone(),
        validation: args.validate,
        ..Default::default()
    })
}

pub(crate) fn check_validation(device: &Device) -> Result<()> {
    let errors = device.validation_errors();
    if !errors.is_empty() {
        return Err(crate::error::Internal(format!(
            "the validation layer reported {} error(s); the first: {}",
            errors.len(),
            errors[0]
        ))
        .into());
    }
    Ok(())
}

/// The lattice for a detector: explicit shape and spacing, or the default box.
pub(crate) fn choose_lattice(args: &LatticeArgs, geometry: &ParallelBeam) -> Result<Lattice> {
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

pub(crate) fn step(step: Option<f64>, geometry: &ParallelBeam) -> Result<f64> {
    let dt = step.unwrap_or(geometry.pixel_size[0] / 2.0);
    ensure!(dt.is_finite() && dt > 0.0, "--step {dt}: must be positive");
    Ok(dt)
}

/// A progress line on stderr, only when it is a terminal.
pub(crate) fn progress<'a>(label: &'a str, unit: &'a str) -> impl FnMut(u32, u32) + 'a {
    let tty = std::io::stderr().is_terminal();
    move |done, total| {
        if tty {
            eprint!("\r{label}: {unit} {done}/{total}");
            if done == total {
                eprintln!();
            }
            let _ = std::io::stderr().flush();
        }
    }
}

/// Checks that a comma-separated option has `n` values.
pub(crate) fn count(name: &str, values: &[impl std::fmt::Debug], n: usize) -> Result<()> {
    ensure!(
        values.len() == n,
        "{name} takes {n} comma-separated values, got {values:?}"
    );
    Ok(())
}
