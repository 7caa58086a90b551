//! Skips that keep the answer (DESIGN section 10): the zero-point skip of
//! the back-projection gives the same reconstruction bit for bit, on every
//! gather form of both lattices and models, with MLEM and OSEM, on a scene
//! with empty space (the small-spheres phantom: rays that miss every
//! sphere measure 0, so the points only they see drop to 0 after the first
//! update and are skipped from then on).

use crate::common::*;
use vkem::engine::{Engine, EngineOptions, MlemSettings};
use vkem::model::chord::Model;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::kernel::{BackProjector, Kernel};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::phantom::Phantom;

#[test]
fn the_zero_point_skip_changes_no_bit() {
    let device = device();
    let geometry = ParallelBeam::unit_square(12, 16);
    let phantom = Phantom::small_spheres(geometry.pixel_size[0]);
    let data: Vec<f32> = phantom
        .project(&geometry)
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
    for (n, (sampling, back, column_gather, subsets)) in cases.into_iter().enumerate() {
        let run = |skip: bool| {
            let options = EngineOptions {
                back_projector: back,
                column_gather,
                subsets,
                skip_zero_points: skip,
                ..Default::default()
            };
            let mut e = Engine::with_options(&device, sampling.clone(), options).unwrap();
            e.reconstruct(&data, &settings, |_, _| {}).unwrap()
        };
        let (on, off) = (run(true), run(false));
        assert_eq!(
            on.volume, off.volume,
            "case {n}: the skip changed the estimate"
        );
        let zeros = on.records.last().unwrap().zero_points;
        let points = sampling.lattice.len() as u64;
        eprintln!(
            "case {n} ({:?} {:?}, {back:?}, {subsets} subsets): {zeros} of {points} points at 0",
            sampling.lattice.kind, sampling.kernel
        );
        assert!(zeros > points / 20, "case {n}: only {zeros} points at 0");
        assert_eq!(
            on.records.iter().map(|r| r.zero_points).collect::<Vec<_>>(),
            off.records
                .iter()
                .map(|r| r.zero_points)
                .collect::<Vec<_>>()
        );
    }
    assert_clean(&device);
}
