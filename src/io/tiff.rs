//! 32-bit float TIFF stacks (one multi-page file, or one file per slice),
//! the format ImageJ, Fiji and 3D Slicer open. A stack is
//! `depth` images of `width x height` f32 values, row-major, page after page;
//! the geometry lives in the JSON sidecar (see [`crate::io`]).

use anyhow::{anyhow, bail, ensure, Context as _, Result};
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};
use tiff::decoder::{Decoder, DecodingResult, Limits};
use tiff::encoder::{colortype::Gray32Float, TiffEncoder};

/// Shape of a stack: `[width, height, depth]`.
pub type StackShape = [u32; 3];

pub(crate) fn page_len(shape: StackShape) -> usize {
    shape[0] as usize * shape[1] as usize
}

pub(crate) fn check_len(shape: StackShape, data: &[f32]) -> Result<()> {
    ensure!(
        data.len() == page_len(shape) * shape[2] as usize,
        "stack {shape:?} needs {} values, got {}",
        page_len(shape) * shape[2] as usize,
        data.len()
    );
    Ok(())
}

fn write_pages(path: &Path, shape: StackShape, pages: &[f32]) -> Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = BufWriter::new(file);
    let bytes = pages.len() as u64 * 4;
    let result = if bytes > 3 << 30 {
        let mut enc = TiffEncoder::new_big(&mut w)?;
        pages
            .chunks_exact(page_len(shape))
            .try_for_each(|p| enc.write_image::<Gray32Float>(shape[0], shape[1], p))
    } else {
        let mut enc = TiffEncoder::new(&mut w)?;
        pages
            .chunks_exact(page_len(shape))
            .try_for_each(|p| enc.write_image::<Gray32Float>(shape[0], shape[1], p))
    };
    result.with_context(|| format!("TIFF encoding of {} failed", path.display()))?;
    std::io::Write::flush(&mut w).with_context(|| format!("cannot write {}", path.display()))
}

/// Reads every page of a float TIFF, checking each against `shape`.
fn read_pages(path: &Path, shape: StackShape, pages_expected: u32) -> Result<Vec<f32>> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let bad = |e: tiff::TiffError| anyhow!("{}: not a readable TIFF: {e}", path.display());
    let mut limits = Limits::default();
    // One page may be as large as a page of the declared shape, no larger.
    limits.decoding_buffer_size = (page_len(shape) * 4).max(1 << 16);
    let mut dec = Decoder::new(BufReader::new(file))
        .map_err(bad)?
        .with_limits(limits);
    // Reserve no more than the file could hold uncompressed: the sidecar's
    // shape alone must not decide an allocation.
    let file_values = std::fs::metadata(path).map_or(0, |m| m.len() / 4) as usize;
    let mut out = Vec::with_capacity((page_len(shape) * pages_expected as usize).min(file_values));
    for page in 0..pages_expected {
        if page > 0 {
            ensure!(
                dec.more_images(),
                "{}: has {page} pages, the sidecar's shape needs {pages_expected}",
                path.display()
            );
            dec.next_image().map_err(bad)?;
        }
        let (w, h) = dec.dimensions().map_err(bad)?;
        ensure!(
            [w, h] == [shape[0], shape[1]],
            "{}: page {page} is {w} x {h}, the sidecar's shape needs {} x {}",
            path.display(),
            shape[0],
            shape[1]
        );
        match dec.read_image().map_err(bad)? {
            DecodingResult::F32(v) => out.extend_from_slice(&v),
            _ => bail!(
                "{}: page {page} is not 32-bit float grey ({:?}); vkem reads f32 TIFFs only",
                path.display(),
                dec.colortype().map_err(bad)?
            ),
        }
    }
    ensure!(
        !dec.more_images(),
        "{}: has more pages than the sidecar's shape ({pages_expected})",
        path.display()
    );
    Ok(out)
}

/// One multi-page 32-bit float TIFF.
pub fn write_tiff(path: &Path, shape: StackShape, data: &[f32]) -> Result<()> {
    check_len(shape, data)?;
    write_pages(path, shape, data)
}

/// Reads a multi-page float TIFF of the given shape.
pub fn read_tiff(path: &Path, shape: StackShape) -> Result<Vec<f32>> {
    read_pages(path, shape, shape[2])
}

/// The file of slice `k` in a slice folder.
pub fn slice_file(dir: &Path, k: u32) -> PathBuf {
    dir.join(format!("slice-{k:05}.tif"))
}

/// One float TIFF per slice in the folder `dir` (`slice-00000.tif`, ...).
pub fn write_tiff_slices(dir: &Path, shape: StackShape, data: &[f32]) -> Result<()> {
    check_len(shape, data)?;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for (k, page) in data.chunks_exact(page_len(shape)).enumerate() {
        write_pages(&slice_file(dir, k as u32), [shape[0], shape[1], 1], page)?;
    }
    Ok(())
}

/// Reads a slice folder of the given shape.
pub fn read_tiff_slices(dir: &Path, shape: StackShape) -> Result<Vec<f32>> {
    let mut out = Vec::with_capacity(page_len(shape) * shape[2] as usize);
    for k in 0..shape[2] {
        out.extend(read_pages(&slice_file(dir, k), [shape[0], shape[1], 1], 1)?);
    }
    let extra = slice_file(dir, shape[2]);
    ensure!(
        !extra.exists(),
        "{}: holds more slices than the sidecar's shape ({})",
        dir.display(),
        shape[2]
    );
    Ok(out)
}
