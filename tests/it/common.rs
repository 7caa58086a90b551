//! Shared helpers of the integration tests: a validated Vulkan device, a
//! seeded random generator (`support/rng.rs`, shared with the GPU-free
//! tests), norms, the GPU dot-product test.

pub use crate::rng::Rng;
use std::sync::Arc;
use vkem::engine::Engine;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::vk::{list_adapters, Device, DeviceOptions};

/// Opens the test device with the validation layer on. Prefers lavapipe
/// (`VKEM_TEST_DEVICE` overrides: an index or part of a name). Fails the test
/// loudly when there is no Vulkan device or no validation layer.
pub fn device() -> Arc<Device> {
    device_with(false)
}

/// As [`device`], with the layer's synchronisation validation on too.
pub fn device_with(synchronization_validation: bool) -> Arc<Device> {
    let selector = std::env::var("VKEM_TEST_DEVICE").ok().or_else(|| {
        let list =
            list_adapters().unwrap_or_else(|e| panic!("GPU test needs a Vulkan device: {e:#}"));
        list.iter()
            .find(|a| a.name.contains("llvmpipe"))
            .map(|a| a.index.to_string())
    });
    let device = Device::new(&DeviceOptions {
        selector,
        validation: true,
        synchronization_validation,
    })
    .unwrap_or_else(|e| panic!("GPU test needs a Vulkan device with the validation layer: {e:#}"));
    assert!(device.validation_enabled());
    eprintln!("test device: {}", device.info.name);
    device
}

/// Fails the test if the validation layer reported any error.
pub fn assert_clean(device: &Device) {
    let errors = device.validation_errors();
    assert!(
        errors.is_empty(),
        "validation layer reported {} error(s):\n{}",
        errors.len(),
        errors.join("\n")
    );
}

/// The dot-product test of an engine's pair on seeded random positive x
/// and y: the vectors, A x, B^T y, both products and their relative
/// difference |<A x, y> - <x, B^T y>| / <A x, y>.
pub struct Adjoint {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub ax: Vec<f64>,
    pub aty: Vec<f64>,
    pub lhs: f64,
    pub rhs: f64,
    pub mismatch: f64,
}

pub fn adjoint_check(engine: &mut Engine, seed: u64) -> Adjoint {
    let s = engine.sampling();
    let mut rng = Rng::new(seed);
    let x = rng.values(s.lattice.len(), 0.1, 1.0);
    let y = rng.values(s.geometry.len(), 0.1, 1.0);
    let ax = to_f64(&engine.forward(&x).unwrap());
    let aty = to_f64(&engine.back(&y).unwrap());
    let (x, y) = (to_f64(&x), to_f64(&y));
    let lhs = dot(&ax, &y);
    let rhs = dot(&x, &aty);
    Adjoint {
        mismatch: (lhs - rhs).abs() / lhs.abs(),
        x,
        y,
        ax,
        aty,
        lhs,
        rhs,
    }
}

/// The engine's forward and back-projection of random `x`, `y` in [0, 2)
/// against the f64 CPU reference's.
pub struct Agreement {
    /// Relative L2 error and largest element error of the forward pass.
    pub forward: (f64, f64),
    /// The same of the back-projection.
    pub back: (f64, f64),
    /// The reference's forward projection summed (it saw something).
    pub forward_total: f64,
}

pub fn reference_agreement(engine: &mut Engine, seed: u64) -> Agreement {
    let sampling = engine.sampling().clone();
    let mut rng = Rng::new(seed);
    let x = rng.values(sampling.lattice.len(), 0.0, 2.0);
    let y = rng.values(sampling.geometry.len(), 0.0, 2.0);
    let cpu_fwd = vkem::reference::forward(&sampling, &to_f64(&x));
    let cpu_back = vkem::reference::back(&sampling, &to_f64(&y));
    let gpu_fwd = to_f64(&engine.forward(&x).unwrap());
    let gpu_back = to_f64(&engine.back(&y).unwrap());
    Agreement {
        forward: relative_l2(&gpu_fwd, &cpu_fwd),
        back: relative_l2(&gpu_back, &cpu_back),
        forward_total: cpu_fwd.iter().sum(),
    }
}

pub fn to_f64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// ||a - b|| / ||b|| and the largest |a_i - b_i|.
pub fn relative_l2(a: &[f64], b: &[f64]) -> (f64, f64) {
    assert_eq!(a.len(), b.len());
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    let den: f64 = b.iter().map(|y| y * y).sum();
    let max = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    ((num / den).sqrt(), max)
}

/// Degrees to radians.
pub fn deg(d: &[f64]) -> Vec<f64> {
    d.iter().map(|x| x.to_radians()).collect()
}

/// A deliberately awkward problem: odd lattice, non-square detector with a
/// centre offset, an odd number of angles including 0, 45, 90 and 180 degrees,
/// and a step unrelated to the spacing.
pub fn awkward_sampling(kind: LatticeKind) -> Sampling {
    let lattice = match kind {
        LatticeKind::Cc => Lattice::centred(kind, [11, 9, 7], 0.19).unwrap(),
        LatticeKind::Bcc => Lattice::centred(kind, [9, 7, 13], 0.24).unwrap(),
    };
    let dt = 0.37 * lattice.spacing;
    Sampling::new(awkward_geometry(), lattice, dt).unwrap()
}

/// A problem whose rays run exactly along cell faces: pixel centres on
/// faces at 0 and 90 degrees, rays parallel to the BCC hexagons at 45.
pub fn face_aligned_sampling(kind: LatticeKind) -> Sampling {
    let h = 0.125;
    let lattice = Lattice::centred(kind, [9, 9, 10], h).unwrap();
    let geometry = ParallelBeam {
        angles: deg(&[0.0, 45.0, 90.0, 135.0, 180.0, 270.0]),
        nu: 12,
        nv: 12,
        pixel_size: [h / 2.0, h / 2.0],
        center_offset: [h / 4.0, h / 4.0],
    };
    Sampling::new(geometry, lattice, h / 2.0).unwrap()
}

/// The detector and angles of [`awkward_sampling`].
pub fn awkward_geometry() -> ParallelBeam {
    ParallelBeam {
        angles: deg(&[0.0, 45.0, 90.0, 180.0, 17.3, 123.4, 301.7]),
        nu: 15,
        nv: 9,
        pixel_size: [0.17, 0.21],
        center_offset: [0.031, -0.027],
    }
}

/// Random f32 vectors for the GPU tests.
pub trait RandomValues {
    /// `n` values uniform in `[lo, hi)`.
    fn values(&mut self, n: usize, lo: f64, hi: f64) -> Vec<f32>;
}

impl RandomValues for Rng {
    fn values(&mut self, n: usize, lo: f64, hi: f64) -> Vec<f32> {
        (0..n)
            .map(|_| (lo + (hi - lo) * self.uniform()) as f32)
            .collect()
    }
}

/// The `vkem` binary, to run as a user does.
pub fn vkem_command() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_vkem"))
}

/// A fresh folder for test `name` of this process, removed when the test
/// passes (kept, to look at, when it fails).
pub fn scratch(name: &str) -> Scratch {
    let dir = std::env::temp_dir().join(format!("vkem-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    Scratch(dir)
}

/// See [`scratch`].
pub struct Scratch(std::path::PathBuf);

impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for Scratch {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Fails the test, with what the process printed, unless it succeeded.
pub fn check_run(what: &str, out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{what} failed: {}\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `vkem simulate -o DIR/scan` with `args` (a small scan for the CLI
/// tests); fails the test if it fails.
pub fn simulated_scan(dir: &std::path::Path, args: &[&str]) -> std::path::PathBuf {
    let scan = dir.join("scan");
    let out = vkem_command()
        .args(["simulate", "-o"])
        .arg(&scan)
        .args(args)
        .output()
        .unwrap();
    check_run("simulate", &out);
    scan
}

/// `vkem reconstruct SCAN -o DIR/NAME --iterations 3 --validate EXTRA`:
/// the output's path and the process's result.
pub fn reconstruct_three(
    scan: &std::path::Path,
    dir: &std::path::Path,
    name: &str,
    extra: &[&std::ffi::OsStr],
) -> (std::path::PathBuf, std::process::Output) {
    let o = dir.join(name);
    let out = vkem_command()
        .arg("reconstruct")
        .arg(scan)
        .arg("-o")
        .arg(&o)
        .args(["--iterations", "3", "--validate"])
        .args(extra)
        .output()
        .unwrap();
    (o, out)
}

/// A 12-angle scan of one ellipsoid on the unit square's detector (12 x 12)
/// and a lattice of comparable spacing: the sampling (with `model`) and
/// the exact projections.
pub fn ellipsoid_scan(
    kind: LatticeKind,
    model: vkem::model::chord::Model,
    ellipsoid: vkem::model::phantom::Ellipsoid,
) -> (Sampling, Vec<f32>) {
    let geometry = ParallelBeam::unit_square(12, 12);
    let pitch = geometry.pixel_size[0];
    let lattice = Lattice::for_box(kind, 2.0, 2.0, kind.comparable_spacing(pitch, false)).unwrap();
    let sampling = Sampling::new(geometry, lattice, pitch / 2.0)
        .unwrap()
        .with_model(model)
        .unwrap();
    let y = vkem::model::phantom::Phantom::single(ellipsoid)
        .project(&sampling.geometry)
        .iter()
        .map(|&v| v as f32)
        .collect();
    (sampling, y)
}

/// MLEM of `y` for `iterations` (two per submit) on a new engine.
pub fn mlem_run(
    device: &Arc<Device>,
    sampling: &Sampling,
    options: vkem::engine::EngineOptions,
    y: &[f32],
    iterations: u32,
) -> vkem::engine::MlemResult {
    let mut engine = Engine::with_options(device, sampling.clone(), options).unwrap();
    let settings = vkem::engine::MlemSettings {
        iterations,
        iterations_per_submit: 2,
        ..Default::default()
    };
    engine.reconstruct(y, &settings, |_, _| {}).unwrap()
}

/// The mean relative difference of `model` from `exact` over the rays
/// where `exact` is above `fraction` of its peak (those that see the
/// activity), and their count.
pub fn mean_relative_error_where_bright(
    exact: &[f32],
    model: &[f32],
    fraction: f32,
) -> (f64, usize) {
    let peak = exact.iter().copied().fold(0.0f32, f32::max);
    let (mut sum, mut n) = (0.0f64, 0);
    for (e, m) in exact.iter().zip(model) {
        if *e > fraction * peak {
            sum += f64::from((e - m).abs() / e);
            n += 1;
        }
    }
    (sum / n.max(1) as f64, n)
}

/// An off-centre hot ball in a water ball (a phantom file's lines): the
/// activity of the attenuation and collimator CLI tests.
pub const HOT_BALL_IN_WATER: &str = "0.6 0.6 0.6 0 0 0 0 1\n0.2 0.2 0.2 0.25 0.1 0 0 2\n";

/// Writes `text` to `dir/name` (a phantom file) and gives its path.
pub fn write_text(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The values of a projection file (negative values refused).
pub fn projection_values(p: &std::path::Path) -> Vec<f32> {
    vkem::io::read_projections_with(p, vkem::io::NegativeData::Reject)
        .unwrap()
        .1
}

/// `vkem project TRUTH -o DIR/NAME --like SCAN EXTRA`, which must succeed:
/// the projections it wrote.
pub fn project_like(
    dir: &std::path::Path,
    name: &str,
    truth: &std::path::Path,
    scan: &std::path::Path,
    extra: &[&std::ffi::OsStr],
) -> Vec<f32> {
    let o = dir.join(name);
    let out = vkem_command()
        .arg("project")
        .arg(truth)
        .arg("-o")
        .arg(&o)
        .arg("--like")
        .arg(scan)
        .args(extra)
        .output()
        .unwrap();
    check_run(&format!("project {name}"), &out);
    projection_values(&o)
}
