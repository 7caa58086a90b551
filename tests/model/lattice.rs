//! BCC (and CC) storage and nearest-neighbour lookup against brute force.

use crate::rng::Rng;
use vkem::model::lattice::{index_coords, Lattice, LatticeKind};

#[test]
fn every_texel_maps_to_itself() {
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let l = Lattice::centred(kind, [7, 6, 9], 0.3).unwrap();
        let c = l.f32_constants();
        for i in 0..l.len() {
            let t = l.texel(i);
            let p = l.position(t).map(|v| v as f32);
            assert_eq!(
                l.nearest_texel(index_coords(&c, p)),
                Some(t),
                "{kind:?} texel {t:?}"
            );
        }
    }
}

#[test]
fn bcc_interleaving_matches_the_design() {
    let a = 0.5;
    let l = Lattice::centred(LatticeKind::Bcc, [4, 4, 6], a).unwrap();
    let o = l.origin;
    // Odd slices are shifted by a/2 in x and y, slices are a/2 apart.
    let p = l.position([1, 2, 3]);
    let expect = [o[0] + a * 1.5, o[1] + a * 2.5, o[2] + a * 1.5];
    for c in 0..3 {
        assert!((p[c] - expect[c]).abs() < 1e-12);
    }
    assert_eq!(l.len(), 96);
    assert_eq!(l.cell_volume(), a * a * a / 2.0);
}

/// Random points inside the stored region map to the stored point that is
/// truly nearest, found by brute force over all points.
#[test]
fn random_points_map_to_the_nearest_lattice_point() {
    let mut rng = Rng::new(11);
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let l = Lattice::centred(kind, [6, 5, 8], 0.4).unwrap();
        let c = l.f32_constants();
        let points: Vec<[f64; 3]> = (0..l.len()).map(|i| l.position(l.texel(i))).collect();
        let (lo, hi) = l.support_box();
        let mut near_ties = 0;
        for _ in 0..4000 {
            // Stay a cell away from the faces so the nearest point is stored.
            let p: [f64; 3] = [0, 1, 2].map(|k| {
                let margin = l.spacing;
                lo[k] + margin + (hi[k] - lo[k] - 2.0 * margin) * rng.uniform()
            });
            let p32 = p.map(|v| v as f32);
            let got = l.nearest_texel(index_coords(&c, p32)).expect("stored");
            let q = p32.map(f64::from);
            let d2 = |x: &[f64; 3]| (0..3).map(|k| (x[k] - q[k]).powi(2)).sum::<f64>();
            let mut order: Vec<(f64, usize)> = points.iter().map(d2).zip(0..).collect();
            order.sort_by(|a, b| a.0.total_cmp(&b.0));
            let best = order[0].1;
            if l.index(got) != best {
                // Only acceptable where two points are equally near to f32 precision.
                let gap = (order[1].0 - order[0].0) / order[0].0.max(1e-12);
                assert!(
                    gap < 1e-5,
                    "{kind:?}: point {p:?} mapped to {got:?}, nearest is {:?}",
                    l.texel(best)
                );
                assert_eq!(l.index(got), order[1].1);
                near_ties += 1;
            }
        }
        assert!(near_ties < 5, "{kind:?}: {near_ties} near ties");
    }
}

/// An exact tie between the two sub-lattices goes to the even one.
#[test]
fn ties_go_to_the_even_sublattice() {
    let l = Lattice::centred(LatticeKind::Bcc, [4, 4, 8], 1.0).unwrap();
    // Index point (1.25, 1.25, 1.25) is at distance^2 3/16 from both (1,1,1) and (1.5,1.5,1.5).
    assert_eq!(l.nearest_texel([1.25, 1.25, 1.25]), Some([1, 1, 2]));
    assert_eq!(l.nearest_texel([1.3, 1.3, 1.3]), Some([1, 1, 3]));
}
