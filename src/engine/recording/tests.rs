//! The recording's unit tests: barriers, chains, timestamps, subsets.

use super::*;
use crate::engine::limits;
use crate::engine::PairKey;
use crate::model::chord::Model;
use crate::model::geometry::{ParallelBeam, Sampling};
use crate::model::kernel::{BackProjector, Kernel};
use crate::model::lattice::Lattice;
use crate::model::lattice::LatticeKind;
use ash::vk;

fn matched(lattice: LatticeKind, kernel: Kernel, model: Model) -> PairKey {
    PairKey {
        lattice,
        kernel,
        back: BackProjector::Matched,
        model,
    }
}

/// The reflected access of the passes of `pair`.
fn access_of(pair: PairKey) -> impl Fn(Pass) -> Access {
    move |pass| pair.access(pass).unwrap()
}

fn bcc_quintic() -> impl Fn(Pass) -> Access {
    access_of(matched(
        LatticeKind::Bcc,
        Kernel::QuinticBoxPrefiltered,
        Model::Sampled,
    ))
}

/// The reflected access of `pass` for the CC nearest-neighbour chord
/// pair, which has every pass but the prefilters'.
fn access(pass: Pass) -> Access {
    access_of(matched(LatticeKind::Cc, Kernel::Nearest, Model::Chord))(pass)
}

fn dispatches() -> Dispatches {
    Dispatches {
        rays: [1, 1, 1],
        points: [1, 1, 1],
        forward_columns: false,
        prefilter: None,
        prefilter_back: false,
        angles: 1,
        angles_per_gather: 1,
        gather: GatherForm::PerPoint,
        n_data: 1,
        subsets: std::iter::once(0..1).collect(),
        subset_sensitivity: SubsetSensitivity::Whole,
        nz: 1,
        skip_zero_points: false,
        clip_rays: false,
        skip_zero_rays: false,
        pairs: vec![0],
        ray_factors: false,
        background: false,
        attenuation: false,
        prior: false,
        relaxation: None,
        angles_per_transmission: 1,
        psf_steps: 0,
        collimator_planes: 0,
        correction_groups_most: MAX_CORRECTION_GROUPS,
    }
}

/// The index of the first dispatch of `pass` in `ops`.
fn position_of(ops: &[Op], pass: Pass) -> usize {
    ops.iter()
        .position(|op| matches!(op, Op::Dispatch { pass: p, .. } if *p == pass))
        .unwrap_or_else(|| panic!("no {pass:?} among the ops"))
}

#[test]
fn every_pass_waits_for_its_producer() {
    let ops = mlem_ops(2, &dispatches(), true, false);
    let plan = plan_barriers(&ops, access);
    // Skip the clears, the first timestamp and the first forward.
    for (i, (op, barrier)) in ops.iter().zip(&plan).enumerate().skip(5) {
        if let Op::Dispatch { pass, .. } = op {
            // Each pass of an iteration consumes the previous one's output.
            assert!(barrier.is_some(), "op {i} ({pass:?}) has no barrier");
        }
    }
    // The three clears touch different buffers: no barrier between
    // them, and none before the first.
    assert_eq!(&plan[..3], [None; 3]);
    // The first forward only reads the volume, which nothing wrote.
    assert_eq!(plan[4], None);
    assert!(plan.iter().flatten().all(|b| !b.src_stage.is_empty()));
}

#[test]
fn metrics_wait_for_the_update_and_the_next_forward_need_not_wait_for_them() {
    let ops = mlem_ops(2, &dispatches(), false, true);
    let plan = plan_barriers(&ops, access);
    let metrics: Vec<usize> = ops
        .iter()
        .enumerate()
        .filter(|(_, op)| {
            matches!(
                op,
                Op::Dispatch {
                    pass: Pass::Metrics,
                    ..
                }
            )
        })
        .map(|(i, _)| i)
        .collect();
    assert_eq!(metrics.len(), 2);
    for &i in &metrics {
        assert!(
            plan[i].is_some(),
            "metrics read the volume the update wrote"
        );
        // The next forward projection only reads the volume, as the metrics do.
        assert!(plan[i + 1].is_none());
    }
}

#[test]
fn prefilter_passes_are_chained() {
    let d = Dispatches {
        prefilter: Some(PrefilterDispatch::Lines),
        prefilter_back: true,
        ..dispatches()
    };
    let ops = mlem_ops(1, &d, false, false);
    let plan = plan_barriers(
        &ops,
        access_of(matched(
            LatticeKind::Cc,
            Kernel::CubicPrefiltered,
            Model::Sampled,
        )),
    );
    // Three clears, then x, y, z prefilter of the coefficients, forward.
    assert!(matches!(
        ops[3],
        Op::Dispatch {
            pass: Pass::Prefilter(PrefilterTarget::Coefficients, 0),
            ..
        }
    ));
    assert_eq!(plan[3], None, "the x pass reads the volume nothing wrote");
    for (i, barrier) in plan.iter().enumerate().take(7).skip(4) {
        assert!(barrier.is_some(), "op {i} reads what op {} wrote", i - 1);
    }
    // The update waits for the last prefilter pass of the back-projection.
    let u = position_of(&ops, Pass::Update);
    // The slice occupancy is cleared for the update to mark.
    assert_eq!(ops[u - 1], Op::Clear(Resource::SliceOccupancy));
    assert!(matches!(
        ops[u - 2],
        Op::Dispatch {
            pass: Pass::Prefilter(PrefilterTarget::Backprojection, 2),
            ..
        }
    ));
    assert!(plan[u].is_some());
}

#[test]
fn chebyshev_steps_alternate_their_iterates_and_end_in_the_target() {
    let d = Dispatches {
        prefilter: Some(PrefilterDispatch::Chebyshev { steps: 6 }),
        prefilter_back: true,
        ..dispatches()
    };
    let ops = d.back_ops(0);
    // The gather, then six steps, each waiting for the one before.
    assert_eq!(ops.len(), 7);
    let plan = plan_barriers(&ops, bcc_quintic());
    let roles: Vec<ChebyshevStep> = ops[1..]
        .iter()
        .enumerate()
        .map(|(i, op)| match op {
            Op::Dispatch {
                pass: Pass::Chebyshev(PrefilterTarget::Backprojection, role),
                constants,
                ..
            } => {
                assert_eq!(constants.step, i as u32);
                *role
            }
            other => panic!("{other:?}"),
        })
        .collect();
    use ChebyshevStep::*;
    assert_eq!(roles, [First, Second, Odd, Even, Odd, Last]);
    assert!(plan[1..].iter().all(Option::is_some));
    // The last step writes the back-projection; the update waits for it.
    let Op::Dispatch { pass, .. } = ops[6] else {
        panic!("{:?}", ops[6])
    };
    let (_, writes) = bcc_quintic()(pass);
    assert_eq!(writes, [Resource::Backprojection]);
}

#[test]
fn the_psf_chain_precedes_the_forward_and_follows_every_gather() {
    for (lattice, steps) in [(LatticeKind::Cc, 3u8), (LatticeKind::Bcc, 6)] {
        let d = Dispatches {
            psf_steps: steps,
            ..dispatches()
        };
        let access = access_of(matched(lattice, Kernel::Nearest, Model::Sampled));
        let step_of = |op: &Op, target: PrefilterTarget| match op {
            Op::Dispatch {
                pass: Pass::Psf(t, s),
                ..
            } if *t == target => Some(*s),
            _ => None,
        };
        for (ops, target) in [
            (d.forward_ops(0), PrefilterTarget::Coefficients),
            (d.back_ops(0), PrefilterTarget::Backprojection),
            (d.sensitivity_ops(), PrefilterTarget::Sensitivity),
        ] {
            let chain: Vec<u8> = ops.iter().filter_map(|op| step_of(op, target)).collect();
            assert_eq!(
                chain,
                (0..steps).collect::<Vec<_>>(),
                "{lattice:?} {target:?}"
            );
            let plan = plan_barriers(&ops, &access);
            let first = ops
                .iter()
                .position(|op| step_of(op, target).is_some())
                .unwrap();
            // Each step waits for the one before it (or for the gather).
            for (i, barrier) in plan.iter().enumerate().skip(first.max(1)) {
                assert!(barrier.is_some(), "{lattice:?} {target:?}: op {i}");
            }
            // The last step writes the target, which the forward samples.
            let (_, writes) = access(Pass::Psf(target, steps - 1));
            let written = match target {
                PrefilterTarget::Coefficients => Resource::Coefficients,
                PrefilterTarget::Backprojection => Resource::Backprojection,
                PrefilterTarget::Sensitivity => Resource::Sensitivity,
            };
            assert_eq!(writes, [written], "{lattice:?} {target:?}");
        }
        // The forward projection reads the blurred volume.
        let ops = d.forward_ops(0);
        let Some(Op::Dispatch {
            pass, constants, ..
        }) = ops.last()
        else {
            panic!("{ops:?}")
        };
        assert_eq!(*pass, Pass::Forward);
        assert_eq!(constants.angle_end, d.angles);
        assert!(access(Pass::Forward).0.contains(&Resource::Coefficients));
    }
}

#[test]
fn a_timestamp_follows_every_phase_of_every_iteration() {
    let ops = mlem_ops(2, &dispatches(), true, false);
    let stamps: Vec<u32> = ops
        .iter()
        .filter_map(|op| match op {
            Op::Timestamp(n) => Some(*n),
            _ => None,
        })
        .collect();
    assert_eq!(stamps, (0..=10).collect::<Vec<u32>>());
    assert_eq!(Phase::Metrics.timestamp(1), 10);
    // The forward projection's stamp follows the forward pass at once.
    let i = ops
        .iter()
        .position(|op| *op == Op::Timestamp(Phase::Forward.timestamp(0)))
        .unwrap();
    assert!(matches!(
        ops[i - 1],
        Op::Dispatch {
            pass: Pass::Forward,
            ..
        }
    ));
    assert!(!mlem_ops(2, &dispatches(), false, false)
        .iter()
        .any(|op| matches!(op, Op::Timestamp(_))));
}

#[test]
fn one_subset_is_mlem_and_more_bring_each_subsets_sensitivity() {
    let d = Dispatches {
        angles: 6,
        angles_per_gather: 6,
        subsets: std::iter::once(0..6).collect(),
        ..dispatches()
    };
    // MLEM: every pass covers every angle, nothing is copied, points
    // no ray sees are held at 0.
    for op in mlem_ops(2, &d, false, false) {
        match op {
            Op::Dispatch { constants, .. } => {
                assert_eq!((constants.angle_begin, constants.angle_end), (0, 6));
                assert_eq!(constants.keep_unseen, 0);
            }
            Op::Copy { .. } => panic!("MLEM copies nothing"),
            _ => {}
        }
    }
    let d = d.with_subsets(vec![0..3, 3..6], SubsetSensitivity::Stored);
    let ops = osem_ops(1, 2, &d, Recorded::HOST);
    // Sub-iterations 1 and 2 visit subsets 1 and 0.
    let forwards: Vec<(u32, u32, [u32; 3])> = ops
        .iter()
        .filter_map(|op| match op {
            Op::Dispatch {
                pass: Pass::Forward,
                constants,
                groups,
            } => Some((constants.angle_begin, constants.angle_end, *groups)),
            _ => None,
        })
        .collect();
    assert_eq!(forwards[0].0..forwards[0].1, 3..6);
    assert_eq!(forwards[0].2[2], 3, "one layer of workgroups per angle");
    assert_eq!(forwards[1].0..forwards[1].1, 0..3);
    // The tail projects every angle.
    assert_eq!(forwards[2].0..forwards[2].1, 0..6);
    // Without it the recording ends with the last update.
    let untailed = osem_ops(
        1,
        2,
        &d,
        Recorded {
            tail: false,
            ..Recorded::HOST
        },
    );
    let last_update = ops
        .iter()
        .rposition(|op| {
            matches!(
                op,
                Op::Dispatch {
                    pass: Pass::Update,
                    ..
                }
            )
        })
        .unwrap();
    assert_eq!(untailed[..], ops[..=last_update]);
    let copies = ops
        .iter()
        .filter(|op| matches!(op, Op::Copy { .. }))
        .count();
    assert_eq!(copies, 2);
    // The update waits for its subset's sensitivity to be copied in.
    let plan = plan_barriers(&ops, access);
    let u = position_of(&ops, Pass::Update);
    // The slices' rectangles are remade at a full iteration's first subset
    // only (cleared, then marked): this submit starts at subset 1, whose
    // update keeps the last ones; subset 0's remakes them.
    let updates: Vec<usize> = ops
        .iter()
        .enumerate()
        .filter_map(|(i, op)| match op {
            Op::Dispatch {
                pass: Pass::Update,
                constants,
                ..
            } => Some((i, constants.track_occupancy)),
            _ => None,
        })
        .map(|(i, track)| {
            let cleared = ops[i - 1] == Op::Clear(Resource::SliceOccupancy);
            assert_eq!(
                cleared,
                track == 1,
                "update at {i}: a clear exactly where it marks"
            );
            i
        })
        .collect();
    assert_eq!(updates.len(), 2);
    assert!(ops[updates[1] - 1] == Op::Clear(Resource::SliceOccupancy));
    assert!(matches!(
        ops[u - 1],
        Op::Copy {
            dst: Resource::Sensitivity,
            ..
        }
    ));
    let b = plan[u].expect("the update reads what the copy wrote");
    assert!(b.src_stage.contains(vk::PipelineStageFlags::TRANSFER));
    // The stack is filled subset by subset, each copy after its gather.
    let fill = d.subset_sensitivity_ops();
    assert_eq!(
        fill.iter()
            .filter(|op| matches!(op, Op::Copy { .. }))
            .count(),
        2
    );
    assert!(plan_barriers(&fill, access)
        .iter()
        .skip(1)
        .any(Option::is_some));
}

#[test]
fn the_zero_ray_skip_takes_each_slots_projection_total_from_the_update_before() {
    let d = Dispatches {
        skip_zero_rays: true,
        ..dispatches()
    };
    let ops = mlem_ops(3, &d, false, false);
    let dispatched = |pass: Pass| -> Vec<PassConstants> {
        ops.iter()
            .filter_map(|op| match op {
                Op::Dispatch {
                    pass: p, constants, ..
                } if *p == pass => Some(*constants),
                _ => None,
            })
            .collect()
    };
    // Only the first slot of the submit has its total computed whole.
    let totals = dispatched(Pass::ProjectionTotal);
    assert_eq!(totals.len(), 1);
    assert_eq!(totals[0].slot, 0);
    // Every update stores the total of what it leaves (for slot + 1),
    // every forward and correction skips, the tail's too.
    assert!(dispatched(Pass::Update)
        .iter()
        .all(|c| c.skip_zero_rays == 1));
    for pass in [Pass::Forward, Pass::Correction] {
        let c = dispatched(pass);
        assert_eq!(c.len(), 4);
        assert!(c.iter().all(|c| c.skip_zero_rays == 1), "{pass:?}");
    }
    // The totals are cleared before anything stores one.
    let clear = ops
        .iter()
        .position(|op| *op == Op::Clear(Resource::ProjectionTotals))
        .unwrap();
    assert!(clear < position_of(&ops, Pass::ProjectionTotal));
    // With subsets: no totals, updates store none, the tail projects
    // every ray.
    let d = Dispatches {
        angles: 4,
        angles_per_gather: 4,
        ..d
    }
    .with_subsets(vec![0..2, 2..4], SubsetSensitivity::Stored);
    let ops = osem_ops(0, 2, &d, Recorded::HOST);
    assert!(!ops.iter().any(|op| matches!(
        op,
        Op::Dispatch {
            pass: Pass::ProjectionTotal,
            ..
        }
    )));
    let flags: Vec<(Pass, u32)> = ops
        .iter()
        .filter_map(|op| match op {
            Op::Dispatch {
                pass, constants, ..
            } => Some((*pass, constants.skip_zero_rays)),
            _ => None,
        })
        .collect();
    let tail_correction = flags.iter().rev().find(|(p, _)| *p == Pass::Correction);
    assert_eq!(tail_correction, Some(&(Pass::Correction, 0)));
    assert!(flags
        .iter()
        .filter(|(p, _)| *p == Pass::Update)
        .all(|(_, f)| *f == 0));
}

#[test]
fn write_after_read_is_ordered() {
    let d = dispatches();
    // Forward reads the volume; update then writes it.
    let ops = [d.op(Pass::Forward, 0), d.op(Pass::Update, 0)];
    let plan = plan_barriers(&ops, access);
    assert_eq!(plan[0], None);
    let b = plan[1].expect("WAR needs a barrier");
    assert_eq!(b.src_stage, vk::PipelineStageFlags::COMPUTE_SHADER);
}

#[test]
fn independent_passes_share_no_barrier() {
    let d = dispatches();
    let ops = [d.op(Pass::Forward, 0), d.op(Pass::Sensitivity, 0)];
    assert_eq!(plan_barriers(&ops, access), vec![None, None]);
}

#[test]
fn clear_then_atomic_counters() {
    let d = dispatches();
    let ops = [Op::Clear(Resource::Counters), d.op(Pass::Update, 0)];
    let b = plan_barriers(&ops, access)[1].expect("counters were cleared");
    assert_eq!(b.src_stage, vk::PipelineStageFlags::TRANSFER);
    assert_eq!(b.src_access, vk::AccessFlags::TRANSFER_WRITE);
    assert!(b.dst_stage.contains(vk::PipelineStageFlags::COMPUTE_SHADER));
}

/// A problem beyond lavapipe's budget keeps the fast forms on a GPU.
#[test]
fn the_lavapipe_budget_does_not_slow_a_gpu() {
    assert_eq!(
        limits::loop_budget("llvmpipe (LLVM 15.0.6, 256 bits)"),
        limits::LOOP_BUDGET
    );
    assert_eq!(
        limits::loop_budget("NVIDIA H100 80GB HBM3"),
        limits::GPU_LOOP_BUDGET
    );
    // CC 1500 x 1500 x 8 seen by 1500 x 8 pixels at 2000 angles: one
    // column invocation marches about 4200 samples for 8 rows, beyond
    // 60000 iterations, and the gather's 2000 angles too.
    let n = 1500;
    let pitch = 2.0 / f64::from(n);
    let geometry = ParallelBeam {
        angles: ParallelBeam::full_circle(2000),
        nu: n,
        nv: 8,
        pixel_size: [pitch, pitch],
        center_offset: [0.0, 0.0],
    };
    let lattice = Lattice::centred(LatticeKind::Cc, [n, n, 8], pitch).unwrap();
    let sampling = Sampling::new(geometry, lattice, pitch / 2.0).unwrap();
    let back = BackProjector::Matched;
    let passes = matched(LatticeKind::Cc, Kernel::Nearest, Model::Sampled).passes();
    let lavapipe = Dispatches::new(&sampling, back, &passes, true, true, limits::LOOP_BUDGET);
    let gpu = Dispatches::new(
        &sampling,
        back,
        &passes,
        true,
        true,
        limits::GPU_LOOP_BUDGET,
    );
    assert!(!lavapipe.forward_columns);
    assert!(gpu.forward_columns);
    // The gather's angles go in fewer dispatches on the GPU.
    let angles = |d: &Dispatches| match d.gather {
        GatherForm::SliceBinned { angles_per_gather } => angles_per_gather,
        other => panic!("{other:?}"),
    };
    assert!(
        angles(&gpu) > angles(&lavapipe),
        "{} {}",
        angles(&gpu),
        angles(&lavapipe)
    );
    assert_eq!(angles(&gpu), 2000);
}
