//! The roofline's parts: the probes run clean and measure something, and
//! the work the roofline counts for a gather is the matrix's own.

use crate::common::*;
use std::collections::HashSet;
use vkem::engine::probe::{self, ProbeSizes};
use vkem::experiments::roofline::{forward_work, gather_work};
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};

#[test]
fn probes_run_clean_and_measure_positive_rates() {
    let device = device();
    let small = ProbeSizes {
        fma_invocations: 1 << 10,
        fma_iterations: 1 << 8,
        stream_vec4s: 1 << 14,
        image: [16, 16, 16],
        repeats: 1,
    };
    let b = probe::measure(&device, small).unwrap();
    for (name, v) in [
        ("flops", b.flops_per_second),
        ("buffer bytes", b.buffer_bytes_per_second),
        ("image loads", b.image_loads_per_second),
    ] {
        assert!(v.is_finite() && v > 0.0, "{name} per second: {v}");
    }
    assert_clean(&device);
}

fn small_cc() -> Sampling {
    let lattice = Lattice::centred(LatticeKind::Cc, [6, 5, 4], 0.3).unwrap();
    let geometry = ParallelBeam {
        angles: deg(&[0.0, 33.0, 90.0, 160.0, 271.0]),
        nu: 9,
        nv: 6,
        pixel_size: [0.27, 0.3],
        center_offset: [0.02, 0.0],
    };
    Sampling::new(geometry, lattice, 0.11).unwrap()
}

/// CC's binned gather loads, per point column and angle, one binned ratio
/// per slice for each pixel column whose samples meet the column: the
/// distinct (column, pixel column, angle) of the matrix's non-zero entries,
/// times the slices (every row here reaches a slice), plus one store per point.
#[test]
fn cc_gather_count_is_the_matrix_support() {
    let s = small_cc();
    let [nx, ny, nz] = s.lattice.dims;
    let mut met = HashSet::new();
    for k in 0..s.geometry.angles.len() {
        for a in 0..s.geometry.nu {
            for b in 0..s.geometry.nv {
                s.for_each_matrix_entry(k, a, b, |j, w| {
                    if w > 0.0 {
                        let column = j % (nx * ny) as usize;
                        met.insert((column, a, k));
                    }
                });
            }
        }
    }
    let expected = (met.len() as u64 * u64::from(nz) + u64::from(nx * ny * nz)) as f64;
    assert_eq!(gather_work(&s).accesses, expected);
    // The forward pass's loads: every visited sample, at least the entries.
    let entries: usize = (0..s.geometry.angles.len())
        .map(|k| {
            let mut n = 0;
            for a in 0..s.geometry.nu {
                for b in 0..s.geometry.nv {
                    s.for_each_matrix_entry(k, a, b, |_, _| n += 1);
                }
            }
            n
        })
        .sum();
    assert!(forward_work(&s).accesses >= entries as f64);
}

#[test]
fn roofline_refuses_an_existing_report_and_keeps_it() {
    let dir = scratch("roofline-out");
    let out = dir.join("roofline.md");
    std::fs::write(&out, "mine").unwrap();
    let result = vkem_command()
        .args(["roofline", "--size", "8", "--angles", "4", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!result.status.success());
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(stderr.contains("roofline.md exists"), "{stderr}");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "mine");
}
