//! The request of one reconstruction: its input, geometry, lattice, model,
//! projector pair, subsets, skips and outputs, with the command line's
//! defaults and help. The CLI parses straight into it; a batch manifest's
//! options and Python's keywords are deserialised straight into it
//! ([`Request::from_options`]), with the same names and the same defaults
//! (the ones written here, on the command line's flags).

use super::options::{DeviceArgs, LatticeArgs};
use super::scan::GeometryArgs;
use anyhow::{anyhow, bail, Result};
use clap::{Args, FromArgMatches, Parser};
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::{Map, Value};
use std::path::PathBuf;

/// One reconstruction, as `vkem reconstruct`'s command line gives it. As
/// options (a manifest's, Python's keywords), every field but the input,
/// the outputs, the device and `overwrite` (which the caller gives), under
/// its flag's name; a switch is `true` or `false`, a number a number, a
/// comma-separated flag a list.
#[derive(Args, Clone, Debug, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", default = "Request::defaults")]
pub struct Request {
    /// Projections: NAME, NAME.raw or NAME.json (vkem's files), a
    /// scanner's multi-page TIFF or folder of one TIFF per angle (sorted by
    /// name, numbers as numbers) with the geometry given below, a camera's
    /// DICOM NM file, or Interfile SPECT projections (NAME.hs).
    #[serde(skip)]
    pub projections: PathBuf,
    #[command(flatten)]
    #[serde(flatten)]
    pub geometry: GeometryArgs,
    /// Output volume: NAME (vkem's NAME.raw + NAME.json), NAME.tif,
    /// NAME.exr, or a viewer's NAME.nii, NAME.nii.gz, NAME.mha or NAME.mhd,
    /// or STIR's NAME.hv (Interfile), which is then written too (BCC as its nearest-neighbour resampling
    /// on a CC grid, as --export); vkem's pair beside it keeps the native
    /// lattice and the run's record.
    #[arg(short, long)]
    #[serde(skip)]
    pub output: PathBuf,
    /// Replace outputs that exist (without it an existing output file is
    /// refused before any work, and nothing is written).
    #[arg(long)]
    #[serde(skip)]
    pub overwrite: bool,
    /// Set negative projection values to 0 (counted, and recorded in the
    /// output's sidecar) instead of refusing the file.
    #[arg(long)]
    pub clamp_negative: bool,
    /// Additive background b of the data model ybar = n (A l) + b
    /// (scatter, randoms; in the data's units): a projection file of the
    /// data's shape (vkem's files or a TIFF stack).
    #[arg(long)]
    pub background: Option<PathBuf>,
    /// The background from a DICOM NM file's own scatter windows: `tew`
    /// (the triple-energy-window estimate from the windows just below and
    /// above the photopeak) or `tew:L,U` (those windows, by number or name;
    /// `tew:L,` or `tew:,U` for one side). Not with --background.
    #[arg(long, value_name = "tew[:L,U]")]
    #[serde(deserialize_with = "super::request::text_of_value", default)]
    pub scatter: Option<String>,
    /// Per-ray multiplicative factors n of the data model (detector
    /// efficiency, decay; 0 where a ray is not measured, a gap): a
    /// projection file of the data's shape. The sensitivity becomes A^T n.
    #[arg(long)]
    pub factors: Option<PathBuf>,
    /// Attenuation map mu inside the projector pair (inverse world length
    /// units; for the box [-1, 1] standing for 20 cm, water at 140 keV is
    /// 1.5): a volume on a CC grid with its own origin and spacing (vkem's
    /// files, NIfTI or MHA), resampled trilinearly onto the reconstruction
    /// lattice. Each point is weighed in each view by its transmission to
    /// the detector.
    #[arg(long)]
    pub attenuation: Option<PathBuf>,
    /// The emission energy (keV) at which a CT series given to
    /// --attenuation is turned into mu. Default: the photopeak window's
    /// centre in the DICOM NM file.
    #[arg(long, value_name = "KEV")]
    pub emission_energy: Option<f64>,
    /// The CT beam's effective energy (keV), at which cortical bone's CT
    /// number is taken in the bilinear HU-to-mu model. Default: half the
    /// series' KVP.
    #[arg(long, value_name = "KEV")]
    pub ct_effective_energy: Option<f64>,
    /// Image-space PSF inside the projector pair (resolution modelling):
    /// an isotropic Gaussian of this full width at half maximum (world
    /// units), applied to the estimate before each forward projection and
    /// after each back-projection; symmetric and sum-keeping, on CC and
    /// BCC. Not with a prefiltered kernel.
    #[arg(long, value_name = "FWHM")]
    pub psf: Option<f64>,
    /// MAP reconstruction with a prior, by one-step-late (OSL) over MLEM or
    /// OSEM: `quadratic` or `rdp` (the relative difference prior), on CC's
    /// 26- and BCC's 14-neighbourhood, weights by inverse distance; the
    /// iteration log adds the prior's value and the objective.
    #[arg(long, value_parser = ["quadratic", "rdp"], requires = "beta")]
    pub prior: Option<String>,
    /// The prior's strength beta: the objective is log-likelihood - beta R
    /// (0 is MLEM or OSEM to the bit).
    #[arg(long, requires = "prior")]
    pub beta: Option<f64>,
    /// The relative difference prior's gamma (edge preservation).
    #[arg(long, default_value_t = 2.0)]
    pub rdp_gamma: f64,
    /// The relative difference prior's epsilon, in the data's units of
    /// activity (smoothness near 0).
    #[arg(long, default_value_t = 0.0)]
    pub rdp_epsilon: f64,
    /// The update: `em` (multiplicative; one-step-late with a prior),
    /// `osl` (the same, naming MAP's one-step-late: needs --prior) or
    /// `bsrem` (relaxed additive steps l + alpha_k (l / s) grad(L - beta
    /// R), clamped at 0; alpha_k = RELAXATION / (1 + DECAY k) at full
    /// iteration k), which converges where one-step-late may not.
    #[arg(long, default_value = "em", value_parser = ["em", "osl", "bsrem"])]
    pub algorithm: String,
    /// Stopping rules, comma separated, the first to fire stops the run;
    /// --iterations stays the maximum. `objective:TOL` stops once the
    /// objective (the log-likelihood, minus beta R with a prior) changes by
    /// less than TOL of its value per iteration (each submit then ends
    /// with a projection of every angle; with subsets, at every full
    /// iteration's end); `change:TOL` once the estimate changes by less
    /// than TOL (relative L2) in one full iteration (each full iteration
    /// then ends a submit and its estimate is read back).
    #[arg(long, value_name = "RULE:TOL[,RULE:TOL]")]
    pub stop_when: Option<String>,
    /// A Gaussian post-filter of this FWHM (world units) on the final
    /// volume, on the lattice's own points (BCC's two sub-lattices
    /// exactly); the output and its checksum are the filtered volume.
    #[arg(long, value_name = "FWHM")]
    pub post_filter: Option<f64>,
    /// BSREM's first relaxation alpha_0, in (0, 1].
    #[arg(long, default_value_t = 1.0)]
    pub relaxation: f64,
    /// BSREM's relaxation decay: alpha_k = alpha_0 / (1 + DECAY k).
    #[arg(long, default_value_t = 0.1)]
    pub relaxation_decay: f64,
    /// Collimator-detector response of parallel-hole SPECT inside the pair:
    /// a point at distance d from the detector face is seen as a Gaussian
    /// of standard deviation sqrt(SIGMA0^2 + (SLOPE d)^2) (world units) on
    /// the detector. Needs the orbit: --radius, or per-view radii in the
    /// projections' sidecar (field "radii").
    #[arg(long, value_name = "SIGMA0,SLOPE")]
    pub collimator: Option<String>,
    /// The detector face's distance from the rotation axis (a circular
    /// orbit) for --collimator; it replaces the sidecar's radii.
    #[arg(long, value_name = "R")]
    pub radius: Option<f64>,
    #[command(flatten)]
    #[serde(flatten)]
    pub lattice: LatticeArgs,
    /// Forward model: chord (nearest neighbour's exact chord through each
    /// cell, no step) or sampled (the ray march with --step, every kernel).
    /// Default: chord for --forward nn without --step, else sampled.
    #[arg(long)]
    pub model: Option<String>,
    /// Step along each ray (world units), for the sampled model. Default:
    /// half the pixel pitch.
    #[arg(long)]
    pub step: Option<f64>,
    /// Forward projector's kernel: nn (the discrete EM model); on CC
    /// trilinear, cubic (B-spline) or cubic-prefiltered; on BCC linear-box,
    /// quintic-box or quintic-box-prefiltered.
    #[arg(long, default_value = "nn")]
    pub forward: String,
    /// Back-projector: matched (the exact transpose of the forward kernel,
    /// by gather) or voxel (unmatched, voxel-driven bilinear).
    #[arg(long, default_value = "matched")]
    pub back: String,
    /// Each datum is modelled as the mean of r x r rays through its pixel.
    #[arg(long, default_value_t = 1)]
    pub rays_per_pixel: u32,
    /// Back-project CC nearest neighbour with one gather invocation per
    /// lattice point instead of the slice-binned gather (the same matrix;
    /// for comparing the two).
    #[arg(long)]
    pub per_point_gather: bool,
    /// Back-project every lattice point, also those whose value is 0
    /// (which stay 0 under the update, so the skip changes no bit; for
    /// comparing the two).
    #[arg(long)]
    pub no_skip_zero: bool,
    /// Walk every cell of every slice a nearest-neighbour ray crosses,
    /// also the slices and the parts of slices where the estimate is 0
    /// (they add 0, so the clip changes no bit; for comparing the two).
    #[arg(long)]
    pub no_ray_clip: bool,
    /// Project and correct every ray, also those that measured 0 (whose
    /// correction is 0 whatever they project, so the skip changes no bit
    /// of the estimate; for comparing the two).
    #[arg(long)]
    pub no_skip_zero_rays: bool,
    /// Project and gather both angles of each opposite pair (theta and
    /// theta + pi) instead of mirroring one (chord model; the same matrix,
    /// for comparing the two).
    #[arg(long)]
    pub no_opposite_pairs: bool,
    /// Forward-project CC nearest neighbour with one invocation per ray
    /// instead of the column form (the same matrix; for comparing the two).
    #[arg(long)]
    pub per_ray_forward: bool,
    /// Start: a positive number, `matched` for the constant whose
    /// projection has the data's total counts, or a volume file on the
    /// reconstruction's lattice (finite, non-negative, not all zero; its
    /// zeros stay zero).
    #[arg(long, default_value = "1", allow_hyphen_values = true)]
    #[serde(deserialize_with = "text_or_number")]
    pub initial: String,
    /// Field of view: box (every lattice point) or cylinder (only the
    /// points within the detector's reach at every angle, the cylinder of
    /// radius min(|u| of the detector's two edges) about the rotation axis;
    /// the others start, and stay, at 0). The cylinder changes the
    /// estimate, so it is not the default.
    #[arg(long, default_value = "box")]
    pub fov: String,
    /// MLEM iterations (with --subsets, full iterations of S sub-iterations).
    #[arg(long, default_value_t = 20)]
    pub iterations: u32,
    /// Ordered subsets (OSEM): S interleaved subsets of the angles, each
    /// sub-iteration updating from one; 1 is MLEM.
    #[arg(long, default_value_t = 1)]
    pub subsets: u32,
    /// Iterations recorded into one command buffer per submit.
    #[arg(long, default_value_t = 8)]
    pub iterations_per_submit: u32,
    /// With --subsets, when the log-likelihood of the whole data is
    /// computed: `final` (the last estimate's) or `each` (every full
    /// iteration's, one projection of every angle more per iteration,
    /// about half an iteration's work). MLEM logs every iteration's at no
    /// cost either way.
    #[arg(long, default_value = "final")]
    pub log_likelihood: String,
    /// Per-iteration log (CSV). Default: OUTPUT.log.csv.
    #[arg(long)]
    #[serde(skip)]
    pub log: Option<PathBuf>,
    /// Ground truth on the reconstruction's lattice (a volume file): adds
    /// RMSE and PSNR per iteration to the log.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Homogeneous region for the noise variance: `shepp-logan-brain` (brain
    /// matter, 3 spacings from every edge) or a mask volume (non-zero inside)
    /// on the reconstruction's lattice. Needs --truth.
    #[arg(long, requires = "truth")]
    pub region: Option<String>,
    /// Also write the volume for medical viewers, beside the output:
    /// `nii`, `nii.gz`, `mha`, `mhd`, `hv` (Interfile, for STIR;
    /// comma-separated). A BCC volume goes
    /// out as its nearest-neighbour resampling on the CC grid of spacing
    /// a/2 (the native file stays).
    #[arg(long, value_delimiter = ',')]
    #[serde(deserialize_with = "words")]
    pub export: Vec<String>,
    /// The most device memory the run may take (bytes, or with a unit:
    /// 512MiB, 8G, 16GB): a problem whose resources need more is refused
    /// before anything is allocated, naming the largest (as on a device
    /// whose heap is that small).
    #[arg(long, value_name = "SIZE")]
    #[serde(deserialize_with = "text_of_value")]
    pub max_device_memory: Option<String>,
    /// Split the problem into this many z-slabs, streamed through the
    /// device one at a time (each with the halo of slices and detector rows
    /// its rays need), with the same result to the bit: `auto` splits only a
    /// problem that does not fit the device or --max-device-memory, into the
    /// fewest slabs that fit; 1 never splits.
    #[arg(long, value_name = "N|auto", default_value = "auto")]
    #[serde(deserialize_with = "text_or_number")]
    pub slabs: String,
    /// Spread the slabs over these devices, a window engine on each, all
    /// working at once, with the same result to the bit: `all` (every
    /// Vulkan device but CPU ones, or the CPU one where there is no other)
    /// or a comma-separated list of device indices or names (`vkem info`; a
    /// device named twice holds two engines, in its one memory). The
    /// problem is split into at least a slab a device, also where it fits
    /// one; --slabs auto takes the fewest that fit, in equal shares.
    #[arg(long, value_name = "all|I,J", conflicts_with = "device")]
    #[serde(skip)]
    pub devices: Option<String>,
    /// Reconstruct part I of N of a problem spread over N processes
    /// (machines), all running at once and meeting through --exchange after
    /// every sub-iteration (their halos and the global sums): the part
    /// writes its own slices as OUTPUT.part-I-of-N (a volume of its own,
    /// with the whole run's log), and `vkem stitch OUTPUT` joins the parts
    /// into the volume one process gives, to the bit. `auto` takes I and N
    /// from the environment: an srun step's SLURM_PROCID and SLURM_NTASKS,
    /// a Slurm array's SLURM_ARRAY_TASK_ID and _COUNT, or a Kubernetes
    /// Indexed Job's JOB_COMPLETION_INDEX with VKEM_SHARDS.
    #[arg(long, value_name = "I/N|auto")]
    #[serde(skip)]
    pub slab: Option<String>,
    /// The folder the parts of --slab meet in, which every part reaches
    /// (a shared file system). Default: OUTPUT.exchange beside the output.
    #[arg(long, value_name = "DIR", requires = "slab")]
    #[serde(skip)]
    pub exchange: Option<PathBuf>,
    /// How long a part of --slab waits for another's files before it
    /// gives up (seconds).
    #[arg(
        long,
        value_name = "SECONDS",
        default_value_t = 3600.0,
        requires = "slab"
    )]
    #[serde(skip)]
    pub exchange_timeout: f64,
    /// Print the memory plan (every resource's extent and bytes against the
    /// device's heap and limits, and whether the problem fits) and stop:
    /// nothing is allocated or written; the exit status is 2 where it does
    /// not fit.
    #[arg(long)]
    #[serde(skip)]
    pub plan: bool,
    #[command(flatten)]
    #[serde(skip)]
    pub device: DeviceArgs,
}

/// The options the caller of [`Request::from_options`] gives, not the
/// options object: the input and output (a manifest's scan fields, or
/// --out-dir), the device, the log (OUTPUT.log.csv) and `overwrite`.
const CALLER_OWNED: [&str; 11] = [
    "projections",
    "output",
    "o",
    "device",
    "devices",
    "slab",
    "exchange",
    "exchange-timeout",
    "validate",
    "log",
    "overwrite",
];

/// `vkem reconstruct`'s command line around a request, for parsing one.
#[derive(Parser)]
#[command(name = "vkem reconstruct")]
struct CommandLine {
    #[command(flatten)]
    request: Request,
}

impl Request {
    /// Every option at its default (the command line's), with no input
    /// and no output.
    pub fn defaults() -> Request {
        Request::from_words(PathBuf::new(), PathBuf::new(), &[]).expect("the defaults parse")
    }

    /// A request from `vkem reconstruct`'s option words (`--lattice bcc
    /// --iterations 5`), for `projections` into `output`; words that set
    /// what the caller owns are refused.
    pub fn from_words(projections: PathBuf, output: PathBuf, words: &[String]) -> Result<Request> {
        for w in words {
            let name = w.trim_start_matches('-').split('=').next().unwrap_or("");
            if w.starts_with('-') && name == "plan" {
                bail!("option {w:?}: {PLAN_WHY}");
            }
            if w.starts_with('-') && CALLER_OWNED.contains(&name) {
                bail!("option {w:?} {OWNED_WHY}");
            }
        }
        let mut line: Vec<String> = vec!["vkem".into(), "-".into(), "--output".into(), "-".into()];
        line.extend(words.iter().cloned());
        let mut r = CommandLine::try_parse_from(&line)
            .map_err(|e| {
                anyhow!(
                    "options {:?}: {}",
                    words.join(" "),
                    e.render().to_string().lines().next().unwrap_or("")
                )
            })?
            .request;
        r.projections = projections;
        r.output = output;
        Ok(r)
    }

    /// A request from an options object (`{"lattice": "bcc",
    /// "iterations": 5}`): the names of `vkem reconstruct`'s flags, with
    /// `_` for `-` allowed; absent ones take their defaults. An unknown
    /// name, one the caller owns, or a value of the wrong type is an error
    /// naming it; `what` says where the object came from. The input and
    /// outputs are left empty for the caller.
    pub fn from_options(options: &Map<String, Value>, what: &str) -> Result<Request> {
        let known = Request::defaults().options();
        let mut named = Map::new();
        for (key, value) in options {
            let name = key.replace('_', "-");
            if name == "plan" {
                bail!("{what}: option {key:?}: {PLAN_WHY}");
            }
            if CALLER_OWNED.contains(&name.as_str()) {
                bail!("{what}: option {key:?} {OWNED_WHY}");
            }
            if !known.contains_key(&name) {
                let names: Vec<&str> = known.keys().map(String::as_str).collect();
                bail!(
                    "{what}: unknown option {key:?} (the options: {})",
                    names.join(", ")
                );
            }
            named.insert(name, value.clone());
        }
        Request::deserialize(Value::Object(named.clone())).map_err(|e| {
            // serde_json names no field: the first that fails alone does.
            let culprit = named.iter().find_map(|(k, v)| {
                let one = Map::from_iter([(k.clone(), v.clone())]);
                Request::deserialize(Value::Object(one))
                    .err()
                    .map(|e| format!("{what}: option {k:?}: {e}"))
            });
            anyhow!(culprit.unwrap_or_else(|| format!("{what}: {e}")))
        })
    }

    /// The options object of this request: every option, defaults too,
    /// under its flag's name (what a batch records and resumes by; it
    /// gives this request back through [`Request::from_options`]).
    pub fn options(&self) -> Map<String, Value> {
        match serde_json::to_value(self) {
            Ok(Value::Object(map)) => map,
            _ => unreachable!("a request serialises to an object"),
        }
    }
}

const PLAN_WHY: &str = "a plan is one run's, asked for by itself (vkem reconstruct --plan; \
     Python: vkem.plan())";

const OWNED_WHY: &str = "is not an option here: the caller gives it (a batch: the scan's \
     input and output or --out-dir, OUTPUT.log.csv, vkem batch --device and --overwrite; \
     Python: reconstruct's own arguments)";

/// The defaults a clap argument group gives when no flag is set.
pub(crate) fn clap_defaults<T: Args + FromArgMatches>() -> T {
    let command = T::augment_args(clap::Command::new("defaults").no_binary_name(true));
    let matches = command
        .try_get_matches_from(Vec::<String>::new())
        .expect("no flag parses");
    T::from_arg_matches(&matches).expect("the defaults parse")
}

/// Text where the command line takes text: a string as it is, a number
/// as written, a list as its comma-separated entries (`[5]` is `5,`, a
/// list of one, not the number 5), null as none.
pub(crate) fn text_of_value<'de, D: Deserializer<'de>>(d: D) -> Result<Option<String>, D::Error> {
    use serde::de::Error as _;
    match Value::deserialize(d)? {
        Value::Null => Ok(None),
        Value::Array(items) => {
            let words: Vec<String> = items.iter().map(text_of_scalar).collect::<Result<_, _>>()?;
            if words.is_empty() {
                return Err(D::Error::custom("an empty list"));
            }
            let mut text = words.join(",");
            if words.len() == 1 {
                text.push(',');
            }
            Ok(Some(text))
        }
        v => text_of_scalar(&v).map(Some),
    }
}

fn text_or_number<'de, D: Deserializer<'de>>(d: D) -> Result<String, D::Error> {
    text_of_scalar(&Value::deserialize(d)?)
}

/// A string as it is, a number as written.
fn text_of_scalar<E: serde::de::Error>(v: &Value) -> Result<String, E> {
    match v {
        Value::String(s) => Ok(s.clone()),
        Value::Number(n) => Ok(n.to_string()),
        other => Err(E::custom(format!("{other} is not a string or a number"))),
    }
}

/// Values where the command line takes a comma-separated list: a list, one
/// value, or the comma-separated text; null as none.
pub(crate) fn list_of_value<'de, D, T>(d: D) -> Result<Option<Vec<T>>, D::Error>
where
    D: Deserializer<'de>,
    T: serde::de::DeserializeOwned + std::str::FromStr,
{
    use serde::de::Error as _;
    match Value::deserialize(d)? {
        Value::Null => Ok(None),
        Value::String(s) => s
            .split(',')
            .map(|w| {
                w.trim()
                    .parse::<T>()
                    .map_err(|_| D::Error::custom(format!("{w:?} in {s:?} is not a value")))
            })
            .collect::<Result<_, _>>()
            .map(Some),
        Value::Array(items) => items
            .into_iter()
            .map(|v| T::deserialize(v).map_err(D::Error::custom))
            .collect::<Result<_, _>>()
            .map(Some),
        v => T::deserialize(v)
            .map(|x| Some(vec![x]))
            .map_err(D::Error::custom),
    }
}

/// Words where the command line takes comma-separated words: a list of
/// strings or the comma-separated text.
fn words<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<String>, D::Error> {
    Ok(list_of_value::<D, String>(d)?.unwrap_or_default())
}
