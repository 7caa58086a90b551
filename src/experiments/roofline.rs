//! The roofline per pass (`vkem roofline`, BENCHMARKS.md): this machine's
//! bounds from the probes ([`crate::engine::probe`]), then, for CC N^3 and
//! the BCC lattice of equal density (the sampled model, nearest neighbour,
//! step pitch / 2), each MLEM phase's device seconds beside the work it
//! does, counted on the CPU by walking the shaders' own loops:
//! - forward: the samples every ray visits (one texel load each);
//! - gather: the samples the column scans evaluate and the ratio loads
//!   (CC: the binned ratios of every pixel column a point's samples meet,
//!   for each of its slices; BCC: per pixel column whose samples fall near
//!   the column, the rows of each block, once per chunk of held samples);
//! - correction: three texel accesses per datum; update: four per point.
//!
//! Each phase's rate in texel accesses per second is set against the
//! image-load probe's, and the same counts against an H100's published
//! bounds (3.35e12 bytes/s, 6.7e13 flop/s FP32), each access taken as 4
//! bytes from memory and the flops per access counted in the GLSL.

use crate::engine::probe::{self, Bounds, ProbeSizes};
use crate::engine::table::{HERE_CHUNK, SLICE_BLOCK};
use crate::engine::{Engine, MlemSettings};
use crate::model::geometry::{ParallelBeam, Sampling};
use crate::model::lattice::{Lattice, LatticeKind};
use crate::model::phantom::Phantom;
use crate::report::markdown::Table;
use crate::vk::Device;
use anyhow::{Context as _, Result};
use std::collections::{HashMap, HashSet};
use std::sync::Arc;

/// An H100 SXM's published bounds.
pub const H100_BYTES_PER_SECOND: f64 = 3.35e12;
pub const H100_FLOPS_PER_SECOND: f64 = 6.7e13;

/// The work of one phase per iteration.
pub struct Work {
    /// Texel loads and stores.
    pub accesses: f64,
    /// FP32 operations (counted in the GLSL per loop iteration).
    pub flops: f64,
}

/// The samples the forward pass visits: the clipped range of every ray.
pub fn visited_samples(s: &Sampling) -> u64 {
    let g = &s.geometry;
    let mut n = 0u64;
    for k in 0..g.angles.len() {
        for b in 0..g.nv {
            for a in 0..g.nu {
                let (u, v) = s.pixel_uv(a, b);
                if let Some((lo, hi)) = s.ray_sample_range(k, u, v) {
                    n += u64::from(hi - lo + 1);
                }
            }
        }
    }
    n
}

/// The forward pass: one load per visited sample; sample_coords (11
/// flops), the rounding (3; BCC's nearest_bcc_at 16) and the sum (1).
pub fn forward_work(s: &Sampling) -> Work {
    let samples = visited_samples(s) as f64;
    let per_sample = match s.lattice.kind {
        LatticeKind::Cc => 15.0,
        LatticeKind::Bcc => 28.0,
    };
    Work {
        accesses: samples,
        flops: per_sample * samples,
    }
}

/// The gather: per column and angle, the footprint's scan (glsl footprint():
/// pixel columns times samples, each sample_coords and a rounding, 13
/// flops; BCC's union footprint and in-plane distances, 21), the ratio
/// loads with one multiply-add each, and BCC's decisions (per row, each
/// held sample's two additions and comparison).
pub fn gather_work(s: &Sampling) -> Work {
    let c = &s.constants;
    let lattice = &s.lattice;
    let [nx, ny, nz] = lattice.dims;
    let bcc = lattice.kind == LatticeKind::Bcc;
    let block = SLICE_BLOCK;
    let blocks = nz.div_ceil(block);
    let reach_u = c.margin;
    let mut scanned = 0f64;
    let mut loads = 0f64;
    // BCC: each row's decision of each held sample (two additions and a
    // comparison).
    let mut decisions = 0f64;
    // Rows of each block (row_range over its first and last slice's height).
    let rows_of_block = |k0: u32| -> f64 {
        let k1 = (k0 + block - 1).min(nz - 1);
        let z = |k: u32| {
            let p = lattice.position([0, 0, k]);
            p[2] as f32
        };
        let reach = c.cell_half_v + c.margin;
        let lo = (((z(k0) - reach - c.v0) * c.inv_dv).ceil() as i64).max(0);
        let hi = (((z(k1) + reach - c.v0) * c.inv_dv).floor() as i64).min(i64::from(c.nv) - 1);
        (hi - lo + 1).max(0) as f64
    };
    let block_rows: f64 = (0..blocks).map(|b| rows_of_block(b * block)).sum();
    for (k, e) in s.angle_table.iter().enumerate() {
        // Which pixel columns each lattice column's samples meet, and how
        // many of them (BCC: in its even or odd square).
        let mut met: HashSet<(i64, i64, u32)> = HashSet::new();
        let mut held: HashMap<(i64, i64, u32), u32> = Default::default();
        for a in 0..c.nu {
            let (u, v) = s.pixel_uv(a, 0);
            for t in 0..c.n_samples {
                let q = s.sample_coords(k, u, v, t);
                let even = ((q[0] + 0.5).floor() as i64, (q[1] + 0.5).floor() as i64);
                if bcc {
                    let odd = (q[0].floor() as i64, q[1].floor() as i64);
                    *held.entry((even.0, even.1, a)).or_default() += 1;
                    if odd != even {
                        *held.entry((odd.0, odd.1, a)).or_default() += 1;
                    }
                } else {
                    met.insert((even.0, even.1, a));
                }
            }
        }
        for i in 0..nx {
            for j in 0..ny {
                let p = lattice.position([i, j, 0]);
                let (x, y) = (p[0] as f32, p[1] as f32);
                let mut u_lo = x * e.cos + y * e.sin;
                let mut u_hi = u_lo;
                let mut t_lo = y * e.cos - x * e.sin;
                let mut t_hi = t_lo;
                if bcc {
                    let o = lattice.position([i, j, 1]);
                    let (xo, yo) = (o[0] as f32, o[1] as f32);
                    let uo = xo * e.cos + yo * e.sin;
                    let to = yo * e.cos - xo * e.sin;
                    u_lo = u_lo.min(uo);
                    u_hi = u_hi.max(uo);
                    t_lo = t_lo.min(to);
                    t_hi = t_hi.max(to);
                }
                let a_lo = ((u_lo - e.cell_half_u - reach_u - c.u0) * c.inv_du)
                    .ceil()
                    .max(0.0);
                let a_hi = ((u_hi + e.cell_half_u + reach_u - c.u0) * c.inv_du)
                    .floor()
                    .min(c.nu as f32 - 1.0);
                let s_lo = ((t_lo - e.cell_half_t - c.margin - c.t0) * c.inv_dt)
                    .ceil()
                    .max(0.0);
                let s_hi = ((t_hi + e.cell_half_t + c.margin - c.t0) * c.inv_dt)
                    .floor()
                    .min(c.n_samples as f32 - 1.0);
                let pixels = (a_hi - a_lo + 1.0).max(0.0) as f64;
                let samples = (s_hi - s_lo + 1.0).max(0.0) as f64;
                scanned += f64::from(blocks) * pixels * samples;
                if pixels == 0.0 {
                    continue;
                }
                for a in a_lo as u32..=a_hi as u32 {
                    let key = (i64::from(i), i64::from(j), a);
                    if bcc {
                        if let Some(&n) = held.get(&key) {
                            loads += f64::from(n.div_ceil(HERE_CHUNK)) * block_rows;
                            decisions += f64::from(n) * block_rows;
                        }
                    } else if met.contains(&key) {
                        loads += f64::from(nz);
                    }
                }
            }
        }
    }
    let scan_flops = if bcc { 21.0 } else { 13.0 };
    Work {
        accesses: loads + f64::from(nx * ny * nz),
        flops: scan_flops * scanned + 2.0 * loads + 3.0 * decisions,
    }
}

/// The bounds and, per lattice and phase, the measured seconds per MLEM
/// iteration (the fastest of `iterations`) against the counted work, as a
/// Markdown report.
pub fn run(device: &Arc<Device>, size: u32, angles: u32, iterations: u32) -> Result<String> {
    let cpu = device.info.device_type == ash::vk::PhysicalDeviceType::CPU;
    let bounds = probe::measure(
        device,
        if cpu {
            ProbeSizes::CPU
        } else {
            ProbeSizes::GPU
        },
    )?;
    let mut report = bounds_line(&device.info.name, &bounds);
    let mut table = Table::new(&[
        "lattice",
        "phase",
        "s/iter",
        "texel accesses",
        "flops",
        "accesses/s",
        "of the load bound",
        "flop/s",
        "of the FP32 bound",
        "at H100 bounds, µs",
    ]);
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let geometry = ParallelBeam::unit_square(angles, size);
        let pitch = geometry.pixel_size[0];
        let lattice = Lattice::for_box(kind, 2.0, 2.0, kind.comparable_spacing(pitch, false))?;
        let sampling = Sampling::new(geometry, lattice, pitch / 2.0)?;
        let data: Vec<f32> = Phantom::shepp_logan()
            .project(&sampling.geometry)
            .iter()
            .map(|&v| v as f32)
            .collect();
        let mut engine = Engine::new(device, sampling.clone())?;
        let settings = MlemSettings {
            iterations: iterations.max(1),
            iterations_per_submit: iterations.max(1),
            ..Default::default()
        };
        let result = engine.reconstruct(&data, &settings, |_, _| {})?;
        let phases: Vec<_> = result
            .records
            .iter()
            .map(|r| {
                r.phases
                    .context("the device has no timestamps: no phase times")
            })
            .collect::<Result<_>>()?;
        let fastest = |f: fn(&crate::mlem::PhaseSeconds) -> f64| {
            phases.iter().map(f).fold(f64::INFINITY, f64::min)
        };
        let data_len = sampling.geometry.len() as f64;
        let points = sampling.lattice.len() as f64;
        let rows = [
            ("forward", fastest(|p| p.forward), forward_work(&sampling)),
            (
                "correction",
                fastest(|p| p.correction),
                Work {
                    accesses: 3.0 * data_len,
                    flops: 3.0 * data_len,
                },
            ),
            ("gather", fastest(|p| p.gather), gather_work(&sampling)),
            (
                "update",
                fastest(|p| p.update),
                Work {
                    accesses: 4.0 * points,
                    flops: 2.0 * points,
                },
            ),
        ];
        for (phase, seconds, w) in rows {
            let h100 =
                (4.0 * w.accesses / H100_BYTES_PER_SECOND).max(w.flops / H100_FLOPS_PER_SECOND);
            table.row(&[
                kind.name().to_string(),
                phase.to_string(),
                format!("{seconds:.4}"),
                format!("{:.3e}", w.accesses),
                format!("{:.3e}", w.flops),
                format!("{:.3e}", w.accesses / seconds),
                format!(
                    "{:.2}",
                    w.accesses / seconds / bounds.image_loads_per_second
                ),
                format!("{:.3e}", w.flops / seconds),
                format!("{:.3}", w.flops / seconds / bounds.flops_per_second),
                format!("{:.1}", 1e6 * h100),
            ]);
        }
    }
    report.push_str(&table.finish());
    Ok(report)
}

/// The probes' figures as one line.
pub fn bounds_line(device: &str, b: &Bounds) -> String {
    format!(
        "device: {device}\n\nbounds: {:.3e} flop/s FP32, {:.3e} bytes/s through storage buffers, \
         {:.3e} r32f image loads/s\n\n",
        b.flops_per_second, b.buffer_bytes_per_second, b.image_loads_per_second
    )
}
