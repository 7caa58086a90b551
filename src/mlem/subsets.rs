//! Ordered subsets (OSEM, DESIGN section 9): which angles each subset
//! holds and the order the subsets are visited in.
//!
//! Subset q holds the angles q, q + S, q + 2S, ... (interleaved, so that
//! each spans the orbit evenly). The subsets are visited in bit-reversed
//! order of q (0, S/2, S/4, 3S/4, ... for a power of two; other S skip the
//! reversed values of S and beyond), so that consecutive sub-iterations
//! look from far-apart directions. S = 1 is MLEM: one subset of every
//! angle, in order.

use anyhow::{ensure, Result};

/// The subsets of `angles` angles, in visiting order, each as the angle
/// indices it holds (ascending).
pub fn ordered_subsets(angles: u32, subsets: u32) -> Result<Vec<Vec<usize>>> {
    ensure!(
        subsets >= 1 && subsets <= angles,
        "subsets: {subsets} subsets of {angles} angles; choose 1 to {angles}"
    );
    let s = subsets as usize;
    let bits = usize::BITS - (s - 1).leading_zeros();
    let reversed = |q: usize| {
        if bits == 0 {
            0
        } else {
            q.reverse_bits() >> (usize::BITS - bits)
        }
    };
    let order: Vec<usize> = (0..1usize << bits)
        .map(reversed)
        .filter(|&q| q < s)
        .collect();
    debug_assert_eq!(order.len(), s);
    Ok(order
        .into_iter()
        .map(|q| (q..angles as usize).step_by(s).collect())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subsets_interleave_every_angle_once_in_bit_reversed_order() {
        assert_eq!(ordered_subsets(5, 1).unwrap(), vec![vec![0, 1, 2, 3, 4]]);
        let s = ordered_subsets(8, 4).unwrap();
        assert_eq!(s, vec![vec![0, 4], vec![2, 6], vec![1, 5], vec![3, 7]]);
        for (m, n) in [(7, 3), (64, 8), (10, 10), (9, 6)] {
            let s = ordered_subsets(m, n).unwrap();
            assert_eq!(s.len(), n as usize);
            let mut all: Vec<usize> = s.concat();
            all.sort();
            assert_eq!(
                all,
                (0..m as usize).collect::<Vec<_>>(),
                "{m} angles, {n} subsets"
            );
            // Sizes differ by at most one.
            let (lo, hi) = (s.iter().map(Vec::len).min(), s.iter().map(Vec::len).max());
            assert!(hi.unwrap() - lo.unwrap() <= 1);
        }
        assert_eq!(ordered_subsets(6, 3).unwrap()[1], vec![2, 5]);
        assert!(ordered_subsets(4, 5)
            .unwrap_err()
            .to_string()
            .contains("1 to 4"));
        assert!(ordered_subsets(4, 0).is_err());
    }
}
