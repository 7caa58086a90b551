//! `vkem roofline`: this machine's bounds and each MLEM phase against them.

use super::{check_validation, open_device, DeviceArgs};
use anyhow::{ensure, Context as _, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct RooflineArgs {
    /// CC lattice N^3 and N x N detector (BCC at equal density).
    #[arg(long, default_value_t = 64)]
    pub size: u32,
    #[arg(long, default_value_t = 128)]
    pub angles: u32,
    /// MLEM iterations timed per lattice (the fastest counts).
    #[arg(long, default_value_t = 2)]
    pub iterations: u32,
    /// Also write the report to this Markdown file (not overwritten).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub device: DeviceArgs,
}

pub fn run(args: &RooflineArgs) -> Result<()> {
    ensure!(args.size >= 4, "--size {}: at least 4", args.size);
    ensure!(args.angles >= 1, "--angles {}: at least 1", args.angles);
    if let Some(out) = &args.out {
        ensure!(
            !out.exists(),
            "{} exists; choose another --out (nothing was written)",
            out.display()
        );
    }
    let device = open_device(&args.device)?;
    let report =
        crate::experiments::roofline::run(&device, args.size, args.angles, args.iterations)?;
    check_validation(&device)?;
    print!("{report}");
    if let Some(out) = &args.out {
        std::fs::write(out, &report).with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(())
}
