//! `--center-offset auto` (src/model/axis.rs) on exact projections of
//! Shepp-Logan made with a known axis offset, noiseless and with Poisson
//! noise, over 360 degrees and over 0 to 180 degrees inclusive: the
//! estimate is within a twentieth of a pixel noiseless and a tenth with
//! noise.

use vkem::model::axis::estimate_center_offset;
use vkem::model::geometry::ParallelBeam;
use vkem::model::phantom::Phantom;
use vkem::model::simulate::noise_for_psnr;

fn data(geometry: &ParallelBeam, psnr: Option<f64>) -> Vec<f32> {
    let clean = Phantom::shepp_logan().project(geometry);
    let values = match psnr {
        Some(db) => noise_for_psnr(&clean, db, 7).unwrap().1,
        None => clean,
    };
    values.iter().map(|&v| v as f32).collect()
}

#[test]
fn the_axis_offset_is_found_to_a_fraction_of_a_pixel() {
    let mut worst: f64 = 0.0;
    for (arc, angles) in [("360", 48u32), ("180 inclusive", 25)] {
        for offset_pixels in [0.0, 0.37, -2.6, 5.25] {
            for psnr in [None, Some(32.9)] {
                let mut geometry = ParallelBeam::unit_square(angles, 48);
                if arc != "360" {
                    geometry.angles = (0..angles)
                        .map(|k| std::f64::consts::PI * f64::from(k) / f64::from(angles - 1))
                        .collect();
                }
                geometry.center_offset = [offset_pixels * geometry.pixel_size[0], 0.0];
                let y = data(&geometry, psnr);
                let estimate = estimate_center_offset(&geometry, &y).unwrap();
                let error = (estimate.offset_pixels - offset_pixels).abs();
                worst = worst.max(error);
                let bound = if psnr.is_some() { 0.1 } else { 0.05 };
                assert!(
                    error < bound,
                    "{arc}, offset {offset_pixels} px, {psnr:?}: estimated {:.4} px ({} pairs)",
                    estimate.offset_pixels,
                    estimate.pairs
                );
                assert!(
                    (estimate.offset_u - estimate.offset_pixels * geometry.pixel_size[0]).abs()
                        < 1e-12
                );
            }
        }
    }
    eprintln!("axis offset: worst error {worst:.4} px");
    // Without a pair 180 degrees apart it says so.
    let geometry = ParallelBeam {
        angles: vec![0.0, 1.0],
        ..ParallelBeam::unit_square(2, 16)
    };
    let e = estimate_center_offset(&geometry, &vec![1.0; 2 * 16 * 16])
        .unwrap_err()
        .to_string();
    assert!(e.contains("180 degrees"), "{e}");
}
