//! Projector throughput and MLEM seconds per iteration.
//!
//! `cargo bench --bench projectors` runs CC 64^3 and 128^3 with 256 angles
//! over 360 degrees on N x N detectors, and the BCC lattices of equal
//! density. Options after `--`: `--sizes 64,128`, `--angles 256`,
//! `--iterations 2`, `--repeats 3`, `--lattices cc,bcc`, `--device NAME`,
//! `--kernels nn,linear-box` (each lattice runs the listed kernels it has;
//! default nn).

use anyhow::{Context as _, Result};
use std::sync::Arc;
use vkem::engine::recording::Pass;
use vkem::engine::{Engine, MlemSettings};
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::kernel::Kernel;
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::phantom::Phantom;
use vkem::vk::{Device, DeviceOptions};

struct Options {
    sizes: Vec<u32>,
    angles: u32,
    iterations: u32,
    repeats: u32,
    lattices: Vec<LatticeKind>,
    kernels: Vec<String>,
    device: Option<String>,
}

fn options() -> Result<Options> {
    let mut o = Options {
        sizes: vec![64, 128],
        angles: 256,
        iterations: 2,
        repeats: 3,
        lattices: vec![LatticeKind::Cc, LatticeKind::Bcc],
        kernels: vec!["nn".into()],
        device: None,
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < args.len() {
        let value = || args.get(i + 1).context("option needs a value");
        match args[i].as_str() {
            "--sizes" => {
                o.sizes = value()?
                    .split(',')
                    .map(|s| s.parse().context("--sizes: integers"))
                    .collect::<Result<_>>()?
            }
            "--angles" => o.angles = value()?.parse()?,
            "--iterations" => o.iterations = value()?.parse()?,
            "--repeats" => o.repeats = value()?.parse()?,
            "--device" => o.device = Some(value()?.clone()),
            "--kernels" => o.kernels = value()?.split(',').map(String::from).collect(),
            "--lattices" => {
                o.lattices = value()?
                    .split(',')
                    .map(LatticeKind::parse)
                    .collect::<Result<_>>()?
            }
            // cargo bench passes --bench; ignore flags that are not ours.
            _ => {
                i += 1;
                continue;
            }
        }
        i += 2;
    }
    Ok(o)
}

fn bench(
    device: &Arc<Device>,
    o: &Options,
    n: u32,
    kind: LatticeKind,
    kernel: Kernel,
) -> Result<()> {
    let geometry = ParallelBeam::unit_square(o.angles, n);
    let pitch = geometry.pixel_size[0];
    let lattice = Lattice::for_box(kind, 2.0, 2.0, kind.comparable_spacing(pitch, false))?;
    let sampling = Sampling::with_kernel(geometry, lattice, pitch / 2.0, kernel)?;
    let samples = vkem::experiments::roofline::visited_samples(&sampling);
    let updates = sampling.lattice.len() as u64 * u64::from(o.angles);
    let data: Vec<f32> = Phantom::shepp_logan()
        .project(&sampling.geometry)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let slots = o.iterations.max(o.repeats) + 1;
    let mut engine = Engine::with_slots(device, sampling.clone(), slots)?;
    engine.upload(
        vkem::engine::recording::Resource::Volume,
        &vec![1.0; sampling.lattice.len()],
    )?;
    engine.upload(vkem::engine::recording::Resource::Ratio, &data)?;
    let fwd = engine.time_pass(Pass::Forward, o.repeats)?;
    let back = engine.time_pass(Pass::Backproject, o.repeats)?;
    let settings = MlemSettings {
        iterations: o.iterations,
        iterations_per_submit: o.iterations,
        ..Default::default()
    };
    let result = engine.reconstruct(&data, &settings, |_, _| {})?;
    let per_iter =
        result.records.iter().map(|r| r.seconds).sum::<f64>() / result.records.len() as f64;
    println!(
        "{:<4} {:<24} {:>15} {:>9} {:>10.4} {:>12.3e} {:>10.4} {:>12.3e} {:>10.4}",
        kind.name(),
        kernel.name(),
        format!("{:?}", sampling.lattice.dims),
        sampling.lattice.len(),
        fwd,
        samples as f64 / fwd,
        back,
        updates as f64 / back,
        per_iter
    );
    Ok(())
}

fn main() -> Result<()> {
    let o = options()?;
    let device = Device::new(&DeviceOptions {
        selector: o.device.clone(),
        validation: false,
        ..Default::default()
    })?;
    println!(
        "device: {}; {} angles over 360 degrees, N x N detector, step = pitch / 2",
        device.info.name, o.angles
    );
    println!(
        "{:<4} {:<24} {:>15} {:>9} {:>10} {:>12} {:>10} {:>12} {:>10}",
        "lat",
        "kernel",
        "storage",
        "points",
        "fwd s",
        "samples/s",
        "back s",
        "pt-angle/s",
        "s/iter"
    );
    for &n in &o.sizes {
        println!("-- CC {n}^3 and BCC of equal density, detector {n} x {n}");
        for &kind in &o.lattices {
            let kernels: Vec<Kernel> = o
                .kernels
                .iter()
                .filter_map(|k| Kernel::parse(k, kind).ok())
                .collect();
            anyhow::ensure!(
                !kernels.is_empty(),
                "--kernels {:?}: none exists on the {} lattice",
                o.kernels,
                kind.name()
            );
            for kernel in kernels {
                bench(&device, &o, n, kind, kernel)?;
            }
        }
    }
    Ok(())
}
