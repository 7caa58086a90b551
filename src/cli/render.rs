//! `vkem render`: the axial slice, a maximum-intensity projection and an
//! emission rendering of a volume, as PNG.

use super::count;
use anyhow::{ensure, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct RenderArgs {
    /// Volume: NAME, or NAME with its data or sidecar extension.
    pub volume: PathBuf,
    /// Output prefix: PREFIX-slice.png, PREFIX-mip.png, PREFIX-render.png.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Display pixels across x.
    #[arg(long, default_value_t = 256)]
    pub pixels: u32,
    /// Height z of the slice (world units).
    #[arg(long, default_value_t = 0.0)]
    pub z: f64,
    /// Grey window "black,white" of the slice and the MIP; default: the value range.
    #[arg(long, value_delimiter = ',')]
    pub window: Option<Vec<f32>>,
}

pub fn run(args: &RenderArgs) -> Result<()> {
    use crate::report::picture;
    ensure!(
        (8..=4096).contains(&args.pixels),
        "--pixels {}: must be 8 to 4096",
        args.pixels
    );
    let (lattice, values) = crate::io::read_volume(&args.volume)?;
    let window = match &args.window {
        Some(w) => {
            count("--window", w, 2)?;
            ensure!(
                w[1] > w[0],
                "--window {},{}: white must exceed black",
                w[0],
                w[1]
            );
            Some((w[0], w[1]))
        }
        None => None,
    };
    let out = |what: &str| crate::io::sibling(&args.output, &format!("-{what}.png"));
    let slice = picture::axial_slice(&lattice, &values, args.z, args.pixels);
    let mip = picture::project_along_y(&lattice, &values, args.pixels, true);
    let emission = picture::project_along_y(&lattice, &values, args.pixels, false);
    picture::write_grey_png(
        &out("slice"),
        &slice,
        window.unwrap_or(picture::range(&slice)),
        1,
    )?;
    picture::write_grey_png(&out("mip"), &mip, window.unwrap_or(picture::range(&mip)), 1)?;
    picture::write_grey_png(&out("render"), &emission, picture::range(&emission), 1)?;
    println!(
        "wrote {}, {} and {} ({} lattice {:?} shown through its nearest-neighbour function)",
        out("slice").display(),
        out("mip").display(),
        out("render").display(),
        lattice.kind.name(),
        lattice.dims
    );
    Ok(())
}
