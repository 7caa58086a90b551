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
        // Grey of any common depth (a scanner's 8- or 16-bit projections);
        // integers up to 2^24 are exact in f32.
        match dec.read_image().map_err(bad)? {
            DecodingResult::F32(v) => out.extend_from_slice(&v),
            DecodingResult::F64(v) => out.extend(v.iter().map(|&x| x as f32)),
            DecodingResult::U8(v) => out.extend(v.iter().map(|&x| f32::from(x))),
            DecodingResult::U16(v) => out.extend(v.iter().map(|&x| f32::from(x))),
            DecodingResult::I16(v) => out.extend(v.iter().map(|&x| f32::from(x))),
            DecodingResult::U32(v) => out.extend(v.iter().map(|&x| x as f32)),
            DecodingResult::I32(v) => out.extend(v.iter().map(|&x| x as f32)),
            _ => bail!(
                "{}: page {page} is not grey of 8, 16 or 32 bits or float ({:?})",
                path.display(),
                dec.colortype().map_err(bad)?
            ),
        }
        ensure!(
            out.len() == page_len(shape) * (page as usize + 1),
            "{}: page {page} is not one grey channel ({:?})",
            path.display(),
            dec.colortype().map_err(bad)?
        );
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

/// The width and height of a TIFF's first page and its page count.
pub fn stack_shape(path: &Path) -> Result<StackShape> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let bad = |e: tiff::TiffError| anyhow!("{}: not a readable TIFF: {e}", path.display());
    let mut dec = Decoder::new(BufReader::new(file)).map_err(bad)?;
    let (w, h) = dec.dimensions().map_err(bad)?;
    let mut pages = 1;
    while dec.more_images() {
        dec.next_image().map_err(bad)?;
        pages += 1;
    }
    Ok([w, h, pages])
}

/// A scanner's projections without a vkem sidecar: a multi-page TIFF
/// (one page per angle) or a folder of one TIFF per angle, in the natural
/// order of their names (`p2` before `p10`). Returns `[Nu, Nv, M]` and the
/// values, angle after angle.
pub fn read_projection_images(path: &Path) -> Result<(StackShape, Vec<f32>)> {
    if path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .with_context(|| format!("cannot list {}", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| is_tiff_path(p))
            .collect();
        ensure!(
            !files.is_empty(),
            "{}: holds no .tif or .tiff file",
            path.display()
        );
        files.sort_by(|a, b| natural_order(&a.to_string_lossy(), &b.to_string_lossy()));
        let [w, h, _] = stack_shape(&files[0])?;
        let mut out = Vec::with_capacity(page_len([w, h, 1]) * files.len());
        for f in &files {
            out.extend(read_pages(f, [w, h, 1], 1).with_context(|| {
                format!(
                    "{}: every image must be {w} x {h}, as {} is",
                    path.display(),
                    files[0].display()
                )
            })?);
        }
        Ok(([w, h, files.len() as u32], out))
    } else {
        let shape = stack_shape(path)?;
        Ok((shape, read_pages(path, shape, shape[2])?))
    }
}

/// True for a path ending in `.tif` or `.tiff`, in any case.
pub fn is_tiff_path(path: &Path) -> bool {
    matches!(
        path.extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref(),
        Some("tif" | "tiff")
    )
}

/// Names compared with runs of digits as numbers.
pub fn natural_order(a: &str, b: &str) -> std::cmp::Ordering {
    fn parts(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let mut start = 0;
        let bytes = s.as_bytes();
        for i in 1..=bytes.len() {
            if i == bytes.len() || bytes[i].is_ascii_digit() != bytes[start].is_ascii_digit() {
                out.push((bytes[start].is_ascii_digit(), &s[start..i]));
                start = i;
            }
        }
        out
    }
    let (pa, pb) = (parts(a), parts(b));
    for (x, y) in pa.iter().zip(&pb) {
        let o = match (x.0, y.0) {
            (true, true) => {
                let (tx, ty) = (x.1.trim_start_matches('0'), y.1.trim_start_matches('0'));
                tx.len().cmp(&ty.len()).then(tx.cmp(ty))
            }
            _ => x.1.cmp(y.1),
        };
        if o != std::cmp::Ordering::Equal {
            return o;
        }
    }
    pa.len().cmp(&pb.len()).then(a.cmp(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_sort_with_their_numbers_as_numbers() {
        let mut names = vec!["p10.tif", "p2.tif", "p1.tif", "p02b.tif", "q.tif"];
        names.sort_by(|a, b| natural_order(a, b));
        assert_eq!(names, ["p1.tif", "p2.tif", "p02b.tif", "p10.tif", "q.tif"]);
    }
}
