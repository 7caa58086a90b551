//! Skips that keep the answer (DESIGN section 10): the zero-point skip of
//! the back-projection, the forward projection's clip to the slice
//! occupancy and the zero-ray skip each give the same reconstruction bit
//! for bit, alone and together, on every gather form of both lattices and
//! models, with MLEM and OSEM, on a scene with empty space (the
//! small-spheres phantom: rays that miss every sphere measure 0, so the
//! points only they see drop to 0 after the first update and are skipped
//! from then on).

use crate::common::*;
use std::sync::Arc;
use vkem::engine::{slice_bounds, Engine, EngineOptions, MlemSettings, Resource};
use vkem::model::chord::Model;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::kernel::{BackProjector, Kernel};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::phantom::{Ellipsoid, Phantom};
use vkem::vk::Device;

#[test]
fn every_skip_changes_no_bit_of_the_estimate() {
    let device = device();
    let geometry = ParallelBeam::unit_square(12, 16);
    let spheres = Phantom::small_spheres(geometry.pixel_size[0]);
    skips_change_no_bit(&device, &geometry, &spheres, false);
    skips_change_no_bit(&device, &geometry, &small_centred_head(), true);
    assert_clean(&device);
}

/// A small ellipsoid at the centre, inside [`support_start`].
fn small_centred_head() -> Phantom {
    Phantom::single(Ellipsoid {
        semi_axes: [0.3, 0.25, 0.2],
        centre: [0.02, -0.03, 0.05],
        phi_degrees: 20.0,
        density: 1.0,
    })
}

/// A start that carries a support, as a user's mask would: 1 within 0.5
/// of the axis and of the mid-plane, 0 elsewhere. Its zeros stay zero, so
/// the occupied rectangles are tighter than the slices. (From a constant
/// start they are not: the points some ray that measured more than 0
/// crosses fill a star of bands across each slice of the object.)
fn support_start(lattice: &Lattice) -> Vec<f32> {
    (0..lattice.len())
        .map(|j| {
            let x = lattice.position(lattice.texel(j));
            f32::from(u8::from(x[0].hypot(x[1]) <= 0.5 && x[2].abs() <= 0.5))
        })
        .collect()
}

fn skips_change_no_bit(
    device: &Arc<Device>,
    geometry: &ParallelBeam,
    phantom: &Phantom,
    support: bool,
) {
    let data: Vec<f32> = phantom
        .project(geometry)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let mut cases = Vec::new();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let spacing = kind.comparable_spacing(geometry.pixel_size[0], false);
        let lattice = Lattice::for_box(kind, 2.0, 2.0, spacing).unwrap();
        let sampled = Sampling::new(geometry.clone(), lattice.clone(), spacing / 2.0).unwrap();
        let trilinear_or_box = match kind {
            LatticeKind::Cc => Kernel::Trilinear,
            LatticeKind::Bcc => Kernel::LinearBox,
        };
        let kernel =
            Sampling::with_kernel(geometry.clone(), lattice, spacing / 2.0, trilinear_or_box)
                .unwrap();
        for (sampling, back, column_gather, subsets) in [
            (sampled.clone(), BackProjector::Matched, true, 1),
            (sampled.clone(), BackProjector::Matched, false, 1),
            (
                sampled.clone().with_model(Model::Chord).unwrap(),
                BackProjector::Matched,
                true,
                3,
            ),
            (sampled.clone(), BackProjector::VoxelDriven, true, 1),
            (kernel.clone(), BackProjector::Matched, true, 1),
        ] {
            cases.push((sampling, back, column_gather, subsets));
        }
    }
    let settings = MlemSettings {
        iterations: 4,
        ..Default::default()
    };
    let none = EngineOptions {
        skip_zero_points: false,
        clip_rays_to_occupancy: false,
        skip_zero_rays: false,
        ..Default::default()
    };
    let skips = [
        (
            "zero points",
            EngineOptions {
                skip_zero_points: true,
                ..none
            },
        ),
        (
            "ray clip",
            EngineOptions {
                clip_rays_to_occupancy: true,
                ..none
            },
        ),
        (
            "zero rays",
            EngineOptions {
                skip_zero_rays: true,
                ..none
            },
        ),
        ("all", EngineOptions::default()),
    ];
    let mut worst_ll = 0.0f64;
    for (n, (sampling, back, column_gather, subsets)) in cases.into_iter().enumerate() {
        let run = |options: EngineOptions| {
            let options = EngineOptions {
                back_projector: back,
                column_gather,
                subsets,
                ..options
            };
            let mut e = Engine::with_options(device, sampling.clone(), options).unwrap();
            if support {
                let start = support_start(&sampling.lattice);
                e.reconstruct_from(&data, &start, &settings, |_, _| {})
                    .unwrap()
            } else {
                e.reconstruct(&data, &settings, |_, _| {}).unwrap()
            }
        };
        let off = run(none);
        for (skip, options) in skips {
            let on = run(options);
            assert_eq!(
                on.volume, off.volume,
                "case {n}: the {skip} skip changed the estimate"
            );
            for (a, b) in on.records.iter().zip(&off.records) {
                assert_eq!(a.zero_points, b.zero_points, "case {n}, {skip}");
                // Only the zero-ray skip sums the log-likelihood otherwise.
                let (x, y) = (a.log_likelihood, b.log_likelihood);
                assert_eq!(x.is_nan(), y.is_nan(), "case {n}, {skip}");
                if x.is_nan() {
                    continue;
                }
                if options.skip_zero_rays && back == BackProjector::Matched {
                    let rel = (x - y).abs() / y.abs();
                    worst_ll = worst_ll.max(rel);
                    assert!(rel < 1e-6, "case {n}, {skip}: log-likelihood {x} vs {y}");
                    assert!(a.skipped_rays > 0, "case {n}: no ray skipped");
                } else {
                    assert_eq!(x, y, "case {n}, {skip}: the log-likelihood changed");
                    assert_eq!(a.skipped_rays, 0);
                }
            }
        }
        let zeros = off.records.last().unwrap().zero_points;
        let points = sampling.lattice.len() as u64;
        eprintln!(
            "case {n} ({:?} {:?}, {back:?}, {subsets} subsets): {zeros} of {points} points at 0",
            sampling.lattice.kind, sampling.kernel
        );
        assert!(zeros > points / 20, "case {n}: only {zeros} points at 0");
    }
    eprintln!("zero-ray skip: log-likelihood within {worst_ll:.1e}");
}

/// The update keeps each slice's occupied rectangle, as the host finds it
/// by brute force on the estimate it leaves, and on this scene the
/// rectangles are tighter than the slices (so the clip is exercised).
#[test]
fn the_update_keeps_the_occupied_rectangles() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let (volume, kept, dims) = head_run(&device, kind, 1, 3);
        let truth = slice_bounds(&volume, dims);
        assert_eq!(kept, truth, "{kind:?}");
        let [nx, ny, _] = dims;
        let tighter = truth
            .chunks(4)
            .filter(|b| {
                b[1] > 0 && (nx - b[0], b[1] - 1, ny - b[2], b[3] - 1) != (0, nx - 1, 0, ny - 1)
            })
            .count();
        let occupied = truth.chunks(4).filter(|b| b[1] > 0).count();
        eprintln!(
            "{kind:?}: {occupied} of {} slices occupied, {tighter} tighter than the slice",
            dims[2]
        );
        assert!(tighter > 0 && occupied < dims[2] as usize, "{kind:?}");
    }
    assert_clean(&device);
}

/// With ordered subsets the update remakes the slices' rectangles only at
/// a full iteration's first subset: the ones left after a run must still
/// contain every non-zero point of the final estimate (a point at 0 stays
/// 0, so the support only shrinks), and still clip something.
#[test]
fn osem_keeps_rectangles_that_bound_the_support() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let (volume, kept, dims) = head_run(&device, kind, 4, 2);
        let truth = slice_bounds(&volume, dims);
        // Each word is nx - x_min, x_max + 1, ny - y_min, y_max + 1 (0: empty):
        // containing means every word at least the truth's.
        for (z, (k, t)) in kept.chunks(4).zip(truth.chunks(4)).enumerate() {
            assert!(
                k.iter().zip(t).all(|(k, t)| k >= t),
                "{kind:?} slice {z}: kept {k:?} does not contain {t:?}"
            );
        }
        let [nx, ny, _] = dims;
        let tighter = kept
            .chunks(4)
            .filter(|b| (nx - b[0], b[1], ny - b[2], b[3]) != (0, nx, 0, ny))
            .count();
        assert!(tighter > 0, "{kind:?}: the kept rectangles clip nothing");
    }
    assert_clean(&device);
}

/// The small centred head reconstructed from its exact projections (12
/// views, chord model, from the support start) with `subsets` subsets:
/// the final estimate, the slices' rectangles the device kept, the
/// lattice's dims.
fn head_run(
    device: &Arc<Device>,
    kind: LatticeKind,
    subsets: u32,
    iterations: u32,
) -> (Vec<f32>, Vec<u32>, [u32; 3]) {
    let geometry = ParallelBeam::unit_square(12, 16);
    let data: Vec<f32> = small_centred_head()
        .project(&geometry)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let spacing = kind.comparable_spacing(geometry.pixel_size[0], false);
    let lattice = Lattice::for_box(kind, 2.0, 2.0, spacing).unwrap();
    let sampling = Sampling::new(geometry, lattice, spacing / 2.0)
        .unwrap()
        .with_model(Model::Chord)
        .unwrap();
    let dims = sampling.lattice.dims;
    let start = support_start(&sampling.lattice);
    let options = EngineOptions {
        subsets,
        ..Default::default()
    };
    let mut e = Engine::with_options(device, sampling, options).unwrap();
    let settings = MlemSettings {
        iterations,
        ..Default::default()
    };
    e.reconstruct_from(&data, &start, &settings, |_, _| {})
        .unwrap();
    let volume = e.download(Resource::Volume).unwrap();
    let kept = e
        .download(Resource::SliceOccupancy)
        .unwrap()
        .iter()
        .map(|v| v.to_bits())
        .collect();
    (volume, kept, dims)
}
