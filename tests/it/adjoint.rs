//! The dot-product test <A x, y> = <x, A^T y> for the GPU pair (gather
//! back-projection) and for the f64 CPU pair.

use crate::common::*;
use vkem::engine::Engine;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::reference;

fn problems(kind: LatticeKind) -> Vec<Sampling> {
    let mut v = vec![awkward_sampling(kind)];
    // A detector narrower than the volume, dt larger than the spacing.
    let lattice = Lattice::centred(kind, [10, 12, 9], 0.2).unwrap();
    let geometry = ParallelBeam {
        angles: deg(&[0.0, 45.0, 90.0, 180.0, 250.0]),
        nu: 6,
        nv: 11,
        pixel_size: [0.23, 0.15],
        center_offset: [0.0, 0.05],
    };
    v.push(Sampling::new(geometry, lattice, 1.3 * 0.2).unwrap());
    // A step a tenth of the spacing: BCC's column gather holds more samples
    // near a column than one chunk (HERE_CHUNK) and walks the rows per chunk.
    let lattice = Lattice::centred(kind, [7, 6, 8], 0.25).unwrap();
    let geometry = ParallelBeam {
        angles: deg(&[0.0, 30.0, 100.0, 200.0]),
        nu: 9,
        nv: 7,
        pixel_size: [0.21, 0.3],
        center_offset: [0.03, -0.02],
    };
    v.push(Sampling::new(geometry, lattice, 0.025).unwrap());
    v
}

fn gpu_adjoint(kind: LatticeKind) {
    let device = device();
    for (n, sampling) in problems(kind).into_iter().enumerate() {
        let mut engine = Engine::new(&device, sampling).unwrap();
        let Adjoint {
            lhs,
            rhs,
            mismatch: rel,
            ..
        } = adjoint_check(&mut engine, 7 + n as u64);
        eprintln!(
            "{kind:?} problem {n}: <Ax,y> = {lhs:.9e}, <x,A^T y> = {rhs:.9e}, relative {rel:.2e}"
        );
        assert!(lhs > 0.0, "the forward projection saw nothing");
        assert!(
            rel <= 1e-5,
            "{kind:?} problem {n}: adjoint mismatch {rel:.3e}"
        );
    }
    assert_clean(&device);
}

#[test]
fn gpu_pair_is_the_exact_transpose_cc() {
    gpu_adjoint(LatticeKind::Cc);
}

#[test]
fn gpu_pair_is_the_exact_transpose_bcc() {
    gpu_adjoint(LatticeKind::Bcc);
}

#[test]
fn cpu_pair_is_the_exact_transpose() {
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        for (n, sampling) in problems(kind).into_iter().enumerate() {
            let mut rng = Rng::new(100 + n as u64);
            let x = to_f64(&rng.values(sampling.lattice.len(), 0.1, 1.0));
            let y = to_f64(&rng.values(sampling.geometry.len(), 0.1, 1.0));
            let lhs = dot(&reference::forward(&sampling, &x), &y);
            let rhs = dot(&x, &reference::back(&sampling, &y));
            let rel = (lhs - rhs).abs() / lhs.abs();
            assert!(lhs > 0.0);
            assert!(
                rel <= 1e-12,
                "{kind:?} problem {n}: CPU adjoint mismatch {rel:.3e}"
            );
        }
    }
}

/// `back` is the whole transpose whatever the engine last projected: the
/// zero-point skip (points whose estimate is 0 are not gathered) belongs
/// to MLEM's iterations only. A forward projection of a volume that is 0
/// almost everywhere must not make the next back-projection 0 there.
#[test]
fn back_projection_after_a_sparse_forward_projection_is_the_whole_transpose() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let sampling = awkward_sampling(kind);
        let mut engine = Engine::new(&device, sampling.clone()).unwrap();
        let mut rng = Rng::new(31);
        let y = rng.values(sampling.geometry.len(), 0.1, 1.0);
        let mut sparse = vec![0.0f32; sampling.lattice.len()];
        sparse[sampling.lattice.len() / 2] = 1.0;
        engine.forward(&sparse).unwrap();
        let after = to_f64(&engine.back(&y).unwrap());
        let truth = reference::back(&sampling, &to_f64(&y));
        let (rel, _) = relative_l2(&after, &truth);
        assert!(
            rel < 1e-5,
            "{kind:?}: back after a sparse forward is {rel:.2e} off A^T y"
        );
    }
    assert_clean(&device);
}
