//! The `vkem` command line: parsing plus a call into the library. The
//! reconstruction and the batch parse straight into their requests
//! ([`crate::job::Request`], [`crate::job::batch::BatchArgs`]); `info`,
//! `simulate`, `render`, `experiment` and `demo`, `bench` have a thin
//! module each. `src/main.rs` only calls [`main`].

mod bench;
mod experiment;
mod info;
mod project;
mod render;
mod roofline;
mod simulate;

use crate::job;
pub(crate) use crate::job::options::{
    check_validation, choose_lattice, count, open_device, DeviceArgs, LatticeArgs,
};
use clap::{Parser, Subcommand};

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
    // Boxed: the request is by far the largest variant.
    Reconstruct(Box<job::Request>),
    /// Reconstruct many scans (a manifest or a list of inputs) in one
    /// process: scans of the same problem share pipelines and
    /// sensitivities, cached on disk; resumable, shardable (Slurm arrays,
    /// Kubernetes Indexed Jobs), with a summary.
    Batch(job::batch::BatchArgs),
    /// Join the parts of a problem spread over processes (`vkem
    /// reconstruct --slab I/N -o OUTPUT`) into OUTPUT's volume, sidecar and
    /// log, the ones one process writes.
    Stitch(job::stitch::StitchArgs),
    /// The built-in default job: a small version of `experiment` (about two
    /// minutes on lavapipe), report and pictures in one folder.
    Demo(experiment::DemoArgs),
    /// Reproduce the paper's nearest-neighbour experiments (Section 5):
    /// CC against BCC, three noise levels, report, tables and pictures.
    Experiment(experiment::ExperimentArgs),
    /// Simulate projections of a phantom (exact line integrals, optional
    /// Poisson noise) and, optionally, its ground truth on a lattice.
    Simulate(simulate::SimulateArgs),
    /// Forward-project a volume with the data model n (A_mu l) + b on the
    /// geometry of a projection file (--like) or of the detector flags.
    Project(project::ProjectArgs),
    /// Pictures of a volume: the axial slice, a maximum-intensity projection
    /// and an emission rendering, as PNG (BCC shown through its
    /// nearest-neighbour function on a CC display grid).
    Render(render::RenderArgs),
    /// Run time against error for every projector pair (lattice, forward
    /// kernel, matched or voxel-driven back-projector, step, noise level).
    Bench(bench::BenchArgs),
    /// This machine's bounds (FP32 rate, buffer bandwidth, storage-image
    /// load rate, from three probe shaders) and each MLEM phase's rate
    /// against them, with the work counted per phase (BENCHMARKS.md).
    Roofline(roofline::RooflineArgs),
}

/// Parses the command line and runs the subcommand; on an error exits with
/// the status of its kind ([`crate::error::ErrorKind::exit_code`]: 2 for
/// input, 74 file system, 69 device, 70 vkem itself, 130 after Ctrl-C),
/// and `vkem batch` with 1 when some scans failed.
pub fn main() {
    crate::job::reconstruct::mark_process_start();
    let cli = Cli::parse();
    if let Err(e) = crate::interrupt::install() {
        eprintln!("vkem: warning: Ctrl-C will end the process at once: {e:#}");
    }
    let result = match cli.command {
        Command::Info(a) => info::run(&a),
        Command::Reconstruct(a) => job::reconstruct::run(&a),
        Command::Batch(a) => job::batch::run(&a),
        Command::Stitch(a) => job::stitch::run(&a),
        Command::Demo(a) => experiment::demo(&a),
        Command::Experiment(a) => experiment::run(&a),
        Command::Simulate(a) => simulate::run(&a),
        Command::Project(a) => project::run(&a),
        Command::Render(a) => render::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::Roofline(a) => roofline::run(&a),
    };
    if let Err(e) = result {
        eprintln!("vkem: error: {e:#}");
        let kind = if crate::interrupt::requested() {
            crate::error::ErrorKind::Interrupted
        } else {
            crate::error::kind(&e)
        };
        let code = match e.downcast_ref::<job::batch::ScansFailed>() {
            Some(_) => 1,
            None => kind.exit_code(),
        };
        std::process::exit(code);
    }
}
