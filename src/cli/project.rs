//! `vkem project`: the forward projection of a volume with the data model
//! of real emission data, ybar = n (A_mu l) + b (DESIGN section 12), on the
//! geometry of an existing projection file (`--like`) or of the simulate
//! flags. Users make their own data with it; the known-answer checks of
//! attenuation run on it.

use super::simulate::DetectorArgs;
use crate::engine::{Engine, EngineOptions};
use crate::job::options::{check_validation, open_device, DeviceArgs};
use crate::model::geometry::Sampling;
use anyhow::{ensure, Result};
use clap::Args;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct ProjectArgs {
    /// The volume to project (vkem's files, NIfTI or MHA; CC or BCC), on
    /// the lattice it states.
    pub volume: PathBuf,
    /// Output projection stack (NAME.raw + NAME.json).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Replace outputs that exist.
    #[arg(long)]
    pub overwrite: bool,
    /// Take the geometry (angles, detector, pitch, offset) of this
    /// projection file instead of the detector flags: vkem's files, a
    /// camera's DICOM NM file or Interfile SPECT projections (.hs).
    #[arg(long)]
    pub like: Option<PathBuf>,
    #[command(flatten)]
    pub detector: DetectorArgs,
    /// Per-view geometry (as `simulate --geometry`): ASTRA's parallel3d_vec
    /// rows, one view per line, on the detector's pixels (--detector or
    /// --like's).
    #[arg(long = "geometry", value_name = "FILE")]
    pub vectors: Option<PathBuf>,
    /// Forward kernel (as `reconstruct --forward`).
    #[arg(long, default_value = "nn")]
    pub forward: String,
    /// Forward model: `chord` or `sampled` (default as `reconstruct`).
    #[arg(long)]
    pub model: Option<String>,
    /// Step along each ray for the sampled model (default half the pitch).
    #[arg(long)]
    pub step: Option<f64>,
    /// Each datum is the mean of r x r rays through its pixel.
    #[arg(long, default_value_t = 1)]
    pub rays_per_pixel: u32,
    /// Attenuation map mu (as `reconstruct --attenuation`).
    #[arg(long)]
    pub attenuation: Option<PathBuf>,
    /// Image-space PSF of this FWHM (as `reconstruct --psf`).
    #[arg(long, value_name = "FWHM")]
    pub psf: Option<f64>,
    /// Collimator response SIGMA0,SLOPE (as `reconstruct --collimator`;
    /// the orbit from --radius or the --like file's sidecar radii).
    #[arg(long, value_name = "SIGMA0,SLOPE")]
    pub collimator: Option<String>,
    /// The detector face's distance from the axis for --collimator.
    #[arg(long, value_name = "R")]
    pub radius: Option<f64>,
    /// Per-ray factors n (as `reconstruct --factors`).
    #[arg(long)]
    pub factors: Option<PathBuf>,
    /// Additive background b (as `reconstruct --background`).
    #[arg(long)]
    pub background: Option<PathBuf>,
    #[command(flatten)]
    pub device: DeviceArgs,
}

pub fn run(args: &ProjectArgs) -> Result<()> {
    let (data, sidecar) = crate::io::output_paths(&args.output);
    crate::io::refuse_existing(&[&data, &sidecar], args.overwrite, "pass --overwrite")?;
    let inputs: Vec<PathBuf> = std::iter::once(&args.volume)
        .chain(&args.like)
        .chain(&args.attenuation)
        .chain(&args.factors)
        .chain(&args.background)
        .flat_map(|p| crate::io::input_files(p))
        .collect();
    let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
    crate::io::refuse_overwrite(&inputs, &[&data, &sidecar])?;
    let (lattice, volume) = crate::io::read_volume(&args.volume)?;
    crate::io::check_non_negative(&args.volume.display().to_string(), &volume)?;
    let geometry = match &args.like {
        // Any projections vkem reads: its own files, a camera's DICOM NM
        // file, Interfile SPECT (the geometry alone; the values unread).
        Some(path) => {
            crate::job::scan::read_scan_with(
                path,
                crate::io::NegativeData::Reject,
                &Default::default(),
                false,
            )?
            .geometry
        }
        None => args.detector.geometry()?,
    };
    let vectors = match &args.vectors {
        Some(file) => Some(crate::model::vectors::ViewVectors::read(file)?),
        None => None,
    };
    let geometry = match &vectors {
        Some(v) => v
            .nominal(geometry.nu, geometry.nv)
            .map_err(|e| anyhow::anyhow!("--geometry: {e:#}"))?,
        None => geometry,
    };
    ensure!(
        (1..=64).contains(&args.rays_per_pixel),
        "--rays-per-pixel {}: must be 1 to 64",
        args.rays_per_pixel
    );
    let kernel = crate::model::kernel::Kernel::parse(&args.forward, lattice.kind)
        .map_err(|e| anyhow::anyhow!("--forward: {e}"))?;
    let model = crate::job::reconstruct::choose_model_on(
        args.model.as_deref(),
        kernel,
        args.step.is_some(),
        vectors.is_some(),
    )?;
    let dt = crate::job::options::step(args.step, &geometry)?;
    let sampling = Sampling::with_kernel(geometry.clone(), lattice.clone(), dt, kernel)?
        .with_model(model)
        .map_err(|e| anyhow::anyhow!("--model: {e}"))?
        .with_rays_per_pixel(args.rays_per_pixel)
        .map_err(|e| anyhow::anyhow!("--rays-per-pixel: {e}"))?;
    let sampling = match &vectors {
        Some(v) => sampling
            .with_views(v)
            .map_err(|e| anyhow::anyhow!("--geometry: {e:#}"))?,
        None => sampling,
    };
    let say = |text: String| println!("{text}");
    let mu = crate::job::reconstruct::read_attenuation(
        args.attenuation.as_deref(),
        &lattice,
        &geometry,
        None,
        [None, None],
        &say,
    )?;
    let psf = crate::job::reconstruct::read_psf(args.psf, &lattice, &say)?;
    // Without --like there is no sidecar: --radius gives the orbit.
    let like = args.like.clone().unwrap_or_default();
    let collimator = crate::job::reconstruct::read_collimator(
        args.collimator.as_deref(),
        args.radius,
        None,
        &like,
        &say,
    )?;
    let (factors, background) = crate::job::reconstruct::read_data_terms(
        args.factors.as_deref(),
        args.background.as_deref(),
        &geometry,
        &say,
    )?;
    let device = open_device(&args.device)?;
    let options = EngineOptions {
        attenuation: mu.is_some(),
        psf,
        collimator: collimator.as_ref().map(|c| c.0),
        ..Default::default()
    };
    let mut projections = {
        let mut engine = match &collimator {
            Some((_, radii)) => Engine::with_orbit(&device, sampling, options, radii)?,
            None => Engine::with_options(&device, sampling, options)?,
        };
        if let Some(mu) = &mu {
            engine.set_attenuation(mu)?;
        }
        engine.forward(&volume)?
    };
    check_validation(&device)?;
    // ybar = n p + b, ray by ray, in f32 as the correction forms it.
    for (i, p) in projections.iter_mut().enumerate() {
        let n = factors.as_ref().map_or(1.0, |n| n[i]);
        let b = background.as_ref().map_or(0.0, |b| b[i]);
        *p = n * *p + b;
    }
    let path_of = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
    let extra = serde_json::json!({
        "projected_from": args.volume.display().to_string(),
        "forward": kernel.name(),
        "model": model.name(),
        "rays_per_pixel": args.rays_per_pixel,
        "geometry_file": path_of(&args.vectors),
        "data_model": {
            "attenuation": path_of(&args.attenuation),
            "psf_fwhm": args.psf,
            "collimator": args.collimator,
            "factors": path_of(&args.factors),
            "background": path_of(&args.background),
        },
    });
    let (raw, json) = crate::io::write_projections(
        &args.output,
        &geometry,
        &projections,
        &format!("forward projection of {}", args.volume.display()),
        Some(extra),
    )?;
    // The orbit goes with the data, for `reconstruct --collimator`.
    if let Some((_, radii)) = &collimator {
        let per_view = match radii.len() {
            1 => vec![radii[0]; geometry.angles.len()],
            _ => radii.clone(),
        };
        crate::io::set_orbit_radii(&args.output, &per_view)?;
    }
    println!(
        "wrote {} angles of {} x {} to {} and {}",
        geometry.angles.len(),
        geometry.nu,
        geometry.nv,
        raw.display(),
        json.display()
    );
    Ok(())
}
