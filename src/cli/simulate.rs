//! `vkem simulate`: projections of a phantom (exact line integrals,
//! optional Poisson noise) and, optionally, its ground truth on a lattice.

use super::{choose_lattice, count, LatticeArgs};
use crate::model::geometry::ParallelBeam;
use crate::model::objects::TestObject;
use crate::model::phantom::Phantom;
use anyhow::{ensure, Result};
use clap::Args;
use std::path::PathBuf;

/// A parallel-beam acquisition from the command line: angles, detector,
/// pitch and centre offset (`vkem simulate`, `vkem project`).
#[derive(Args)]
pub struct DetectorArgs {
    /// Number of angles, evenly over 360 degrees.
    #[arg(long, default_value_t = 256)]
    pub angles: u32,
    /// Explicit angles in degrees (replaces --angles).
    #[arg(long, value_delimiter = ',')]
    pub angle_list: Option<Vec<f64>>,
    /// Detector "Nu,Nv".
    #[arg(long, value_delimiter = ',', default_values_t = [128, 128])]
    pub detector: Vec<u32>,
    /// Pixel pitch "du,dv". Default: the detector spans [-1, 1] in u, square pixels.
    #[arg(long, value_delimiter = ',')]
    pub pixel_size: Option<Vec<f64>>,
    /// Centre offset "u,v".
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.0])]
    pub center_offset: Vec<f64>,
}

impl DetectorArgs {
    /// The acquisition these flags describe, checked.
    pub fn geometry(&self) -> Result<ParallelBeam> {
        count("--detector", &self.detector, 2)?;
        count("--center-offset", &self.center_offset, 2)?;
        if let Some(p) = &self.pixel_size {
            count("--pixel-size", p, 2)?;
        }
        let [nu, nv] = [self.detector[0], self.detector[1]];
        ensure!(
            nu > 0 && nv > 0,
            "--detector {nu},{nv}: both must be positive"
        );
        let pixel_size = match &self.pixel_size {
            Some(p) => [p[0], p[1]],
            None => [2.0 / f64::from(nu), 2.0 / f64::from(nu)],
        };
        let angles = match &self.angle_list {
            Some(list) => list.iter().map(|d| d.to_radians()).collect(),
            None => {
                ensure!(self.angles > 0, "--angles must be at least 1");
                ParallelBeam::full_circle(self.angles)
            }
        };
        let geometry = ParallelBeam {
            angles,
            nu,
            nv,
            pixel_size,
            center_offset: [self.center_offset[0], self.center_offset[1]],
        };
        geometry.validate()?;
        Ok(geometry)
    }
}

#[derive(Args)]
pub struct SimulateArgs {
    /// Output projection stack (NAME.raw + NAME.json).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Replace outputs that exist (without it an existing output is
    /// refused and nothing is written).
    #[arg(long)]
    pub overwrite: bool,
    /// `shepp-logan`, `small-spheres` (radius 2 pixel pitches), a phantom
    /// file (one ellipsoid per line: a b c x0 y0 z0 phi rho), `blobs` (five
    /// Gaussian blobs, exact line integrals), `blobs:FILE` (one blob per
    /// line: x0 y0 z0 sigma amplitude) or `marschner-lobb` (the windowed
    /// Marschner-Lobb signal, integrals by Gauss-Legendre to ~1e-13).
    #[arg(long, default_value = "shepp-logan")]
    pub phantom: String,
    #[command(flatten)]
    pub detector: DetectorArgs,
    /// Each datum is the mean of r x r rays through its pixel.
    #[arg(long, default_value_t = 1)]
    pub rays_per_pixel: u32,
    /// Per-view geometry: one view per line, the 12 numbers of ASTRA's
    /// parallel3d_vec (ray, detector centre, u and v pixel steps), on the
    /// --detector's pixels; replaces --angles, --angle-list, --pixel-size
    /// and --center-offset. Reconstruct with the same --geometry.
    #[arg(long = "geometry", value_name = "FILE", conflicts_with_all = ["angles", "angle_list", "pixel_size", "center_offset", "mu_phantom", "collimator"])]
    pub vectors: Option<PathBuf>,
    /// Poisson noise with count scale n: datum = Poisson(n p) / n.
    #[arg(long, conflicts_with = "psnr")]
    pub counts: Option<f64>,
    /// Poisson noise at this PSNR in dB (the paper: 32.9 and 22.9).
    #[arg(long)]
    pub psnr: Option<f64>,
    /// Seed of the noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also write the phantom point-sampled on a lattice to this volume.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Attenuation: a phantom (file or name, as --phantom) whose densities
    /// are mu; the data are then the exact attenuated line integrals
    /// (photons travel to the detector along +e_d).
    #[arg(long)]
    pub mu_phantom: Option<String>,
    /// Also write the mu phantom point-sampled on the --truth lattice to
    /// this volume (for `reconstruct --attenuation`).
    #[arg(long, requires = "mu_phantom")]
    pub mu_truth: Option<PathBuf>,
    /// Add a uniform background (scatter, randoms) of this fraction of the
    /// mean datum before the noise, and write it to NAME-background (for
    /// `reconstruct --background`).
    #[arg(long)]
    pub background_fraction: Option<f64>,
    /// Blur the data by the collimator-detector response of parallel-hole
    /// SPECT, sigma(d) = sqrt(SIGMA0^2 + (SLOPE d)^2) at distance d from the
    /// detector face (exact integrals per thin depth slab, each blurred by
    /// its own sigma); needs --radius. The sidecar records the orbit's
    /// radii (for `reconstruct --collimator`).
    #[arg(long, value_name = "SIGMA0,SLOPE", requires = "radius")]
    pub collimator: Option<String>,
    /// The detector face's distance from the rotation axis for
    /// --collimator.
    #[arg(long, value_name = "R", requires = "collimator")]
    pub radius: Option<f64>,
    #[command(flatten)]
    pub lattice: LatticeArgs,
}

pub fn run(args: &SimulateArgs) -> Result<()> {
    let background_path = crate::io::sibling(&args.output, "-background");
    let mut planned = vec![crate::io::output_paths(&args.output)];
    planned.extend(args.truth.as_deref().map(crate::io::output_paths));
    planned.extend(args.mu_truth.as_deref().map(crate::io::output_paths));
    if args.background_fraction.is_some() {
        planned.push(crate::io::output_paths(&background_path));
    }
    let planned: Vec<&std::path::Path> = planned
        .iter()
        .flat_map(|(data, sidecar)| [data.as_path(), sidecar.as_path()])
        .collect();
    crate::io::refuse_existing(&planned, args.overwrite, "pass --overwrite")?;
    let mut geometry = args.detector.geometry()?;
    let vectors = match &args.vectors {
        Some(file) => {
            let vectors = crate::model::vectors::ViewVectors::read(file)?;
            geometry = vectors
                .nominal(geometry.nu, geometry.nv)
                .map_err(|e| anyhow::anyhow!("--geometry {}: {e:#}", file.display()))?;
            Some(vectors)
        }
        None => None,
    };
    let [nu, nv] = [geometry.nu, geometry.nv];
    let pixel_size = geometry.pixel_size;
    ensure!(
        (1..=64).contains(&args.rays_per_pixel),
        "--rays-per-pixel {}: must be 1 to 64",
        args.rays_per_pixel
    );
    let object = TestObject::from_name(&args.phantom, pixel_size[0])?;
    let phantom = match object.ellipsoids() {
        Some(p) => p.clone(),
        None => {
            ensure!(
                args.mu_phantom.is_none() && args.collimator.is_none(),
                "--phantom {}: {} have precise integrals for the plain line integrals only, \
                 not with --mu-phantom or --collimator",
                args.phantom,
                object.describe()
            );
            Phantom { ellipsoids: vec![] }
        }
    };
    let mu = match &args.mu_phantom {
        Some(name) => {
            let mu = Phantom::from_name(name, pixel_size[0])
                .map_err(|e| anyhow::anyhow!("--mu-phantom: {e:#}"))?;
            if let Some(e) = mu.ellipsoids.iter().find(|e| e.density < 0.0) {
                anyhow::bail!(
                    "--mu-phantom {name}: an ellipsoid of density {} (mu is non-negative, and \
                     the densities of overlapping ellipsoids add)",
                    e.density
                );
            }
            Some(mu)
        }
        None => None,
    };
    let orbit = crate::job::reconstruct::read_collimator(
        args.collimator.as_deref(),
        args.radius,
        None,
        &args.output,
        &|text| println!("{text}"),
    )?;
    let mut clean = match (&orbit, &mu) {
        (Some((o, radii)), mu) => phantom.project_collimated(
            mu.as_ref(),
            &geometry,
            args.rays_per_pixel,
            o.collimator,
            radii,
        )?,
        (None, Some(mu)) => phantom.project_attenuated(mu, &geometry, args.rays_per_pixel),
        (None, None) => match &vectors {
            Some(v) => object.project_views(v, geometry.nu, geometry.nv, args.rays_per_pixel),
            None => object.project(&geometry, args.rays_per_pixel),
        },
    };
    let mut extra = serde_json::json!({
        "phantom": args.phantom,
        "object": object.describe(),
        "rays_per_pixel": args.rays_per_pixel,
        "mu_phantom": args.mu_phantom,
        "collimator": args.collimator,
        "geometry_file": args.vectors,
    });
    if let Some(fraction) = args.background_fraction {
        ensure!(
            fraction.is_finite() && fraction >= 0.0,
            "--background-fraction {fraction}: must be finite and non-negative"
        );
        let level = fraction * clean.iter().sum::<f64>() / clean.len() as f64;
        for v in &mut clean {
            *v += level;
        }
        let background = vec![level as f32; clean.len()];
        let (raw, _) = crate::io::write_projections(
            &background_path,
            &geometry,
            &background,
            &format!("uniform background, {fraction} of the mean datum"),
            None,
        )?;
        extra["background"] = serde_json::json!({"fraction": fraction, "level": level});
        println!(
            "background {level:.6e} per datum written to {}",
            raw.display()
        );
    }
    let data = match (args.counts, args.psnr) {
        (Some(n), _) => {
            let noisy = crate::model::simulate::poisson_noise(&clean, n, args.seed)?;
            let realised = crate::model::simulate::psnr(&clean, &noisy);
            extra["noise"] = serde_json::json!({"model": "Poisson(n p)/n", "n": n, "seed": args.seed, "psnr_db": realised});
            println!("Poisson noise at n = {n:.4e}: PSNR {realised:.2} dB");
            noisy
        }
        (None, Some(db)) => {
            let (n, noisy, realised) =
                crate::model::simulate::noise_for_psnr(&clean, db, args.seed)?;
            extra["noise"] = serde_json::json!({"model": "Poisson(n p)/n", "n": n, "seed": args.seed, "psnr_db": realised, "target_psnr_db": db});
            println!("Poisson noise for {db} dB: n = {n:.4e}, realised PSNR {realised:.3} dB");
            noisy
        }
        (None, None) => clean,
    };
    let data32: Vec<f32> = data.iter().map(|&v| v as f32).collect();
    let (raw, json) = crate::io::write_projections(
        &args.output,
        &geometry,
        &data32,
        &format!("simulated projections of {}", args.phantom),
        Some(extra),
    )?;
    if let Some((_, radii)) = &orbit {
        crate::io::set_orbit_radii(&args.output, &vec![radii[0]; geometry.angles.len()])?;
    }
    println!(
        "wrote {} angles of {nu} x {nv} to {} and {}",
        geometry.angles.len(),
        raw.display(),
        json.display()
    );
    let lattice = || choose_lattice(&args.lattice, &geometry);
    if let (Some(path), Some(mu)) = (&args.mu_truth, &mu) {
        let lattice = lattice()?;
        let values: Vec<f32> = mu.sample(&lattice).iter().map(|&v| v as f32).collect();
        let (raw, _) = crate::io::write_volume(
            path,
            &lattice,
            &values,
            "attenuation mu point-sampled on the lattice",
            Some(serde_json::json!({"mu_phantom": args.mu_phantom})),
        )?;
        println!(
            "wrote mu on {} {:?} to {}",
            lattice.kind.name(),
            lattice.dims,
            raw.display()
        );
    }
    if let Some(truth) = &args.truth {
        let lattice = lattice()?;
        let values: Vec<f32> = object.sample(&lattice).iter().map(|&v| v as f32).collect();
        let (raw, json) = crate::io::write_volume(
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
