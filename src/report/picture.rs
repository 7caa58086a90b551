//! Pictures people would rather see than read: slices, maximum-intensity
//! projections and emission renderings, as PNG.
//!
//! A volume on either lattice is shown through its own reconstruction
//! function: a display pixel at world point x shows the value of the lattice
//! point whose Voronoi cell holds x (the nearest-neighbour basis of the
//! model), so a BCC volume appears on a CC display grid exactly as the
//! projector sees it, truncated octahedra and all.

use crate::model::lattice::{index_coords, Lattice};
use anyhow::{Context as _, Result};
use image::{Rgb, RgbImage};
use std::path::Path;

/// A CC display grid over the world box `[lo, hi]` with `n` pixels along x
/// (square pixels).
#[derive(Clone, Copy, Debug)]
pub struct DisplayGrid {
    pub lo: [f64; 3],
    pub pixel: f64,
    pub size: [u32; 3],
}

impl DisplayGrid {
    /// The grid of `n` pixels across the lattice's support box in x.
    pub fn covering(lattice: &Lattice, n: u32) -> Self {
        let (lo, hi) = lattice.support_box();
        let pixel = (hi[0] - lo[0]) / f64::from(n);
        let count = |k: usize| (((hi[k] - lo[k]) / pixel).round() as u32).max(1);
        DisplayGrid {
            lo,
            pixel,
            size: [n, count(1), count(2)],
        }
    }

    /// World centre of display voxel (i, j, k).
    pub fn centre(&self, i: u32, j: u32, k: u32) -> [f64; 3] {
        let v = [i, j, k];
        [0, 1, 2].map(|c| self.lo[c] + (f64::from(v[c]) + 0.5) * self.pixel)
    }
}

/// Value of the volume's nearest-neighbour function at a world point (0
/// outside the stored lattice).
pub fn sample_nn(lattice: &Lattice, values: &[f32], p: [f64; 3]) -> f32 {
    let c = lattice.f32_constants();
    let q = index_coords(&c, p.map(|v| v as f32));
    lattice
        .nearest_texel(q)
        .map_or(0.0, |t| values[lattice.index(t)])
}

/// The volume resampled onto a display grid, `[k][j][i]`.
pub fn resample(lattice: &Lattice, values: &[f32], grid: &DisplayGrid) -> Vec<f32> {
    let [nx, ny, nz] = grid.size;
    let mut out = Vec::with_capacity((nx * ny * nz) as usize);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                out.push(sample_nn(lattice, values, grid.centre(i, j, k)));
            }
        }
    }
    out
}

/// A 2D f32 image, row 0 at the top.
#[derive(Clone, Debug)]
pub struct Plane {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

/// The axial slice `z = z0` of the volume's NN function on an `n`-pixel grid.
pub fn axial_slice(lattice: &Lattice, values: &[f32], z0: f64, n: u32) -> Plane {
    let grid = DisplayGrid::covering(lattice, n);
    let [w, h, _] = grid.size;
    let mut data = Vec::with_capacity((w * h) as usize);
    for row in 0..h {
        // World y grows upwards, image rows downwards.
        let j = h - 1 - row;
        for i in 0..w {
            let mut p = grid.centre(i, j, 0);
            p[2] = z0;
            data.push(sample_nn(lattice, values, p));
        }
    }
    Plane {
        width: w,
        height: h,
        data,
    }
}

/// Maximum-intensity projection (`max`) or emission rendering (line
/// integral, `sum` times the pixel length) along y of the resampled volume,
/// seen from -y with z up.
pub fn project_along_y(lattice: &Lattice, values: &[f32], n: u32, max: bool) -> Plane {
    let grid = DisplayGrid::covering(lattice, n);
    let [nx, ny, nz] = grid.size;
    let vol = resample(lattice, values, &grid);
    let mut data = Vec::with_capacity((nx * nz) as usize);
    for row in 0..nz {
        let k = nz - 1 - row;
        for i in 0..nx {
            let column = (0..ny).map(|j| vol[((k * ny + j) * nx + i) as usize]);
            data.push(if max {
                column.fold(f32::NEG_INFINITY, f32::max)
            } else {
                column.sum::<f32>() * grid.pixel as f32
            });
        }
    }
    Plane {
        width: nx,
        height: nz,
        data,
    }
}

/// Writes a plane as a grey PNG, `window = (black, white)`, each pixel
/// repeated `zoom` times.
pub fn write_grey_png(path: &Path, plane: &Plane, window: (f32, f32), zoom: u32) -> Result<()> {
    let zoom = zoom.max(1);
    let mut img = RgbImage::new(plane.width * zoom, plane.height * zoom);
    let span = (window.1 - window.0).max(f32::MIN_POSITIVE);
    for (x, y, px) in img.enumerate_pixels_mut() {
        let v = plane.data[((y / zoom) * plane.width + x / zoom) as usize];
        let g = (((v - window.0) / span).clamp(0.0, 1.0) * 255.0).round() as u8;
        *px = Rgb([g, g, g]);
    }
    save_png(path, &img)
}

/// The (min, max) of a plane's values.
pub fn range(plane: &Plane) -> (f32, f32) {
    plane
        .data
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        })
}

pub(crate) fn save_png(path: &Path, img: &RgbImage) -> Result<()> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .context("PNG encoding failed")?;
    crate::io::write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::lattice::LatticeKind;

    #[test]
    fn resampling_shows_each_point_in_its_own_cell() {
        for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
            let l = Lattice::centred(kind, [5, 4, 6], 0.25).unwrap();
            let values: Vec<f32> = (0..l.len()).map(|i| i as f32 + 1.0).collect();
            for j in 0..l.len() {
                let p = l.position(l.texel(j));
                assert_eq!(sample_nn(&l, &values, p), values[j]);
            }
            // Outside the support box nothing is shown.
            assert_eq!(sample_nn(&l, &values, [10.0, 0.0, 0.0]), 0.0);
        }
    }

    #[test]
    fn emission_rendering_of_a_constant_is_its_thickness() {
        let l = Lattice::centred(LatticeKind::Cc, [8, 8, 8], 0.25).unwrap();
        let values = vec![2.0f32; l.len()];
        let r = project_along_y(&l, &values, 16, false);
        // Through the 2 x 2 x 2 box the line integral of 2 is 4.
        for v in &r.data {
            assert!((v - 4.0).abs() < 1e-5, "{v}");
        }
        let m = project_along_y(&l, &values, 16, true);
        assert!(m.data.iter().all(|&v| v == 2.0));
    }
}
