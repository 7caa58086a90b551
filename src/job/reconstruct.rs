//! A reconstruction from a projection file: MLEM, writing the volume, its
//! sidecar and the iteration log; what `vkem reconstruct` and every scan of
//! `vkem batch` run. The start (`--initial`) is parsed by
//! [`StartSpec::parse`], the sidecar's run record built by
//! [`run_record`]; both are library functions the tests call directly.

use super::options::{check_validation, choose_lattice, device_selectors, open_device};
use super::options::{progress, step, DeviceArgs};
use super::Request;
use crate::engine::{
    Engine, EngineOptions, LikelihoodSchedule, MemoryPlan, MlemResult, MlemSettings, SlabEngine,
};
use crate::mlem::{IterationRecord, PhaseSeconds};
use crate::model::geometry::Sampling;
use crate::model::phantom::Phantom;
use crate::vk::Device;
use anyhow::{bail, ensure, Context, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn write_log(path: &Path, records: &[IterationRecord]) -> Result<()> {
    let mut text = String::from(IterationRecord::CSV_HEADER);
    text.push('\n');
    for r in records {
        text.push_str(&r.csv_row());
        text.push('\n');
    }
    crate::io::write_atomic(path, text.as_bytes())
}

/// The start of a reconstruction, as `--initial` gives it.
#[derive(Clone, Debug, PartialEq)]
pub enum StartSpec {
    /// A positive, finite constant.
    Constant(f32),
    /// The constant whose projection has the data's total counts (`matched`).
    CountMatched,
    /// A volume file on the reconstruction's lattice.
    Volume(PathBuf),
}

impl StartSpec {
    /// Parses `--initial`: a positive number, `matched`, or an existing
    /// volume (its data file or its sidecar).
    pub fn parse(text: &str) -> Result<StartSpec> {
        if text == "matched" {
            return Ok(StartSpec::CountMatched);
        }
        match text.parse::<f32>() {
            Ok(x) if x.is_finite() && x > 0.0 => Ok(StartSpec::Constant(x)),
            Ok(_) => bail!("--initial {text:?}: a start value must be positive and finite"),
            Err(_)
                if Path::new(text).exists()
                    || crate::io::sibling(Path::new(text), ".json").exists() =>
            {
                Ok(StartSpec::Volume(PathBuf::from(text)))
            }
            Err(_) => bail!(
                "--initial {text:?}: expected a positive number, \"matched\" or a volume file \
                 (no such file)"
            ),
        }
    }
}

/// What the output's sidecar records of a reconstruction (under `"vkem"`).
pub struct RunRecord<'a> {
    pub iterations: u32,
    pub step: f64,
    /// The start: its value, or the path of the start volume.
    pub initial: serde_json::Value,
    pub kernel: crate::model::kernel::Kernel,
    pub model: crate::model::chord::Model,
    pub rays_per_pixel: u32,
    pub subsets: u32,
    /// `box` or `cylinder`.
    pub fov: &'a str,
    pub back: crate::model::kernel::BackProjector,
    pub negative_values_clamped: u64,
    pub projections: &'a Path,
    pub device: &'a str,
}

/// The sidecar's record of a run.
pub fn run_record(r: &RunRecord) -> serde_json::Value {
    serde_json::json!({
        "iterations": r.iterations,
        // The chord model has no step.
        "step": (r.model == crate::model::chord::Model::Sampled).then_some(r.step),
        "initial": r.initial,
        "forward": r.kernel.name(),
        "model": r.model.name(),
        "rays_per_pixel": r.rays_per_pixel,
        "subsets": r.subsets,
        "fov": r.fov,
        "back": r.back.name(),
        "negative_values_clamped": r.negative_values_clamped,
        "projections": r.projections.display().to_string(),
        "device": r.device,
    })
}

/// The forward model of a run: `--model` if given, else the chord model
/// for nearest neighbour without a step (exact, and in `vkem bench` both
/// more accurate and faster than the ray march at du / 2), else the
/// sampled one.
pub fn choose_model(
    name: Option<&str>,
    kernel: crate::model::kernel::Kernel,
    step_given: bool,
) -> Result<crate::model::chord::Model> {
    choose_model_on(name, kernel, step_given, false)
}

/// [`choose_model`] on a per-view geometry (`per_view`), which runs the
/// sampled model only: it is then the default, and the chord model is
/// refused.
pub fn choose_model_on(
    name: Option<&str>,
    kernel: crate::model::kernel::Kernel,
    step_given: bool,
    per_view: bool,
) -> Result<crate::model::chord::Model> {
    use crate::model::chord::Model;
    let model = match name {
        Some(n) => Model::parse(n).map_err(|e| anyhow::anyhow!("--model: {e}"))?,
        None if kernel == crate::model::kernel::Kernel::Nearest && !step_given && !per_view => {
            Model::Chord
        }
        None => Model::Sampled,
    };
    ensure!(
        model == Model::Sampled || !per_view,
        "--model chord: a per-view geometry (--geometry) runs the sampled model only (the \
         chord model's cell walk is written for rays that stay in a plane z = v)"
    );
    ensure!(
        model == Model::Sampled || !step_given,
        "--step: the chord model has no step (it integrates each cell's chord exactly); \
         use --model sampled to march with a step"
    );
    ensure!(
        model == Model::Sampled || kernel == crate::model::kernel::Kernel::Nearest,
        "--model chord: the chord model exists for --forward nn only, not {}",
        kernel.name()
    );
    Ok(model)
}

/// Which lattice points lie in the cylindrical field of view: within the
/// detector's reach at every angle, x^2 + y^2 <= R^2 with R the smaller
/// distance of the detector's two edges from the rotation axis.
pub fn cylinder_mask(
    lattice: &crate::model::lattice::Lattice,
    geometry: &crate::model::geometry::ParallelBeam,
) -> Vec<bool> {
    let half = geometry.pixel_size[0] / 2.0;
    let reach = (geometry.u(0) - half)
        .abs()
        .min((geometry.u(geometry.nu - 1) + half).abs());
    (0..lattice.len())
        .map(|j| {
            let x = lattice.position(lattice.texel(j));
            x[0].hypot(x[1]) <= reach
        })
        .collect()
}

/// A projection-shaped term of the data model (`--background`,
/// `--factors`), if given: a vkem projection file or a TIFF stack or
/// folder with the data's shape, finite and non-negative. A term that is
/// `plain` everywhere (1 for factors, 0 for a background) is the plain
/// model, run as it (bit for bit): `None`, with `note` said.
fn read_term(
    path: Option<&Path>,
    geometry: &crate::model::geometry::ParallelBeam,
    what: &str,
    (plain, note): (f32, &str),
    say: &dyn Fn(String),
) -> Result<Option<Vec<f32>>> {
    let Some(path) = path else {
        return Ok(None);
    };
    let want = [geometry.nu, geometry.nv, geometry.angles.len() as u32];
    let (shape, values) = if super::scan::is_image_stack(path) {
        crate::io::tiff::read_projection_images(path)
            .map_err(|e| anyhow::anyhow!("{what} {}: {e:#}", path.display()))?
    } else {
        let (g, values, _) =
            crate::io::read_projections_with(path, crate::io::NegativeData::Reject)
                .map_err(|e| anyhow::anyhow!("{what} {}: {e:#}", path.display()))?;
        ([g.nu, g.nv, g.angles.len() as u32], values)
    };
    ensure!(
        shape == want,
        "{what} {}: {} x {} pixels x {} angles, the data {} x {} x {}",
        path.display(),
        shape[0],
        shape[1],
        shape[2],
        want[0],
        want[1],
        want[2]
    );
    crate::io::check_non_negative(&format!("{what} {}", path.display()), &values)?;
    if values.iter().all(|&v| v == plain) {
        say(format!("{what} {}: {note}", path.display()));
        return Ok(None);
    }
    Ok(Some(values))
}

/// The per-ray factors (`--factors`) and the background (`--background`)
/// of the data model, each as [`read_term`] reads it.
pub(crate) type DataTerms = (Option<Vec<f32>>, Option<Vec<f32>>);

/// `--factors` and `--background` (see [`DataTerms`]).
pub(crate) fn read_data_terms(
    factors: Option<&Path>,
    background: Option<&Path>,
    geometry: &crate::model::geometry::ParallelBeam,
    say: &dyn Fn(String),
) -> Result<DataTerms> {
    Ok((
        read_term(
            factors,
            geometry,
            "--factors",
            (1.0, "every factor is 1"),
            say,
        )?,
        read_term(
            background,
            geometry,
            "--background",
            (0.0, "0 everywhere"),
            say,
        )?,
    ))
}

/// The collimator response (`--collimator SIGMA0,SLOPE`) and its orbit:
/// `--radius R` for every view, else the per-view radii already read with
/// the projections (`known`: a camera's file), else those of the
/// projection file `projections` ([`crate::io::read_orbit_radii`]); `None`
/// without `--collimator` or with `0,0` (no blur: the plain pair).
pub(crate) fn read_collimator(
    collimator: Option<&str>,
    radius: Option<f64>,
    known: Option<&[f64]>,
    projections: &Path,
    say: &dyn Fn(String),
) -> Result<Option<(crate::model::collimator::CollimatorOrbit, Vec<f64>)>> {
    let Some(text) = collimator else {
        ensure!(
            radius.is_none(),
            "--radius {}: the orbit's radius is for --collimator, which is not given",
            radius.unwrap_or_default()
        );
        return Ok(None);
    };
    let values: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| anyhow::anyhow!("--collimator {text}: expected SIGMA0,SLOPE (two numbers)"))?;
    ensure!(
        values.len() == 2,
        "--collimator {text}: expected SIGMA0,SLOPE (two numbers), found {}",
        values.len()
    );
    if values == [0.0, 0.0] {
        say(format!("--collimator {text}: no blur (the plain pair)"));
        return Ok(None);
    }
    let c = crate::model::collimator::Collimator::new(values[0], values[1])
        .map_err(|e| anyhow::anyhow!("--collimator {text}: {e:#}"))?;
    let radii = match (radius, known) {
        (Some(r), _) => {
            ensure!(
                r.is_finite() && r > 0.0,
                "--radius {r}: must be a positive distance"
            );
            vec![r]
        }
        (None, Some(known)) => known.to_vec(),
        (None, None) => crate::io::read_orbit_radii(projections)?.ok_or_else(|| {
            anyhow::anyhow!(
                "--collimator needs the orbit: --radius R, or per-view radii in the sidecar of \
                 {} (field \"radii\"; a DICOM file's Radial Position)",
                projections.display()
            )
        })?,
    };
    say(format!(
        "--collimator: sigma(d) = sqrt({}^2 + ({} d)^2), the detector face {}",
        c.sigma0,
        c.slope,
        if radii.len() == 1 {
            format!("at {} from the axis", radii[0])
        } else {
            format!("at the projections' {} per-view radii", radii.len())
        }
    ));
    let orbit = crate::model::collimator::CollimatorOrbit {
        collimator: c,
        radius: radii[0],
    };
    Ok(Some((orbit, radii)))
}

/// The image-space PSF (`--psf FWHM`), if given, checked against the
/// lattice (its kernel's reach in spacings); a FWHM of 0 is the plain pair.
pub(crate) fn read_psf(
    fwhm: Option<f64>,
    lattice: &crate::model::lattice::Lattice,
    say: &dyn Fn(String),
) -> Result<Option<crate::model::psf::Psf>> {
    let Some(fwhm) = fwhm else { return Ok(None) };
    if fwhm == 0.0 {
        say("--psf 0: no blur (the plain pair)".to_string());
        return Ok(None);
    }
    let context = |e: anyhow::Error| anyhow::anyhow!("--psf {fwhm}: {e:#}");
    let psf = crate::model::psf::Psf::new(fwhm).map_err(context)?;
    let weights = psf.weights(lattice).map_err(context)?;
    say(format!(
        "--psf {fwhm}: a Gaussian of {:.3} lattice spacings FWHM, kernel radius {}",
        fwhm / lattice.spacing,
        weights.radius
    ));
    Ok(Some(psf))
}

/// The prior of MAP reconstruction (`--prior`, `--beta`, `--rdp-gamma`,
/// `--rdp-epsilon`), if given, checked.
pub(crate) fn read_prior(
    args: &Request,
    say: &dyn Fn(String),
) -> Result<Option<crate::model::prior::Prior>> {
    use crate::model::prior::{Prior, PriorKind};
    let (Some(name), Some(beta)) = (args.prior.as_deref(), args.beta) else {
        ensure!(
            args.prior.is_none() && args.beta.is_none(),
            "--prior and --beta go together"
        );
        return Ok(None);
    };
    let kind = match name {
        "quadratic" => PriorKind::Quadratic,
        "rdp" => PriorKind::RelativeDifference {
            gamma: args.rdp_gamma,
            epsilon: args.rdp_epsilon,
        },
        other => bail!("--prior {other}: expected quadratic or rdp"),
    };
    let prior = Prior::new(kind, beta).map_err(|e| anyhow::anyhow!("--prior {name}: {e:#}"))?;
    say(format!(
        "--prior {name} --beta {beta}: MAP{} on the lattice's natural neighbourhood, weights by \
         inverse distance",
        match kind {
            PriorKind::RelativeDifference { gamma, epsilon } => {
                format!(" (gamma {gamma}, epsilon {epsilon})")
            }
            PriorKind::Quadratic => String::new(),
        }
    ));
    Ok(Some(prior))
}

/// The attenuation map (`--attenuation`), if given: a volume on a CC grid
/// of its own, finite and non-negative, resampled onto `lattice`
/// ([`crate::model::attenuation::resample_onto`]), or a folder of a CT
/// series placed by the camera's DICOM file and turned into mu by the
/// bilinear model ([`crate::io::ct`]; the field of view it must cover is
/// the one `geometry`, the run's, sees; `energies` are `--emission-energy`
/// and `--ct-effective-energy`). A map of zeros is the plain pair, run as
/// it (bit for bit): `None`, with a note said.
pub(crate) fn read_attenuation(
    path: Option<&Path>,
    lattice: &crate::model::lattice::Lattice,
    geometry: &crate::model::geometry::ParallelBeam,
    camera: Option<(&crate::io::dicom::NmProjections, usize)>,
    energies: [Option<f64>; 2],
    say: &dyn Fn(String),
) -> Result<Option<Vec<f32>>> {
    let Some(path) = path else {
        return Ok(None);
    };
    if crate::io::ct::is_dicom_folder(path) {
        let Some((nm, peak)) = camera else {
            bail!(
                "--attenuation {}: a CT series is placed and converted by a camera's DICOM NM \
                 projections (their patient position and photopeak); with other projections \
                 give mu as a volume (vkem's files, NIfTI or MHA)",
                path.display()
            );
        };
        let emission = match energies[0].or_else(|| nm.energy_kev(peak)) {
            Some(e) => e,
            None => bail!(
                "--attenuation {}: the photopeak's energy is not in {}: give --emission-energy KEV",
                path.display(),
                nm.file.display()
            ),
        };
        let ct = crate::io::ct::read_ct_series(path)?;
        let effective = match energies[1].or(ct.kvp.map(|k| k / 2.0)) {
            Some(e) => e,
            None => bail!(
                "--attenuation {}: the CT's KVP (0018,0060) is not given: give \
                 --ct-effective-energy KEV",
                path.display()
            ),
        };
        let conversion = crate::io::ct::HuToMu::new(emission, effective)
            .map_err(|e| anyhow::anyhow!("--attenuation {}: {e:#}", path.display()))?;
        let seen = cylinder_mask(lattice, geometry);
        let (mu, line) = crate::io::ct::ct_attenuation(&ct, nm, &conversion, lattice, &seen)?;
        say(line);
        return Ok(Some(mu));
    }
    ensure!(
        energies.iter().all(Option::is_none),
        "--emission-energy and --ct-effective-energy convert a CT series; {} is a map of mu",
        path.display()
    );
    let name = path.display();
    let (grid, values) =
        crate::io::read_volume(path).map_err(|e| anyhow::anyhow!("--attenuation {name}: {e:#}"))?;
    crate::io::check_non_negative(&format!("--attenuation {name}"), &values)?;
    let mu = crate::model::attenuation::resample_onto(&grid, &values, lattice)
        .map_err(|e| anyhow::anyhow!("--attenuation {name}: {e:#}"))?;
    if mu.iter().all(|&v| v == 0.0) {
        say(format!(
            "--attenuation {name}: 0 on the reconstruction's lattice (no attenuation)"
        ));
        return Ok(None);
    }
    if grid != *lattice {
        let peak = mu.iter().copied().fold(0.0f32, f32::max);
        say(format!(
            "--attenuation {name}: {:?} voxels of {} resampled onto the lattice (largest mu {peak})",
            grid.dims, grid.spacing
        ));
    }
    Ok(Some(mu))
}

/// The start as the run uses it.
enum Start {
    Constant(f32),
    Volume(Vec<f32>),
}

/// How a run holds its problem, from `--slabs` and the devices (more than
/// one with `--devices`): whole (`None`) or in `n` slabs, with the memory
/// plan of what a device holds (the whole problem's, or one window's).
fn hold(
    devices: &[Arc<Device>],
    parts: u32,
    sampling: &Sampling,
    options: &EngineOptions,
    radii: Option<&[f64]>,
    slabs: &str,
    say: impl Fn(String),
) -> Result<(MemoryPlan, Option<u32>)> {
    let whole = || Engine::plan(&devices[0], sampling, options, radii);
    let spread = devices.len() > 1 || parts > 1;
    // What the problem is spread over, for the messages, and the slabs'
    // multiple that gives each device an equal share.
    let multiple = parts * devices.len() as u32;
    let spread_over = if parts > 1 {
        format!("{parts} parts of {} device(s) each", devices.len())
    } else {
        format!("{} devices", devices.len())
    };
    match slabs {
        "auto" => {
            if !spread {
                let plan = whole()?;
                if plan.fits() {
                    return Ok((plan, None));
                }
                if let Some(what) = crate::engine::slabs::unsplittable(sampling, options) {
                    say(format!(
                        "the problem does not fit the device, and cannot be split into slabs \
                         with {what}"
                    ));
                    return Ok((plan, None));
                }
            } else if let Some(what) = crate::engine::slabs::unsplittable(sampling, options) {
                bail!(
                    "{}: the problem cannot be spread over {spread_over}, as it cannot be split \
                     into slabs with {what}",
                    if parts > 1 { "--slab" } else { "--devices" },
                );
            }
            let (split, plan) = SlabEngine::fewest_slabs_across(
                devices, sampling, options, multiple,
            )
            .map_err(|e| {
                if spread {
                    e.context(spread_over.clone())
                } else {
                    e
                }
            })?;
            let n = split.windows.len() as u32;
            Ok((plan, (n > 1).then_some(n)))
        }
        text => {
            let n: u32 =
                text.parse().ok().filter(|&n| n >= 1).with_context(|| {
                    format!("--slabs {text:?}: expected auto or a count from 1")
                })?;
            if n == 1 && !spread {
                return Ok((whole()?, None));
            }
            ensure!(
                n >= multiple,
                "--slabs {n}: {spread_over} need at least {multiple} slabs (a slab a device)"
            );
            let (_, plan) = SlabEngine::plan_across(devices, sampling, options, n)
                .map_err(|e| anyhow::anyhow!("--slabs {n}: {e}"))?;
            Ok((plan, Some(n)))
        }
    }
}

/// Which part of a problem spread over processes a run is (`--slab`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Part {
    pub index: u32,
    pub count: u32,
}

impl Part {
    /// From `--slab I/N` or `auto` (the environment `env` reads: an srun
    /// step's, a Slurm array's or a Kubernetes Indexed Job's).
    pub fn of(slab: &str, env: impl Fn(&str) -> Option<String>) -> Result<Part> {
        let number = |k: &str| -> Result<Option<u32>> {
            env(k)
                .map(|v| {
                    v.trim()
                        .parse::<u32>()
                        .map_err(|_| anyhow::anyhow!("{k}={v:?} is not a whole number"))
                })
                .transpose()
        };
        let part = if slab == "auto" {
            // An srun step's tasks start together; a batch step (one task)
            // of an array job says SLURM_PROCID=0 too.
            match (number("SLURM_PROCID")?, number("SLURM_NTASKS")?) {
                (Some(index), Some(count)) if count > 1 => Part { index, count },
                _ => {
                    let shard = crate::batch::Shard::from_env(&env, None)?.with_context(|| {
                        "--slab auto: the environment names no part (SLURM_PROCID with \
                         SLURM_NTASKS, SLURM_ARRAY_TASK_ID, or JOB_COMPLETION_INDEX with \
                         VKEM_SHARDS)"
                    })?;
                    Part {
                        index: shard.index as u32,
                        count: shard.count as u32,
                    }
                }
            }
        } else {
            let (i, n) = slab
                .split_once('/')
                .with_context(|| format!("--slab {slab:?}: expected I/N (e.g. 0/4) or auto"))?;
            let parse = |s: &str, what: &str| -> Result<u32> {
                s.trim().parse().map_err(|_| {
                    anyhow::anyhow!("--slab {slab:?}: {what} {s:?} is not a whole number")
                })
            };
            Part {
                index: parse(i, "the index")?,
                count: parse(n, "the count")?,
            }
        };
        ensure!(
            part.index < part.count,
            "--slab {}/{}: needs 0 <= I < N",
            part.index,
            part.count
        );
        ensure!(
            part.count > 1,
            "--slab {}/1: one part is the whole problem; leave --slab out",
            part.index
        );
        Ok(part)
    }

    /// The output a part writes for the run's `output`: OUTPUT.part-I-of-N.
    pub fn output(self, output: &Path) -> PathBuf {
        crate::io::sibling(output, &format!(".part-{}-of-{}", self.index, self.count))
    }
}

/// The engine of a run: whole, or the slabs' (the same calls).
enum Holder<'a> {
    Whole(&'a mut Engine),
    Slabs(&'a mut SlabEngine),
}

impl Holder<'_> {
    fn set_background(&mut self, b: &[f32]) -> Result<()> {
        match self {
            Holder::Whole(e) => e.set_background(b),
            Holder::Slabs(e) if e.is_part() => {
                let b = e.held_rows_of(b).into_owned();
                e.set_background(&b)
            }
            Holder::Slabs(e) => e.set_background(b),
        }
    }

    fn set_truth(&mut self, truth: &[f32], region: Option<&[f32]>) -> Result<()> {
        match self {
            Holder::Whole(e) => e.set_truth(truth, region),
            Holder::Slabs(e) => e.set_truth(truth, region),
        }
    }

    fn count_matched_start(&mut self, data: &[f32]) -> Result<f32> {
        match self {
            Holder::Whole(e) => e.count_matched_start(data),
            Holder::Slabs(e) if e.is_part() => {
                let data = e.held_rows_of(data).into_owned();
                e.count_matched_start(&data)
            }
            Holder::Slabs(e) => e.count_matched_start(data),
        }
    }

    fn sampling(&self) -> &Sampling {
        match self {
            Holder::Whole(e) => e.sampling(),
            Holder::Slabs(e) => e.sampling(),
        }
    }

    fn planned_device_bytes(&self) -> u64 {
        match self {
            Holder::Whole(e) => e.planned_device_bytes(),
            Holder::Slabs(e) => e.planned_device_bytes(),
        }
    }

    fn reconstruct(
        &mut self,
        data: &[f32],
        settings: &MlemSettings,
        progress: impl FnMut(u32, u32),
    ) -> Result<MlemResult> {
        match self {
            Holder::Whole(e) => e.reconstruct(data, settings, progress),
            Holder::Slabs(e) if e.is_part() => {
                let data = e.held_rows_of(data).into_owned();
                let mut r = e.reconstruct(&data, settings, progress)?;
                r.volume = e.owned_of_held(&r.volume).to_vec();
                Ok(r)
            }
            Holder::Slabs(e) => e.reconstruct(data, settings, progress),
        }
    }

    fn reconstruct_from(
        &mut self,
        data: &[f32],
        start: &[f32],
        settings: &MlemSettings,
        progress: impl FnMut(u32, u32),
    ) -> Result<MlemResult> {
        match self {
            Holder::Whole(e) => e.reconstruct_from(data, start, settings, progress),
            Holder::Slabs(e) if e.is_part() => {
                let data = e.held_rows_of(data).into_owned();
                let start = e.held_slices_of(start).to_vec();
                let mut r = e.reconstruct_from(&data, &start, settings, progress)?;
                r.volume = e.owned_of_held(&r.volume).to_vec();
                Ok(r)
            }
            Holder::Slabs(e) => e.reconstruct_from(data, start, settings, progress),
        }
    }
}

/// Runs `vkem reconstruct`.
pub fn run(args: &Request) -> Result<()> {
    let mut r = match &args.devices {
        None => Reconstructor::new(open_device(&args.device)?, None, false),
        Some(list) => {
            let devices = device_selectors(list)?
                .into_iter()
                .map(|selector| {
                    open_device(&DeviceArgs {
                        device: Some(selector),
                        validate: args.device.validate,
                    })
                })
                .collect::<Result<Vec<_>>>()
                .with_context(|| format!("--devices {list:?}"))?;
            Reconstructor::across(devices, false)
        }
    };
    let outcome = r.run(args, None)?;
    // --plan: the plan printed, and the exit status says whether it fits.
    if let Some(plan) = &outcome.plan {
        println!("{}", plan.to_markdown());
        plan.check()?;
    }
    r.finish()
}

/// Where an engine's set-up came from, for one reconstruction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Setup {
    /// A new engine: pipelines built, sensitivities computed.
    Built,
    /// A new engine whose sensitivities came from the disk cache.
    Cached,
    /// The previous reconstruction's engine (same problem and options).
    Reused,
    /// No engine: only its memory plan was computed (`--plan`).
    Planned,
}

impl Setup {
    pub fn name(self) -> &'static str {
        match self {
            Setup::Built => "built",
            Setup::Cached => "cached",
            Setup::Reused => "reused",
            Setup::Planned => "planned",
        }
    }
}

/// What one reconstruction gave.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// Full iterations.
    pub iterations: u32,
    /// Device seconds of the iterations.
    pub device_seconds: f64,
    /// Of the final estimate.
    pub log_likelihood: f64,
    pub setup: Setup,
    /// Where the run's wall time went.
    pub wall: WallSeconds,
    /// With `--plan`: the memory plan, and nothing else was done.
    pub plan: Option<crate::engine::MemoryPlan>,
}

/// When the process began its work (the CLI's `main`), for the wall-time
/// split of a run; unset in a library host.
static PROCESS_START: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();

/// Marks the process's start (the first call wins).
pub fn mark_process_start() {
    let _ = PROCESS_START.set(std::time::Instant::now());
}

/// Where a reconstruction's wall time went, by stage (host clock, seconds):
/// recorded in the sidecar (`vkem.wall_seconds`) and printed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WallSeconds {
    /// From the process's start to this run's (the device opened, the
    /// arguments parsed); 0 after the first run of a process or in a host.
    pub process_start: f64,
    /// Reading the projections and every other input file.
    pub reading: f64,
    /// The engine: resources, pipelines, the data model's terms set (the
    /// attenuation's transmission table filled); 0 when reused.
    pub engine: f64,
    /// The sensitivities (or their load from the cache); 0 when reused.
    pub sensitivities: f64,
    /// The data's and the start's upload and checks.
    pub upload: f64,
    pub iterations: f64,
    /// The estimate's download.
    pub read_back: f64,
    /// The log, the volume and its exports.
    pub writing: f64,
}

impl WallSeconds {
    /// Every stage's seconds together.
    pub fn total(&self) -> f64 {
        self.process_start
            + self.reading
            + self.engine
            + self.sensitivities
            + self.upload
            + self.iterations
            + self.read_back
            + self.writing
    }
}

/// What reconstructions in one process share: the device, the engine of
/// the last problem (its pipelines, resources and sensitivities, reused
/// when the next has the same problem and options) and, for a batch, the
/// on-disk sensitivity cache. `vkem reconstruct` runs one reconstruction,
/// `vkem batch` many.
pub struct Reconstructor {
    device: Arc<Device>,
    /// With `--devices`, every device the slabs are spread over (the
    /// first is `device`).
    devices: Vec<Arc<Device>>,
    engine: Option<(String, Engine)>,
    cache: Option<crate::batch::cache::SensitivityCache>,
    /// Only errors and the progress on a terminal (a batch's scans).
    quiet: bool,
    /// What the progress line on a terminal names (a batch: the scan).
    pub label: String,
    /// How an existing output's error says to replace it (the CLI's flag;
    /// Python's keyword).
    pub overwrite_hint: &'static str,
}

impl Reconstructor {
    pub fn new(
        device: Arc<Device>,
        cache: Option<crate::batch::cache::SensitivityCache>,
        quiet: bool,
    ) -> Self {
        Reconstructor {
            device,
            devices: Vec::new(),
            engine: None,
            cache,
            quiet,
            label: "reconstruct".into(),
            overwrite_hint: "pass --overwrite",
        }
    }

    /// Runs on `devices` (the first the one of its whole problems): every
    /// problem is split into at least a slab a device, spread over them.
    pub fn across(devices: Vec<Arc<Device>>, quiet: bool) -> Self {
        let mut r = Reconstructor::new(devices[0].clone(), None, quiet);
        r.devices = devices;
        r
    }

    pub fn device(&self) -> &Arc<Device> {
        &self.device
    }

    /// The devices the slabs of a split problem go to.
    fn slab_devices(&self) -> &[Arc<Device>] {
        if self.devices.is_empty() {
            std::slice::from_ref(&self.device)
        } else {
            &self.devices
        }
    }

    /// Drops the engine and fails if the validation layer reported an
    /// error on any of its devices.
    pub fn finish(mut self) -> Result<()> {
        self.engine = None;
        check_validation(&self.device)?;
        self.devices.iter().try_for_each(|d| check_validation(d))
    }

    /// The engine for `sampling` and `options`: the last one if it was
    /// built for the same, else a new one with its sensitivities from the
    /// cache where it has them (and stored there where it did not).
    fn engine(
        &mut self,
        sampling: Sampling,
        options: EngineOptions,
        factors: Option<&[f32]>,
        attenuation: Option<&[f32]>,
        radii: Option<&[f64]>,
        wall: &mut WallSeconds,
    ) -> Result<(&mut Engine, Setup)> {
        // The factors and the attenuation decide the sensitivity A_mu^T n:
        // their checksums are part of what an engine and a cached
        // sensitivity are for.
        let factors_key = factors.map(crate::io::values_checksum);
        let mu_key = attenuation.map(crate::io::values_checksum);
        let key = format!("{sampling:?}\n{options:?}\n{factors_key:?}\n{mu_key:?}\n{radii:?}");
        let reuse = matches!(&self.engine, Some((k, _)) if *k == key);
        let setup = if reuse {
            self.device.reset_peak_bytes();
            Setup::Reused
        } else {
            // The old engine's memory goes back before the new one's is
            // taken, and this run's peak starts from there.
            self.engine = None;
            self.device.reset_peak_bytes();
            let clock = std::time::Instant::now();
            let mut engine = match radii {
                Some(r) => Engine::with_orbit(&self.device, sampling.clone(), options, r)?,
                None => Engine::with_options(&self.device, sampling.clone(), options)?,
            };
            if let Some(n) = factors {
                engine.set_ray_factors(n)?;
            }
            if let Some(mu) = attenuation {
                engine.set_attenuation(mu)?;
            }
            wall.engine = clock.elapsed().as_secs_f64();
            let clock = std::time::Instant::now();
            let setup = match &self.cache {
                Some(cache) => {
                    let mut cache_key =
                        crate::batch::cache::sensitivity_key(&self.device, &sampling, &options);
                    if let Some(k) = &factors_key {
                        cache_key.push_str(&format!("\nray factors fnv1a64 {k}"));
                    }
                    if let Some(k) = &mu_key {
                        cache_key.push_str(&format!("\nattenuation fnv1a64 {k}"));
                    }
                    if let Some(r) = radii {
                        cache_key.push_str(&format!("\norbit radii {r:?}"));
                    }
                    if cache.load(&cache_key, &mut engine)? {
                        Setup::Cached
                    } else {
                        let s = engine.sensitivities()?;
                        cache.store(&cache_key, &s)?;
                        Setup::Built
                    }
                }
                None => {
                    // Here rather than in the first reconstruction, so
                    // that its time is its own.
                    engine.prepare_sensitivities()?;
                    Setup::Built
                }
            };
            wall.sensitivities = clock.elapsed().as_secs_f64();
            self.engine = Some((key, engine));
            setup
        };
        let engine = &mut self.engine.as_mut().expect("set above").1;
        Ok((engine, setup))
    }

    /// One reconstruction as `vkem reconstruct` does it; `request`, when
    /// given, is recorded in the sidecar (a batch's scan, for resuming).
    pub fn run(&mut self, args: &Request, request: Option<serde_json::Value>) -> Result<Outcome> {
        self.run_watched(args, request, &mut |_, _| {})
    }

    /// [`Reconstructor::run`], calling `watch(done, total)` after every
    /// submit (where a host checks for a stop and asks for one with
    /// [`crate::interrupt::request`]).
    pub fn run_watched(
        &mut self,
        args: &Request,
        request: Option<serde_json::Value>,
        watch: &mut dyn FnMut(u32, u32),
    ) -> Result<Outcome> {
        let quiet = self.quiet;
        let label = self.label.clone();
        let say = |text: String| {
            if !quiet {
                println!("{text}");
            }
        };
        let run_clock = std::time::Instant::now();
        static FIRST_RUN: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);
        let mut wall = WallSeconds {
            process_start: match PROCESS_START.get() {
                Some(t) if FIRST_RUN.swap(false, std::sync::atomic::Ordering::Relaxed) => {
                    (run_clock - *t).as_secs_f64()
                }
                _ => 0.0,
            },
            ..Default::default()
        };
        ensure!(args.iterations > 0, "--iterations must be at least 1");
        // What clap's `requires` checks on the command line, for requests
        // from options too.
        ensure!(
            args.region.is_none() || args.truth.is_some(),
            "--region needs --truth (the ground truth the region's noise is measured against)"
        );
        // A part of a problem spread over processes writes its own slices
        // as OUTPUT.part-I-of-N, for `vkem stitch`.
        let part = args
            .slab
            .as_deref()
            .map(|s| Part::of(s, |k| std::env::var(k).ok()))
            .transpose()?;
        let output = match part {
            Some(p) => {
                ensure!(
                    args.export.is_empty()
                        && crate::io::medical::MedicalFormat::of_path(&args.output).is_none()
                        && crate::io::DataFormat::of_path(&args.output)
                            == crate::io::DataFormat::Raw,
                    "--slab: a part writes vkem's raw pair (OUTPUT.part-I-of-N.raw and .json); \
                     give the other formats to `vkem stitch` after the parts are done"
                );
                ensure!(
                    args.truth.is_none(),
                    "--truth with --slab: the figures of merit need the whole volume, which no \
                     part holds; compare the stitched volume instead"
                );
                p.output(&args.output)
            }
            None => args.output.clone(),
        };
        let mut exports: Vec<crate::io::medical::MedicalFormat> = args
            .export
            .iter()
            .map(|f| {
                crate::io::medical::MedicalFormat::parse(f)
                    .map_err(|e| anyhow::anyhow!("--export: {e}"))
            })
            .collect::<Result<_>>()?;
        // The output's own name asks for a viewer's format: write it there.
        if let Some(format) = crate::io::medical::MedicalFormat::of_path(&output) {
            if !exports.contains(&format) {
                exports.push(format);
            }
        }
        // Every file the run will write, refused before any work where one
        // exists and --overwrite was not given.
        let (pair_data, pair_sidecar) = crate::io::output_paths(&output);
        let log_path = args
            .log
            .clone()
            .unwrap_or_else(|| crate::io::sibling(&output, ".log.csv"));
        let export_paths: Vec<PathBuf> = exports
            .iter()
            .map(|f| crate::io::sibling(&output, f.extension()))
            .collect();
        let mut planned: Vec<&Path> = vec![&pair_data, &pair_sidecar, &log_path];
        planned.extend(export_paths.iter().map(PathBuf::as_path));
        // A plan writes nothing.
        if !args.plan {
            crate::io::refuse_existing(&planned, args.overwrite, self.overwrite_hint)?;
        }
        ensure!(
            matches!(args.fov.as_str(), "box" | "cylinder"),
            "--fov {:?}: expected \"box\" or \"cylinder\"",
            args.fov
        );
        let negatives = if args.clamp_negative {
            crate::io::NegativeData::Clamp
        } else {
            crate::io::NegativeData::Reject
        };
        // A plan needs the geometry, not the values.
        let scan =
            super::scan::read_scan_with(&args.projections, negatives, &args.geometry, !args.plan)?;
        let (geometry, data, clamped) = (scan.geometry, scan.data, scan.clamped);
        // The geometry as the run used it (the command line may have set it).
        let geometry_record = serde_json::json!({
            "angles": geometry.angles.len(),
            "pixel_size": geometry.pixel_size,
            "center_offset": geometry.center_offset,
            "center_offset_estimated": scan.axis.is_some(),
            "per_view": scan.views.is_some(),
            "geometry_file": args.geometry.vectors,
            "rotation_axis_column": scan.axis.map(|a| a.axis_column()),
            "camera": scan.camera.as_ref().map(|(nm, peak)| super::scan::camera_record(nm, *peak)),
        });
        if let Some(axis) = scan.axis {
            say(format!("--center-offset auto: {}", axis.sentence()));
        }
        if let Some((nm, peak)) = &scan.camera {
            say(super::scan::describe_camera(nm, *peak));
        }
        if clamped > 0 {
            say(format!(
                "{}: {clamped} negative values set to 0 (--clamp-negative)",
                args.projections.display()
            ));
        }
        // The data model's files are inputs too: no output may replace them.
        let term_files: Vec<PathBuf> = args
            .background
            .iter()
            .chain(&args.factors)
            .chain(&args.attenuation)
            .flat_map(|p| crate::io::input_files(p))
            .collect();
        let mut inputs: Vec<&Path> = scan.files.iter().map(PathBuf::as_path).collect();
        inputs.extend(term_files.iter().map(PathBuf::as_path));
        let mut outputs: Vec<&Path> = vec![&pair_data, &pair_sidecar];
        outputs.extend(export_paths.iter().map(PathBuf::as_path));
        crate::io::refuse_overwrite(&inputs, &outputs)?;
        let start_spec = StartSpec::parse(&args.initial)?;
        let lattice = choose_lattice(&args.lattice, &geometry)?;
        let dt = step(args.step, &geometry)?;
        let kernel = crate::model::kernel::Kernel::parse(&args.forward, lattice.kind)
            .map_err(|e| anyhow::anyhow!("--forward: {e}"))?;
        let model = choose_model_on(
            args.model.as_deref(),
            kernel,
            args.step.is_some(),
            scan.views.is_some(),
        )?;
        let back = crate::model::kernel::BackProjector::parse(&args.back)
            .map_err(|e| anyhow::anyhow!("--back: {e}"))?;
        let sampling = Sampling::with_kernel(geometry, lattice.clone(), dt, kernel)?
            .with_model(model)
            .map_err(|e| anyhow::anyhow!("--model: {e}"))?
            .with_rays_per_pixel(args.rays_per_pixel)
            .map_err(|e| anyhow::anyhow!("--rays-per-pixel: {e}"))?;
        let sampling = match &scan.views {
            Some((views, why)) => {
                let file = args.geometry.vectors.as_deref().unwrap_or(Path::new(""));
                say(format!(
                    "--geometry {}: per-view geometry ({why}): every view's own frame places \
                     the samples; the column forms, the occupancy clip and slabs step aside",
                    file.display()
                ));
                sampling
                    .with_views(views)
                    .map_err(|e| anyhow::anyhow!("--geometry {}: {e:#}", file.display()))?
            }
            None => sampling,
        };
        let device = self.device.clone();
        let slab_devices = self.slab_devices().to_vec();
        say(format!(
            "device: {}; lattice {} {:?} (spacing {:.6}), {} angles of {} x {}, {}",
            device.info.name,
            lattice.kind.name(),
            lattice.dims,
            lattice.spacing,
            sampling.geometry.angles.len(),
            sampling.geometry.nu,
            sampling.geometry.nv,
            match model {
                crate::model::chord::Model::Sampled => format!("step {dt:.6}"),
                crate::model::chord::Model::Chord => "chord model".to_string(),
            }
        ));
        let settings = MlemSettings {
            iterations: args.iterations,
            iterations_per_submit: args.iterations_per_submit.max(1),
            log_likelihood: LikelihoodSchedule::from_name(
                &args.log_likelihood,
                "--log-likelihood",
            )?,
            stop: crate::engine::StopRule::parse(args.stop_when.as_deref())?,
            ..Default::default()
        };
        let truth = match &args.truth {
            Some(path) => Some(crate::io::read_volume_on(path, &lattice, "--truth")?),
            None => None,
        };
        let region = match args.region.as_deref() {
            Some("shepp-logan-brain") => {
                Some(Phantom::shepp_logan_brain(&lattice, 3.0 * lattice.spacing))
            }
            Some(path) => Some(crate::io::read_volume_on(
                Path::new(path),
                &lattice,
                "--region",
            )?),
            None => None,
        };
        // The data model's terms (DESIGN section 12).
        if scan.rays_reversed {
            ensure!(
                args.attenuation.is_none() && args.collimator.is_none(),
                "--geometry {}: its rays run against vkem's e_d (ASTRA's convention, ray = (sin t, \
                 -cos t, 0)), so the detector's side is not vkem's: attenuation and the \
                 collimator depend on it; reverse the rays (the direction photons travel to the \
                 detector)",
                args.geometry.vectors.as_deref().unwrap_or(Path::new("")).display()
            );
        }
        if scan.views.is_some() {
            ensure!(
                args.attenuation.is_none() && args.collimator.is_none(),
                "--geometry {}: a per-view geometry runs without --attenuation and --collimator \
                 (the transmission march and the depth planes are written for a circular orbit \
                 about z)",
                args.geometry
                    .vectors
                    .as_deref()
                    .unwrap_or(Path::new(""))
                    .display()
            );
        }
        if let (Some(spec), Some(file)) = (&args.scatter, &args.background) {
            bail!(
                "--scatter {spec} and --background {}: one background, not two",
                file.display()
            );
        }
        let (factors, mut background) = read_data_terms(
            args.factors.as_deref(),
            args.background.as_deref(),
            &sampling.geometry,
            &say,
        )?;
        if let Some(spec) = &args.scatter {
            background =
                super::scan::scatter_estimate(spec, scan.camera.as_ref(), &args.projections, &say)?;
        }
        let attenuation = read_attenuation(
            args.attenuation.as_deref(),
            &lattice,
            &sampling.geometry,
            scan.camera.as_ref().map(|(nm, peak)| (nm, *peak)),
            [args.emission_energy, args.ct_effective_energy],
            &say,
        )?;
        let psf = read_psf(args.psf, &lattice, &say)?;
        if let Some(fwhm) = args.post_filter {
            ensure!(
                fwhm.is_finite() && fwhm > 0.0,
                "--post-filter {fwhm}: the FWHM must be a positive length"
            );
            // A part holds its own slices only: filtered alone, its
            // borders would miss their neighbours' activity.
            ensure!(
                part.is_none(),
                "--post-filter with --slab: a part's slices cannot be filtered alone; filter \
                 the stitched volume"
            );
            say(format!(
                "--post-filter {fwhm}: the final volume smoothed by a Gaussian of {:.3} lattice \
                 spacings FWHM",
                fwhm / lattice.spacing
            ));
        }
        let prior = read_prior(args, &say)?;
        let bsrem = match args.algorithm.as_str() {
            "bsrem" => {
                let r =
                    crate::model::prior::Relaxation::new(args.relaxation, args.relaxation_decay)
                        .map_err(|e| anyhow::anyhow!("--algorithm bsrem: {e:#}"))?;
                say(format!(
                    "--algorithm bsrem: relaxed steps alpha_k = {} / (1 + {} k), clamped at 0",
                    r.initial, r.decay
                ));
                Some(r)
            }
            other => {
                ensure!(
                    other != "osl" || prior.is_some(),
                    "--algorithm osl: one-step-late MAP needs --prior and --beta"
                );
                if prior.is_some() {
                    say(format!(
                        "--algorithm {other} with a prior: one-step-late (OSL) updates"
                    ));
                }
                None
            }
        };
        let collimator = read_collimator(
            args.collimator.as_deref(),
            args.radius,
            scan.camera.as_ref().and_then(|(nm, _)| nm.radii.as_deref()),
            &args.projections,
            &say,
        )?;
        let options = EngineOptions {
            psf,
            prior,
            bsrem,
            collimator: collimator.as_ref().map(|c| c.0),
            ray_factors: factors.is_some(),
            background: background.is_some(),
            attenuation: attenuation.is_some(),
            iterations_per_submit: settings.iterations_per_submit,
            figures_of_merit: truth.is_some(),
            back_projector: back,
            column_gather: !args.per_point_gather,
            column_forward: !args.per_ray_forward,
            subsets: args.subsets,
            skip_zero_points: !args.no_skip_zero,
            clip_rays_to_occupancy: !args.no_ray_clip,
            skip_zero_rays: !args.no_skip_zero_rays,
            pair_opposite_angles: !args.no_opposite_pairs,
            max_device_bytes: args
                .max_device_memory
                .as_deref()
                .map(|t| {
                    crate::engine::plan::parse_bytes(t)
                        .map_err(|e| anyhow::anyhow!("--max-device-memory {e}"))
                })
                .transpose()?,
            ..Default::default()
        };
        wall.reading = run_clock.elapsed().as_secs_f64();
        let radii = collimator.as_ref().map(|c| c.1.as_slice());
        let (plan, slabs) = hold(
            self.slab_devices(),
            part.map_or(1, |p| p.count),
            &sampling,
            &options,
            radii,
            &args.slabs,
            say,
        )?;
        if args.plan {
            return Ok(Outcome {
                iterations: 0,
                device_seconds: 0.0,
                log_likelihood: 0.0,
                setup: Setup::Planned,
                wall,
                plan: Some(plan),
            });
        }
        // Refused here where nothing fits, naming what does not.
        plan.check()?;
        let mut split_engine = None;
        let (mut engine, setup) = match slabs {
            None => {
                let (e, setup) = self.engine(
                    sampling,
                    options,
                    factors.as_deref(),
                    attenuation.as_deref(),
                    radii,
                    &mut wall,
                )?;
                (Holder::Whole(e), setup)
            }
            Some(n) => {
                self.engine = None;
                for d in self.slab_devices() {
                    d.reset_peak_bytes();
                }
                let clock = std::time::Instant::now();
                let mut e = match part {
                    None => SlabEngine::across(self.slab_devices(), sampling, options, n)?,
                    Some(p) => {
                        let dir = args
                            .exchange
                            .clone()
                            .unwrap_or_else(|| crate::io::sibling(&args.output, ".exchange"));
                        let t = args.exchange_timeout;
                        ensure!(
                            t.is_finite() && t > 0.0,
                            "--exchange-timeout {t}: must be a positive number of seconds"
                        );
                        let exchange = crate::engine::DirectoryExchange::new(
                            &dir,
                            p.index,
                            p.count,
                            std::time::Duration::from_secs_f64(t),
                        )?;
                        say(format!(
                            "part {} of {} (--slab), meeting the others in {}",
                            p.index,
                            p.count,
                            dir.display()
                        ));
                        SlabEngine::part(
                            self.slab_devices(),
                            sampling,
                            options,
                            n,
                            Box::new(exchange),
                        )?
                    }
                };
                if let Some(n) = factors.as_deref() {
                    let n = e.held_rows_of(n).into_owned();
                    e.set_ray_factors(&n)?;
                }
                if let Some(mu) = attenuation.as_deref() {
                    let mu = e.held_slices_of(mu).to_vec();
                    e.set_attenuation(&mu)?;
                }
                let w = e.split().summary(e.devices() as u32);
                say(format!(
                    "{} slabs streamed through {}: windows of {} of the {} storage slices (at \
                     most {} a slab's own) and {} of the {} detector rows",
                    w.slabs,
                    match w.devices {
                        1 => "the device".to_string(),
                        d => format!("{d} devices at once"),
                    },
                    w.window_slices,
                    w.slices,
                    w.owned_slices,
                    w.window_rows,
                    e.sampling().geometry.nv
                ));
                wall.engine = clock.elapsed().as_secs_f64();
                let clock = std::time::Instant::now();
                e.prepare_sensitivities()?;
                wall.sensitivities = clock.elapsed().as_secs_f64();
                (Holder::Slabs(split_engine.insert(e)), Setup::Built)
            }
        };
        let engine_ready = std::time::Instant::now();
        if let Some(b) = &background {
            engine.set_background(b)?;
        }
        let (gaps, gap_counts) = crate::engine::unmeasured_rays(factors.as_deref(), &data);
        if gaps > 0 {
            say(format!(
                "--factors: {gaps} rays are not measured (factor 0){}",
                if gap_counts > 0 {
                    format!("; the counts of {gap_counts} of them are left out")
                } else {
                    String::new()
                }
            ));
        }
        let unit = if args.subsets > 1 {
            "sub-iteration"
        } else {
            "iteration"
        };
        if let Some(t) = &truth {
            engine.set_truth(t, region.as_deref())?;
        }
        let start = match start_spec {
            StartSpec::Constant(x) => Start::Constant(x),
            StartSpec::CountMatched => Start::Constant(engine.count_matched_start(&data)?),
            StartSpec::Volume(path) => {
                Start::Volume(crate::io::read_volume_on(&path, &lattice, "--initial")?)
            }
        };
        // The cylindrical field of view: a start of zeros outside it.
        let start = match (args.fov.as_str(), start) {
            ("box", start) => start,
            ("cylinder", start) => {
                let inside = cylinder_mask(&lattice, &engine.sampling().geometry);
                let outside = inside.iter().filter(|&&m| !m).count();
                say(format!(
                    "--fov cylinder: {outside} lattice points outside start and stay at 0"
                ));
                let mut v = match start {
                    Start::Constant(x) => vec![x; lattice.len()],
                    Start::Volume(v) => v,
                };
                for (value, inside) in v.iter_mut().zip(inside) {
                    if !inside {
                        *value = 0.0;
                    }
                }
                Start::Volume(v)
            }
            (other, _) => bail!("--fov {other:?}: expected \"box\" or \"cylinder\""),
        };
        let set_up = engine_ready.elapsed().as_secs_f64();
        let mut result = match &start {
            Start::Constant(initial) => {
                let settings = MlemSettings {
                    initial: *initial,
                    ..settings
                };
                let mut bar = progress(&label, unit);
                engine.reconstruct(&data, &settings, |d, t| {
                    bar(d, t);
                    watch(d, t)
                })?
            }
            Start::Volume(v) => {
                let zeros = v.iter().filter(|&&x| x == 0.0).count();
                if zeros > 0 && args.fov == "box" {
                    say(format!(
                        "--initial {}: {zeros} start values are 0 and stay 0",
                        args.initial
                    ));
                }
                let mut bar = progress(&label, unit);
                engine.reconstruct_from(&data, v, &settings, |d, t| {
                    bar(d, t);
                    watch(d, t)
                })?
            }
        };
        let written_from = std::time::Instant::now();
        if let Some(fwhm) = args.post_filter {
            result.volume = crate::model::post_filter::gaussian(&lattice, &result.volume, fwhm)?;
        }
        wall.upload = set_up + result.wall.prepare;
        wall.iterations = result.wall.iterations;
        wall.read_back = result.wall.read_back;
        let initial = match start {
            Start::Constant(x) => serde_json::json!(x),
            Start::Volume(_) => serde_json::json!(args.initial),
        };
        check_validation(&device)?;
        let log = log_path;
        // The iterations run (a stopping rule may end a run early).
        let ran = result.records.len() as u32 / args.subsets.max(1);
        let mut extra = run_record(&RunRecord {
            iterations: ran,
            step: dt,
            initial,
            kernel,
            model,
            rays_per_pixel: args.rays_per_pixel,
            subsets: args.subsets,
            fov: &args.fov,
            back,
            negative_values_clamped: clamped,
            projections: &args.projections,
            device: &device.info.name,
        });
        // What a resumed batch checks: the request it was made for and the
        // values it holds.
        extra["values_fnv1a64"] = serde_json::json!(crate::io::values_checksum(&result.volume));
        extra["geometry"] = geometry_record;
        extra["stopped"] = serde_json::json!(result.stopped);
        // Where the wall time went, up to the writing (which follows).
        extra["wall_seconds"] = serde_json::json!({
            "process_start": wall.process_start,
            "reading": wall.reading,
            "engine": wall.engine,
            "sensitivities": wall.sensitivities,
            "upload": wall.upload,
            "iterations": wall.iterations,
            "read_back": wall.read_back,
        });
        // The device memory the plan gave and the most the run held
        // (its resources and staging buffers, up to the read-back).
        let planned_bytes = engine.planned_device_bytes();
        // With slabs over several devices, the most one of them held.
        let peak_bytes = match &engine {
            Holder::Slabs(_) => slab_devices
                .iter()
                .map(|d| d.peak_bytes())
                .max()
                .unwrap_or(0),
            Holder::Whole(_) => device.peak_bytes(),
        };
        extra["device_memory"] = serde_json::json!({
            "planned_bytes": planned_bytes,
            "peak_bytes": peak_bytes,
        });
        // How the problem was held: whole (null) or in slabs.
        extra["slabs"] = match &engine {
            Holder::Whole(_) => serde_json::Value::Null,
            Holder::Slabs(e) => {
                let w = e.split().summary(e.devices() as u32);
                serde_json::json!({
                    "slabs": w.slabs,
                    "devices": w.devices,
                    "window_slices": w.window_slices,
                    "window_rows": w.window_rows,
                    "owned_slices_most": w.owned_slices,
                })
            }
        };
        // The data model's terms as given (DESIGN section 12).
        let path_of = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
        extra["data_model"] = serde_json::json!({
            "background": path_of(&args.background),
            "factors": path_of(&args.factors),
            "attenuation": path_of(&args.attenuation),
            "psf_fwhm": args.psf,
            "post_filter_fwhm": args.post_filter,
            "prior": prior.map(|p| match p.kind {
                crate::model::prior::PriorKind::Quadratic => serde_json::json!({
                    "kind": "quadratic", "beta": p.beta,
                }),
                crate::model::prior::PriorKind::RelativeDifference { gamma, epsilon } => serde_json::json!({
                    "kind": "rdp", "beta": p.beta, "gamma": gamma, "epsilon": epsilon,
                }),
            }),
            "algorithm": match bsrem {
                Some(r) => serde_json::json!({
                    "name": "bsrem", "relaxation": r.initial, "relaxation_decay": r.decay,
                }),
                None if prior.is_some() => serde_json::json!({"name": "osl"}),
                None => serde_json::json!({"name": "em"}),
            },
            "collimator": collimator.as_ref().map(|(o, radii)| serde_json::json!({
                "sigma0": o.collimator.sigma0,
                "slope": o.collimator.slope,
                "radii": radii,
            })),
            "unmeasured_rays": gaps,
        });
        if let Some(request) = request {
            extra["request"] = request;
        }
        // A part's volume is its own slices, a lattice of its own.
        let lattice = match (&engine, part) {
            (Holder::Slabs(e), Some(p)) => {
                let own = e.owned_slices();
                let slab = crate::engine::slabs::slab_lattice(&lattice, &own);
                extra["part"] = serde_json::json!({
                    "index": p.index,
                    "count": p.count,
                    "slices": [own.start, own.end],
                    "lattice_dims": lattice.dims,
                    "lattice_origin": lattice.origin,
                });
                slab
            }
            _ => lattice,
        };
        // The log first: a volume with its sidecar is then a complete run.
        write_log(&log, &result.records)?;
        let (raw, json) = crate::io::write_volume(
            &output,
            &lattice,
            &result.volume,
            &format!(
                "MLEM reconstruction ({} forward, {} back-projection)",
                kernel.name(),
                back.name()
            ),
            Some(extra),
        )?;
        let mut exported = Vec::new();
        for path in &export_paths {
            exported.extend(crate::io::medical::write_viewer_volume(
                path,
                &lattice,
                &result.volume,
                "MLEM reconstruction",
            )?);
        }
        let last = result.records.last().expect("at least one iteration");
        let total: f64 = result.records.iter().map(|r| r.seconds).sum();
        // With subsets the start's log-likelihood is not computed (a
        // sub-iteration's correction sees one subset's rays): say the final one.
        let likelihood = if result.initial_log_likelihood.is_finite() {
            format!(
                "log-likelihood {:.6e} -> {:.6e}",
                result.initial_log_likelihood, last.log_likelihood
            )
        } else {
            format!("final log-likelihood {:.6e}", last.log_likelihood)
        };
        say(format!(
            "{ran} iterations in {:.3} s on the device; {likelihood}",
            total
        ));
        match &result.stopped {
            Some(why) => say(why.clone()),
            None if args.stop_when.is_some() => say(format!(
                "ran the maximum of {} iterations (--stop-when {} did not fire)",
                args.iterations,
                args.stop_when.as_deref().unwrap_or("")
            )),
            None => {}
        }
        if let Some(p) = PhaseSeconds::total(&result.records) {
            say(format!(
                "device time by phase: forward {:.3} s, correction {:.3} s, gather {:.3} s, \
             update {:.3} s, figures of merit {:.3} s",
                p.forward, p.correction, p.gather, p.update, p.metrics
            ));
        }
        if let Some(f) = last.figures {
            let variance = f.region_variance.map_or(String::new(), |v| {
                format!(", variance in the region {v:.4e}")
            });
            say(format!(
                "against the truth: RMSE {:.5e}, PSNR {:.2} dB{variance}",
                f.rmse, f.psnr_db
            ));
        }
        say(format!(
            "wrote {}, {} and {}",
            raw.display(),
            json.display(),
            log.display()
        ));
        for path in &exported {
            say(format!("wrote {}", path.display()));
        }
        wall.writing = written_from.elapsed().as_secs_f64();
        let share = |s: f64| 100.0 * s / wall.total().max(1e-12);
        say(format!(
            "wall time {:.3} s: process start {:.3} s, reading {:.3} s, engine {:.3} s, \
             sensitivities {:.3} s, upload {:.3} s, iterations {:.3} s ({:.0}%), read-back {:.3} s, \
             writing {:.3} s",
            wall.total(),
            wall.process_start,
            wall.reading,
            wall.engine,
            wall.sensitivities,
            wall.upload,
            wall.iterations,
            share(wall.iterations),
            wall.read_back,
            wall.writing
        ));
        say(format!(
            "device memory: {} planned for the resources, {} held at most (with the staging \
             buffers)",
            crate::engine::plan::human_bytes(planned_bytes),
            crate::engine::plan::human_bytes(peak_bytes)
        ));
        Ok(Outcome {
            iterations: ran,
            device_seconds: total,
            log_likelihood: last.log_likelihood,
            setup,
            wall,
            plan: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `--slab`'s part from its text or a scheduler's environment, and
    /// what is refused.
    #[test]
    fn parts_come_from_the_flag_or_the_scheduler() {
        let env = crate::batch::fake_env;
        let none = env(&[]);
        assert_eq!(Part::of("2/4", none).unwrap(), Part { index: 2, count: 4 });
        let srun = env(&[("SLURM_PROCID", "3"), ("SLURM_NTASKS", "8")]);
        assert_eq!(Part::of("auto", srun).unwrap(), Part { index: 3, count: 8 });
        // An array job's batch step says SLURM_PROCID=0 of 1: the array counts.
        let array = env(&[
            ("SLURM_PROCID", "0"),
            ("SLURM_NTASKS", "1"),
            ("SLURM_ARRAY_TASK_ID", "5"),
            ("SLURM_ARRAY_TASK_COUNT", "6"),
        ]);
        assert_eq!(
            Part::of("auto", array).unwrap(),
            Part { index: 5, count: 6 }
        );
        let k8s = env(&[("JOB_COMPLETION_INDEX", "1"), ("VKEM_SHARDS", "2")]);
        assert_eq!(Part::of("auto", k8s).unwrap(), Part { index: 1, count: 2 });
        for (text, says) in [
            ("4/4", "needs 0 <= I < N"),
            ("0/1", "one part is the whole problem"),
            ("1", "expected I/N"),
            ("a/2", "the index \"a\""),
        ] {
            let e = Part::of(text, none).unwrap_err().to_string();
            assert!(e.contains(says), "{text}: {e}");
        }
        let e = Part::of("auto", none).unwrap_err().to_string();
        assert!(e.contains("names no part"), "{e}");
        let p = Part { index: 1, count: 3 };
        assert_eq!(
            p.output(Path::new("d/rec.raw")),
            Path::new("d/rec.part-1-of-3")
        );
    }

    #[test]
    fn the_start_is_a_positive_number_matched_or_an_existing_volume() {
        assert_eq!(StartSpec::parse("1").unwrap(), StartSpec::Constant(1.0));
        assert_eq!(
            StartSpec::parse("2.5e-3").unwrap(),
            StartSpec::Constant(2.5e-3)
        );
        assert_eq!(
            StartSpec::parse("matched").unwrap(),
            StartSpec::CountMatched
        );
        for bad in ["0", "-1", "nan", "inf"] {
            let e = StartSpec::parse(bad).unwrap_err().to_string();
            assert!(e.contains("positive and finite"), "{bad}: {e}");
        }
        let e = StartSpec::parse("no/such/volume").unwrap_err().to_string();
        assert!(e.contains("no such file"), "{e}");
        let dir = std::env::temp_dir().join(format!("vkem-start-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("start.json"), "{}").unwrap();
        let name = dir.join("start");
        assert_eq!(
            StartSpec::parse(name.to_str().unwrap()).unwrap(),
            StartSpec::Volume(name.clone())
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn nearest_neighbour_without_a_step_defaults_to_the_chord_model() {
        use crate::model::chord::Model;
        use crate::model::kernel::Kernel;
        assert_eq!(
            choose_model(None, Kernel::Nearest, false).unwrap(),
            Model::Chord
        );
        assert_eq!(
            choose_model(None, Kernel::Nearest, true).unwrap(),
            Model::Sampled
        );
        assert_eq!(
            choose_model(None, Kernel::Trilinear, false).unwrap(),
            Model::Sampled
        );
        let e = choose_model(Some("chord"), Kernel::Nearest, true)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--step"), "{e}");
        let e = choose_model(Some("chord"), Kernel::LinearBox, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("linear-box"), "{e}");
        assert!(choose_model(Some("exact"), Kernel::Nearest, false).is_err());
    }

    #[test]
    fn the_cylinder_keeps_what_every_angle_sees() {
        use crate::model::lattice::{Lattice, LatticeKind};
        let lattice = Lattice::centred(LatticeKind::Cc, [20, 20, 3], 0.1).unwrap();
        // 20 pixels of 0.1 with the centre of rotation 0.2 off: the edges
        // are at -0.8 and 1.2, so the radius is 0.8.
        let geometry = crate::model::geometry::ParallelBeam {
            center_offset: [0.2, 0.0],
            ..crate::model::geometry::ParallelBeam::unit_square(4, 20)
        };
        let geometry = crate::model::geometry::ParallelBeam {
            pixel_size: [0.1, 0.1],
            ..geometry
        };
        let mask = cylinder_mask(&lattice, &geometry);
        for (j, inside) in mask.iter().enumerate() {
            let x = lattice.position(lattice.texel(j));
            assert_eq!(*inside, x[0].hypot(x[1]) <= 0.8 + 1e-12, "{x:?}");
        }
        let outside = mask.iter().filter(|m| !**m).count();
        assert!(outside > 0 && outside < mask.len());
    }

    #[test]
    fn the_run_record_names_the_pair_and_the_input() {
        let r = run_record(&RunRecord {
            iterations: 3,
            step: 0.5,
            initial: serde_json::json!(1.0),
            kernel: crate::model::kernel::Kernel::Nearest,
            model: crate::model::chord::Model::Chord,
            rays_per_pixel: 2,
            subsets: 4,
            fov: "cylinder",
            back: crate::model::kernel::BackProjector::VoxelDriven,
            negative_values_clamped: 7,
            projections: Path::new("in/proj"),
            device: "gpu",
        });
        assert_eq!(r["forward"], "nn");
        assert_eq!(r["model"], "chord");
        assert_eq!(r["fov"], "cylinder");
        assert!(r["step"].is_null(), "the chord model has no step");
        assert_eq!(r["back"], "voxel");
        assert_eq!(r["negative_values_clamped"], 7);
        assert_eq!(r["projections"], "in/proj");
        assert_eq!(r["rays_per_pixel"], 2);
    }
}
