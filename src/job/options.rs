//! The options every job shares, as the command line and a batch's
//! manifest give them: the device, the lattice, the step; and the helpers
//! that turn them into the library's types.

use crate::model::geometry::ParallelBeam;
use crate::model::lattice::{Lattice, LatticeKind};
use crate::vk::{Device, DeviceOptions};
use anyhow::{ensure, Result};
use clap::Args;
use serde::{Deserialize, Serialize};
use std::io::{IsTerminal, Write as _};
use std::sync::Arc;

#[derive(Args, Clone, Debug, Default)]
pub struct DeviceArgs {
    /// Device index (see `vkem info`) or part of its name.
    #[arg(long)]
    pub device: Option<String>,
    /// Enable the Vulkan validation layer; its errors fail the run.
    #[arg(long)]
    pub validate: bool,
}

/// The lattice options; in a manifest or Python's keywords the same names.
#[derive(Args, Clone, Debug, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", default = "super::request::clap_defaults")]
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
    #[serde(deserialize_with = "super::request::list_of_value", default)]
    pub shape: Option<Vec<u32>>,
}

pub fn open_device(args: &DeviceArgs) -> Result<Arc<Device>> {
    Device::new(&DeviceOptions {
        selector: args.device.clone(),
        validation: args.validate,
        ..Default::default()
    })
}

/// The selectors of `--devices`.
pub fn device_selectors(list: &str) -> Result<Vec<String>> {
    if list == "all" {
        let adapters = crate::vk::list_adapters()?;
        let gpus: Vec<String> = adapters
            .iter()
            .filter(|a| a.device_type != ash::vk::PhysicalDeviceType::CPU)
            .map(|a| a.index.to_string())
            .collect();
        return Ok(if gpus.is_empty() {
            adapters
                .iter()
                .take(1)
                .map(|a| a.index.to_string())
                .collect()
        } else {
            gpus
        });
    }
    let names: Vec<String> = list
        .split(',')
        .map(str::trim)
        .filter(|n| !n.is_empty())
        .map(str::to_owned)
        .collect();
    ensure!(!names.is_empty(), "--devices {list:?}: no device named");
    Ok(names)
}

pub fn check_validation(device: &Device) -> Result<()> {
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
pub fn choose_lattice(args: &LatticeArgs, geometry: &ParallelBeam) -> Result<Lattice> {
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

pub fn step(step: Option<f64>, geometry: &ParallelBeam) -> Result<f64> {
    let dt = step.unwrap_or(geometry.pixel_size[0] / 2.0);
    ensure!(dt.is_finite() && dt > 0.0, "--step {dt}: must be positive");
    Ok(dt)
}

/// A progress line on stderr, only when it is a terminal.
pub fn progress<'a>(label: &'a str, unit: &'a str) -> impl FnMut(u32, u32) + 'a {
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
pub fn count(name: &str, values: &[impl std::fmt::Debug], n: usize) -> Result<()> {
    ensure!(
        values.len() == n,
        "{name} takes {n} comma-separated values, got {values:?}"
    );
    Ok(())
}
