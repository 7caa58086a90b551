//! The request of one reconstruction: its input, geometry, lattice, model,
//! projector pair, subsets, skips and outputs, with the command line's
//! defaults and help (the CLI parses straight into it; `vkem batch` builds
//! one per scan).

use super::options::{DeviceArgs, LatticeArgs};
use super::scan::GeometryArgs;
use clap::Args;
use std::path::PathBuf;

/// One reconstruction, as `vkem reconstruct`'s command line gives it.
#[derive(Args)]
pub struct Request {
    /// Projections: NAME, NAME.raw or NAME.json (vkem's files), or a
    /// scanner's multi-page TIFF or folder of one TIFF per angle (sorted by
    /// name, numbers as numbers) with the geometry given below.
    pub projections: PathBuf,
    #[command(flatten)]
    pub geometry: GeometryArgs,
    /// Output volume: NAME (vkem's NAME.raw + NAME.json), NAME.tif,
    /// NAME.exr, or a viewer's NAME.nii, NAME.nii.gz, NAME.mha or NAME.mhd,
    /// which is then written too (BCC as its nearest-neighbour resampling
    /// on a CC grid, as --export); vkem's pair beside it keeps the native
    /// lattice and the run's record.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Replace outputs that exist (without it an existing output file is
    /// refused before any work, and nothing is written).
    #[arg(long)]
    pub overwrite: bool,
    /// Set negative projection values to 0 (counted, and recorded in the
    /// output's sidecar) instead of refusing the file.
    #[arg(long)]
    pub clamp_negative: bool,
    #[command(flatten)]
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
    /// Per-iteration log (CSV). Default: OUTPUT.log.csv.
    #[arg(long)]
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
    /// `nii`, `nii.gz`, `mha`, `mhd` (comma-separated). A BCC volume goes
    /// out as its nearest-neighbour resampling on the CC grid of spacing
    /// a/2 (the native file stays).
    #[arg(long, value_delimiter = ',')]
    pub export: Vec<String>,
    #[command(flatten)]
    pub device: DeviceArgs,
}
