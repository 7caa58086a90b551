//! Slabs through one device (docs/how-it-works.md, "Slabs"): a problem split into
//! z-slabs and streamed through one engine gives the whole problem's
//! forward projection, back-projection and reconstruction bit for bit, on
//! both lattices, with every kernel a slab can hold, both models, sub-rays,
//! the unmatched back-projector, OSEM, every skip on and off, and the
//! physics terms; its counts are the whole problem's and its
//! log-likelihood equal to rounding.

use crate::common::*;
use std::sync::Arc;
use vkem::engine::{Engine, EngineOptions, MlemSettings, SlabEngine, SlabSplit};
use vkem::model::chord::Model;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::kernel::{BackProjector, Kernel};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::vk::Device;

/// A problem with tall slabs' worth of slices, rows that do not line up
/// with them (dv / spacing irrational-ish) and a centre offset.
fn problem(kind: LatticeKind, kernel: Kernel, model: Model, rays: u32) -> Sampling {
    // Tall enough for slabs thinner than the lattice with the halo of the
    // widest kernel (the quintic box spline reaches 2 spacings).
    let wide = kernel.radius() >= 2;
    let lattice = match (kind, wide) {
        (LatticeKind::Cc, false) => Lattice::centred(kind, [9, 8, 20], 0.2).unwrap(),
        (LatticeKind::Cc, true) => Lattice::centred(kind, [7, 6, 36], 0.2).unwrap(),
        (LatticeKind::Bcc, false) => Lattice::centred(kind, [7, 6, 28], 0.26).unwrap(),
        (LatticeKind::Bcc, true) => Lattice::centred(kind, [6, 5, 52], 0.26).unwrap(),
    };
    let dv = 0.173;
    let height = lattice.position(lattice.texel(lattice.len() - 1))[2] * 2.0;
    let geometry = ParallelBeam {
        angles: deg(&[0.0, 45.0, 90.0, 180.0, 17.3, 123.4, 301.7]),
        nu: 13,
        nv: (height / dv).ceil() as u32 + 2,
        pixel_size: [0.19, dv],
        center_offset: [0.031, -0.027],
    };
    let dt = 0.37 * lattice.spacing;
    Sampling::with_kernel(geometry, lattice, dt, kernel)
        .unwrap()
        .with_model(model)
        .unwrap()
        .with_rays_per_pixel(rays)
        .unwrap()
}

/// Every pair a slab holds: (lattice, kernel, model, rays, back-projector).
fn pairs() -> Vec<(LatticeKind, Kernel, Model, u32, BackProjector)> {
    use BackProjector::{Matched, VoxelDriven};
    use Kernel::*;
    use LatticeKind::{Bcc, Cc};
    use Model::{Chord, Sampled};
    vec![
        (Cc, Nearest, Chord, 1, Matched),
        (Cc, Nearest, Sampled, 1, Matched),
        (Cc, Nearest, Sampled, 2, Matched),
        (Cc, Nearest, Chord, 2, Matched),
        (Cc, Trilinear, Sampled, 1, Matched),
        (Cc, CubicBspline, Sampled, 1, Matched),
        (Cc, Nearest, Sampled, 1, VoxelDriven),
        (Bcc, Nearest, Chord, 1, Matched),
        (Bcc, Nearest, Sampled, 1, Matched),
        (Bcc, Nearest, Sampled, 2, Matched),
        (Bcc, LinearBox, Sampled, 1, Matched),
        (Bcc, QuinticBox, Sampled, 1, Matched),
    ]
}

/// A volume with empty space (a block of zeros and scattered zeros), so
/// that the skips have something to skip.
fn volume(lattice: &Lattice, seed: u64) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    let values = rng.values(lattice.len(), 0.2, 1.0);
    values
        .iter()
        .enumerate()
        .map(|(j, &v)| {
            let [x, y, _] = lattice.texel(j);
            if (x < 2 && y < 3) || j % 7 == 0 {
                0.0
            } else {
                v
            }
        })
        .collect()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// The index and values of the first difference, for the message.
fn first_difference(a: &[f32], b: &[f32]) -> String {
    match a
        .iter()
        .zip(b)
        .position(|(x, y)| x.to_bits() != y.to_bits())
    {
        Some(i) => format!("first at {i}: {} against {}", a[i], b[i]),
        None => "none".into(),
    }
}

fn options(back: BackProjector) -> EngineOptions {
    EngineOptions {
        back_projector: back,
        ..Default::default()
    }
}

/// The split's windows are the same size, partition the rows and slices
/// among themselves, and on BCC start at even slices.
#[test]
fn splits_partition_rows_and_slices() {
    for (kind, kernel, model, rays, back) in pairs() {
        let s = problem(kind, kernel, model, rays);
        let units = match kind {
            LatticeKind::Cc => s.lattice.dims[2],
            LatticeKind::Bcc => s.lattice.dims[2] / 2,
        };
        for slabs in [1, 2, 3, 5, units] {
            let split = SlabSplit::new(&s, &options(back), slabs).unwrap();
            assert_eq!(split.windows.len(), slabs as usize);
            let (mut row, mut slice) = (0, 0);
            for w in &split.windows {
                assert_eq!(w.rows.len() as u32, split.rows);
                assert_eq!(w.slices.len() as u32, split.slices);
                assert_eq!(w.owned_rows.start, row);
                assert_eq!(w.owned_slices.start, slice);
                assert!(w.rows.start <= w.owned_rows.start && w.owned_rows.end <= w.rows.end);
                assert!(!w.owned_slices.is_empty());
                assert!(
                    w.slices.start <= w.owned_slices.start && w.owned_slices.end <= w.slices.end
                );
                if kind == LatticeKind::Bcc {
                    assert_eq!(w.slices.start % 2, 0, "{w:?}");
                }
                row = w.owned_rows.end;
                slice = w.owned_slices.end;
            }
            assert_eq!((row, slice), (s.geometry.nv, s.lattice.dims[2]));
            // One slice a row (CC, nearest neighbour, one ray, matched):
            // no halo at all.
            let most = split
                .windows
                .iter()
                .map(|w| w.owned_slices.len() as u32)
                .max();
            let exact = kind == LatticeKind::Cc
                && kernel == Kernel::Nearest
                && rays == 1
                && back == BackProjector::Matched;
            if exact {
                assert_eq!(most, Some(split.slices), "{kind:?} {model:?}: a halo");
            }
        }
        let err = SlabSplit::new(&s, &options(back), units + 1)
            .unwrap_err()
            .to_string();
        assert!(err.contains("slabs for a lattice of"), "{err}");
    }
}

/// Forward and back-projection through slabs equal the whole engine's,
/// bit for bit, for every pair.
#[test]
fn slab_projections_are_the_whole_problems_to_the_bit() {
    let device = device();
    for (kind, kernel, model, rays, back) in pairs() {
        let s = problem(kind, kernel, model, rays);
        let l = volume(&s.lattice, 7);
        let mut whole = Engine::with_options(&device, s.clone(), options(back)).unwrap();
        let p = whole.forward(&l).unwrap();
        let c = Rng::new(11).values(p.len(), 0.5, 1.5);
        let b = whole.back(&c).unwrap();
        assert!(p.iter().any(|&v| v > 0.0) && b.iter().any(|&v| v > 0.0));
        for slabs in [3, 5] {
            let what = format!("{kind:?} {kernel:?} {model:?} r={rays} {back:?}, {slabs} slabs");
            let mut split = SlabEngine::new(&device, s.clone(), options(back), slabs).unwrap();
            assert!(
                split.split().slices < s.lattice.dims[2],
                "{what}: not split"
            );
            let ps = split.forward(&l).unwrap();
            assert!(
                bits(&ps) == bits(&p),
                "{what}: forward differs, {}",
                first_difference(&ps, &p)
            );
            let bs = split.back(&c).unwrap();
            assert!(
                bits(&bs) == bits(&b),
                "{what}: back differs, {}",
                first_difference(&bs, &b)
            );
        }
    }
    assert_clean(&device);
}

/// Measured data with rays of 0 (for the zero-ray skip): the projection
/// of a volume with empty space, every fifth ray set to 0.
fn measured(device: &Arc<Device>, s: &Sampling) -> Vec<f32> {
    let mut e = Engine::new(device, s.clone()).unwrap();
    let mut p = e.forward(&volume(&s.lattice, 3)).unwrap();
    for (i, v) in p.iter_mut().enumerate() {
        if i % 5 == 0 {
            *v = 0.0;
        }
        *v *= 40.0;
    }
    p
}

/// Reconstructs with the whole engine and through `slabs` slabs and
/// checks the estimates bit for bit, the counts and the log-likelihood.
fn reconstructions_agree(
    device: &Arc<Device>,
    s: &Sampling,
    options: EngineOptions,
    slabs: u32,
    terms: &Terms,
    what: &str,
) {
    reconstructions_agree_across(std::slice::from_ref(device), s, options, slabs, terms, what);
}

/// The measured data of `s`, the settings of three iterations and the
/// whole engine with `terms` set, the reference of the slabs' runs.
fn whole_problem(
    device: &Arc<Device>,
    s: &Sampling,
    options: EngineOptions,
    terms: &Terms,
) -> (Vec<f32>, MlemSettings, Engine) {
    let settings = MlemSettings {
        iterations: 3,
        ..Default::default()
    };
    let mut whole = Engine::with_options(device, s.clone(), options).unwrap();
    terms.set_on(&mut whole);
    (measured(device, s), settings, whole)
}

/// As [`reconstructions_agree`], the slabs spread over `devices` (the
/// whole engine on the first).
fn reconstructions_agree_across(
    devices: &[Arc<Device>],
    s: &Sampling,
    options: EngineOptions,
    slabs: u32,
    terms: &Terms,
    what: &str,
) {
    let (data, settings, mut whole) = whole_problem(&devices[0], s, options, terms);
    let mut split = SlabEngine::across(devices, s.clone(), options, slabs).unwrap();
    assert_eq!(split.devices(), devices.len(), "{what}");
    terms.set_on_slabs(&mut split, &|v, _| v.to_vec());
    if options.figures_of_merit {
        let truth = volume(&s.lattice, 3);
        let region: Vec<f32> = (0..truth.len()).map(|j| f32::from(j % 3 == 0)).collect();
        whole.set_truth(&truth, Some(&region)).unwrap();
        split.set_truth(&truth, Some(&region)).unwrap();
    }
    let start_whole = whole.count_matched_start(&data).unwrap();
    let start_split = split.count_matched_start(&data).unwrap();
    assert_eq!(
        start_whole.to_bits(),
        start_split.to_bits(),
        "{what}: the matched start"
    );
    let settings = MlemSettings {
        initial: start_whole,
        ..settings
    };
    let a = whole.reconstruct(&data, &settings, |_, _| {}).unwrap();
    let b = split.reconstruct(&data, &settings, |_, _| {}).unwrap();
    assert!(
        bits(&a.volume) == bits(&b.volume),
        "{what}: the estimates differ, {}",
        first_difference(&b.volume, &a.volume)
    );
    assert!(
        a.volume.iter().any(|&v| v > 0.0),
        "{what}: nothing reconstructed"
    );
    assert_eq!(a.records.len(), b.records.len(), "{what}");
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-5 * x.abs().max(1.0);
    assert!(
        close(a.initial_log_likelihood, b.initial_log_likelihood) || a.records[0].subsets > 1,
        "{what}: start log-likelihood {} against {}",
        b.initial_log_likelihood,
        a.initial_log_likelihood
    );
    for (ra, rb) in a.records.iter().zip(&b.records) {
        assert_eq!(ra.counts, rb.counts, "{what}: iteration {}", ra.iteration);
        assert_eq!(
            ra.zero_points, rb.zero_points,
            "{what}: iteration {}",
            ra.iteration
        );
        assert_eq!(
            ra.skipped_rays, rb.skipped_rays,
            "{what}: iteration {}",
            ra.iteration
        );
    }
    let (la, lb) = (
        a.records.last().unwrap().log_likelihood,
        b.records.last().unwrap().log_likelihood,
    );
    assert!(
        la.is_finite() && close(la, lb),
        "{what}: final log-likelihood {lb} against {la}"
    );
    if a.records[0].subsets == 1 {
        for (ra, rb) in a.records.iter().zip(&b.records) {
            assert!(
                close(ra.log_likelihood, rb.log_likelihood),
                "{what}: iteration {} log-likelihood {} against {}",
                ra.iteration,
                rb.log_likelihood,
                ra.log_likelihood
            );
        }
    }
}

/// Ray factors, a background and attenuation drawn from `seed`, and
/// OSEM options of 3 subsets that model them all.
fn every_term(s: &Sampling, seed: u64) -> (Terms, EngineOptions) {
    let n_data = s.geometry.pixels_per_view() * s.geometry.angles.len();
    let mut rng = Rng::new(seed);
    let terms = Terms {
        factors: Some(rng.values(n_data, 0.6, 1.4)),
        background: Some(rng.values(n_data, 0.0, 2.0)),
        attenuation: Some(rng.values(s.lattice.len(), 0.0, 0.8)),
    };
    let options = EngineOptions {
        subsets: 3,
        ray_factors: true,
        background: true,
        attenuation: true,
        ..Default::default()
    };
    (terms, options)
}

#[derive(Default)]
struct Terms {
    factors: Option<Vec<f32>>,
    background: Option<Vec<f32>>,
    attenuation: Option<Vec<f32>>,
}

impl Terms {
    fn set_on(&self, e: &mut Engine) {
        if let Some(n) = &self.factors {
            e.set_ray_factors(n).unwrap();
        }
        if let Some(b) = &self.background {
            e.set_background(b).unwrap();
        }
        if let Some(mu) = &self.attenuation {
            e.set_attenuation(mu).unwrap();
        }
    }

    /// On slabs, each term through `cut` (rows: true for the detector's
    /// terms, false for the lattice's).
    fn set_on_slabs(&self, e: &mut SlabEngine, cut: &dyn Fn(&[f32], bool) -> Vec<f32>) {
        if let Some(n) = &self.factors {
            e.set_ray_factors(&cut(n, true)).unwrap();
        }
        if let Some(b) = &self.background {
            e.set_background(&cut(b, true)).unwrap();
        }
        if let Some(mu) = &self.attenuation {
            e.set_attenuation(&cut(mu, false)).unwrap();
        }
    }
}

/// MLEM through slabs is the whole problem's MLEM, for every pair.
#[test]
fn slab_mlem_is_the_whole_problems_to_the_bit() {
    let device = device();
    for (kind, kernel, model, rays, back) in pairs() {
        let s = problem(kind, kernel, model, rays);
        let what = format!("{kind:?} {kernel:?} {model:?} r={rays} {back:?} MLEM");
        let o = EngineOptions {
            figures_of_merit: true,
            ..options(back)
        };
        reconstructions_agree(&device, &s, o, 3, &Terms::default(), &what);
    }
    assert_clean(&device);
}

/// OSEM, and every skip off, through slabs.
#[test]
fn slab_osem_and_the_skips_off_are_the_whole_problems_to_the_bit() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        for model in [Model::Chord, Model::Sampled] {
            let s = problem(kind, Kernel::Nearest, model, 1);
            for (subsets, stored) in [(3, true), (3, false)] {
                let o = EngineOptions {
                    subsets,
                    store_subset_sensitivities: stored,
                    ..Default::default()
                };
                let what = format!("{kind:?} {model:?} OSEM S={subsets} stored={stored}");
                reconstructions_agree(&device, &s, o, 4, &Terms::default(), &what);
            }
            let o = EngineOptions {
                skip_zero_points: false,
                clip_rays_to_occupancy: false,
                skip_zero_rays: false,
                pair_opposite_angles: false,
                column_gather: false,
                column_forward: false,
                ..Default::default()
            };
            let what = format!("{kind:?} {model:?} MLEM, skips and column forms off");
            reconstructions_agree(&device, &s, o, 3, &Terms::default(), &what);
        }
    }
    assert_clean(&device);
}

/// Ray factors with gaps, a background and attenuation through slabs.
#[test]
fn slab_physics_terms_are_the_whole_problems_to_the_bit() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let s = problem(kind, Kernel::Nearest, Model::Chord, 1);
        let n_data = s.geometry.pixels_per_view() * s.geometry.angles.len();
        let mut rng = Rng::new(5);
        let factors: Vec<f32> = rng
            .values(n_data, 0.6, 1.4)
            .iter()
            .enumerate()
            .map(|(i, &v)| if i % 11 == 0 { 0.0 } else { v })
            .collect();
        let background = rng.values(n_data, 0.0, 2.0);
        let attenuation = rng.values(s.lattice.len(), 0.0, 0.8);
        let terms = Terms {
            factors: Some(factors),
            background: Some(background),
            attenuation: Some(attenuation),
        };
        for subsets in [1, 3] {
            let o = EngineOptions {
                subsets,
                ray_factors: true,
                background: true,
                attenuation: true,
                ..Default::default()
            };
            let what = format!("{kind:?} factors, background, attenuation, S={subsets}");
            reconstructions_agree(&device, &s, o, 3, &terms, &what);
        }
    }
    assert_clean(&device);
}

/// Slabs spread over several devices, working at once, give the one
/// device's results to the bit: two devices of their own (each with its
/// instance and queue) and three engines of which two share one device
/// (and its queue), with groups of equal and unequal length, for the
/// projections, MLEM, OSEM and the physics terms.
#[test]
fn slabs_over_several_devices_are_the_whole_problems_to_the_bit() {
    let one = device();
    let other = device();
    let two = [one.clone(), other.clone()];
    let three = [one.clone(), other.clone(), one.clone()];
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        let s = problem(kind, Kernel::Nearest, Model::Sampled, 2);
        let l = volume(&s.lattice, 7);
        let mut whole = Engine::new(&one, s.clone()).unwrap();
        let p = whole.forward(&l).unwrap();
        let c = Rng::new(11).values(p.len(), 0.5, 1.5);
        let b = whole.back(&c).unwrap();
        for (devices, slabs) in [(&two[..], 2), (&two[..], 3), (&three[..], 5)] {
            let what = format!("{kind:?}, {slabs} slabs over {} engines", devices.len());
            let mut split =
                SlabEngine::across(devices, s.clone(), EngineOptions::default(), slabs).unwrap();
            let ps = split.forward(&l).unwrap();
            assert!(
                bits(&ps) == bits(&p),
                "{what}: forward, {}",
                first_difference(&ps, &p)
            );
            let bs = split.back(&c).unwrap();
            assert!(
                bits(&bs) == bits(&b),
                "{what}: back, {}",
                first_difference(&bs, &b)
            );
            let o = EngineOptions {
                figures_of_merit: true,
                ..Default::default()
            };
            reconstructions_agree_across(devices, &s, o, slabs, &Terms::default(), &what);
        }
        let (terms, o) = every_term(&s, 9);
        let what = format!("{kind:?} OSEM with every term, 4 slabs over 2 devices");
        reconstructions_agree_across(&two, &s, o, 4, &terms, &what);
    }
    let err = SlabEngine::across(
        &three,
        problem(LatticeKind::Cc, Kernel::Nearest, Model::Chord, 1),
        EngineOptions::default(),
        2,
    )
    .err()
    .expect("fewer slabs than devices")
    .to_string();
    assert!(err.contains("2 slabs for 3 devices"), "{err}");
    assert_clean(&one);
    assert_clean(&other);
}

/// The rows `rows` of projections `[M][nv][nu]`.
fn cut_rows(values: &[f32], nu: u32, nv: u32, rows: &std::ops::Range<u32>) -> Vec<f32> {
    let (nu, nv) = (nu as usize, nv as usize);
    values
        .chunks_exact(nu * nv)
        .flat_map(|view| &view[rows.start as usize * nu..rows.end as usize * nu])
        .copied()
        .collect()
}

/// Reconstructs `s` as `parts` parts of `slabs` slabs, each part on a
/// thread of its own meeting the others through a folder, and checks the
/// joined parts' own slices against the whole engine (bits), the parts'
/// records against each other's and the single process's (bits: the
/// global sums are exact) and the counts against the whole engine's.
fn parts_agree(
    devices: &[Arc<Device>],
    s: &Sampling,
    options: EngineOptions,
    slabs: u32,
    parts: u32,
    terms: &Terms,
    what: &str,
) {
    let device = &devices[0];
    let (data, settings, mut whole) = whole_problem(device, s, options, terms);
    let start = whole.count_matched_start(&data).unwrap();
    let settings = MlemSettings {
        initial: start,
        ..settings
    };
    let expected = whole.reconstruct(&data, &settings, |_, _| {}).unwrap();
    let mut one = SlabEngine::new(device, s.clone(), options, slabs).unwrap();
    terms.set_on_slabs(&mut one, &|v, _| v.to_vec());
    let single = one.reconstruct(&data, &settings, |_, _| {}).unwrap();
    let dir = scratch(&format!("parts-{}", what.replace([' ', ','], "-")));
    let plane = (s.lattice.dims[0] * s.lattice.dims[1]) as usize;
    let (nu, nv) = (s.geometry.nu, s.geometry.nv);
    let results: Vec<_> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..parts)
            .map(|p| {
                let (dir, data) = (&dir, &data);
                scope.spawn(move || {
                    let exchange = vkem::engine::DirectoryExchange::new(
                        dir,
                        p,
                        parts,
                        std::time::Duration::from_secs(120),
                    )
                    .unwrap();
                    let mut e =
                        SlabEngine::part(devices, s.clone(), options, slabs, Box::new(exchange))
                            .unwrap();
                    let held = e.held().clone();
                    let cut = |v: &[f32], rows: bool| {
                        if rows {
                            cut_rows(v, nu, nv, &held.rows)
                        } else {
                            v[held.slices.start as usize * plane..held.slices.end as usize * plane]
                                .to_vec()
                        }
                    };
                    terms.set_on_slabs(&mut e, &cut);
                    let mine = cut(data, true);
                    let start = e.count_matched_start(&mine).unwrap();
                    let settings = MlemSettings {
                        initial: start,
                        ..settings
                    };
                    let r = e.reconstruct(&mine, &settings, |_, _| {}).unwrap();
                    let own = e.owned_slices();
                    let at = held.slices.start;
                    let volume = r.volume
                        [(own.start - at) as usize * plane..(own.end - at) as usize * plane]
                        .to_vec();
                    (start, own, volume, r)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut joined = Vec::new();
    for (p, (start, own, volume, r)) in results.iter().enumerate() {
        let what = format!("{what}, part {p}");
        assert_eq!(start.to_bits(), settings.initial.to_bits(), "{what}: start");
        assert_eq!(
            own.start as usize * plane,
            joined.len(),
            "{what}: own slices"
        );
        joined.extend_from_slice(volume);
        assert_eq!(r.records.len(), single.records.len(), "{what}");
        for (a, b) in r.records.iter().zip(&single.records) {
            assert_eq!(a.counts, b.counts, "{what}: iteration {}", a.iteration);
            assert_eq!(a.zero_points, b.zero_points, "{what}");
            assert_eq!(a.skipped_rays, b.skipped_rays, "{what}");
            assert_eq!(
                a.log_likelihood.to_bits(),
                b.log_likelihood.to_bits(),
                "{what}: iteration {} log-likelihood {} against one process's {}",
                a.iteration,
                a.log_likelihood,
                b.log_likelihood
            );
        }
        for (a, b) in r.records.iter().zip(&expected.records) {
            assert_eq!(a.counts, b.counts, "{what}: iteration {}", a.iteration);
        }
        let (la, lb) = (
            r.records.last().unwrap().log_likelihood,
            expected.records.last().unwrap().log_likelihood,
        );
        assert!(
            (la - lb).abs() <= 1e-5 * lb.abs().max(1.0),
            "{what}: {la} against {lb}"
        );
    }
    assert!(
        bits(&joined) == bits(&expected.volume),
        "{what}: the joined parts differ, {}",
        first_difference(&joined, &expected.volume)
    );
    assert!(
        bits(&single.volume) == bits(&expected.volume),
        "{what}: one process"
    );
}

/// A problem spread over processes (here threads, each a part with an
/// engine of its own, meeting through a folder as machines on a shared
/// file system do) gives the whole problem's estimate to the bit, and
/// every part the same global figures as one process.
#[test]
fn parts_meeting_through_a_folder_are_the_whole_problems_to_the_bit() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        for (model, rays) in [(Model::Chord, 1), (Model::Sampled, 2)] {
            let s = problem(kind, Kernel::Nearest, model, rays);
            // A part may spread its slabs over engines of its own too.
            let two = [device.clone(), device.clone()];
            for (slabs, parts, engines) in [(3, 3, 1), (4, 2, 1), (4, 2, 2)] {
                let what = format!(
                    "{kind:?} {model:?} r={rays}, {slabs} slabs in {parts} parts of {engines} \
                     engines"
                );
                parts_agree(
                    &two[..engines],
                    &s,
                    EngineOptions::default(),
                    slabs,
                    parts,
                    &Terms::default(),
                    &what,
                );
            }
        }
        let s = problem(kind, Kernel::Nearest, Model::Chord, 1);
        let (terms, o) = every_term(&s, 13);
        let what = format!("{kind:?} OSEM with every term, 3 slabs in 3 parts");
        parts_agree(std::slice::from_ref(&device), &s, o, 3, 3, &terms, &what);
    }
    assert_clean(&device);
}

/// What a slab cannot hold is refused, naming it.
#[test]
fn what_slabs_cannot_hold_is_refused() {
    let device = device();
    let s = problem(LatticeKind::Cc, Kernel::CubicPrefiltered, Model::Sampled, 1);
    let err = SlabEngine::new(&device, s, EngineOptions::default(), 2)
        .err()
        .expect("a prefiltered kernel cannot be split")
        .to_string();
    assert!(err.contains("prefiltered kernel"), "{err}");
    let s = problem(LatticeKind::Cc, Kernel::Nearest, Model::Chord, 1);
    let o = EngineOptions {
        psf: Some(vkem::model::psf::Psf::new(0.3).unwrap()),
        ..Default::default()
    };
    let err = SlabEngine::new(&device, s, o, 2)
        .err()
        .expect("the PSF cannot be split yet")
        .to_string();
    assert!(err.contains("PSF"), "{err}");
    assert_clean(&device);
}

/// `vkem reconstruct` with a budget the whole problem does not fit splits
/// it (the default `--slabs auto`) and writes the whole problem's volume to
/// the bit, as `--slabs 3` does; the plan says how, the sidecar records
/// it, and a count that cannot be is refused, naming the flag.
#[test]
fn the_command_splits_what_does_not_fit_and_writes_the_same_volume() {
    let dir = scratch("slabs-cli");
    let proj = simulated_scan(
        &dir,
        &["--angles", "10", "--detector", "20,22", "--counts", "30"],
    );
    let run = |name: &str, words: &[&str]| {
        let out = vkem_command()
            .arg("reconstruct")
            .arg(&proj)
            .arg("-o")
            .arg(dir.join(name))
            .args(["--iterations", "3", "--subsets", "2", "--validate"])
            .args(words)
            .output()
            .unwrap();
        (out, dir.join(name).with_extension("raw"))
    };
    let (whole, whole_raw) = run("whole", &["--slabs", "1"]);
    check_run("--slabs 1", &whole);
    let sidecar = |name: &str| -> serde_json::Value {
        let text = std::fs::read_to_string(dir.join(name).with_extension("json")).unwrap();
        serde_json::from_str(&text).unwrap()
    };
    let whole_json = sidecar("whole");
    assert!(
        whole_json["vkem"]["slabs"].is_null(),
        "{}",
        whole_json["vkem"]["slabs"]
    );
    let planned = whole_json["vkem"]["device_memory"]["planned_bytes"]
        .as_u64()
        .unwrap();
    // Half of it: below even the whole problem without its stored subset
    // sensitivities (which the plan drops first).
    let budget = (planned / 2).to_string();
    let (plan, _) = run("plan", &["--plan", "--max-device-memory", &budget]);
    check_run("--plan with a small budget", &plan);
    let text = String::from_utf8_lossy(&plan.stdout);
    assert!(text.contains("slabs streamed through the device"), "{text}");
    let expected = std::fs::read(&whole_raw).unwrap();
    for (name, words) in [
        ("auto", vec!["--max-device-memory", budget.as_str()]),
        ("three", vec!["--slabs", "3"]),
    ] {
        let (out, raw) = run(name, &words);
        check_run(name, &out);
        assert!(
            std::fs::read(&raw).unwrap() == expected,
            "{name}: another volume"
        );
        let slabs = &sidecar(name)["vkem"]["slabs"];
        assert!(slabs["slabs"].as_u64().unwrap() >= 2, "{name}: {slabs}");
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(said.contains("slabs streamed through the device"), "{said}");
    }
    // Over two devices (the test device named twice: two engines on it,
    // each with its instance and queue), the same bits as on it whole.
    let name = std::env::var("VKEM_TEST_DEVICE").unwrap_or_else(|_| "llvmpipe".into());
    let twice = format!("{name},{name}");
    let (on_it, on_it_raw) = run("on-it", &["--slabs", "1", "--device", &name]);
    check_run("--slabs 1 on the test device", &on_it);
    let expected = std::fs::read(&on_it_raw).unwrap();
    let (plan, _) = run("plan-two", &["--plan", "--devices", &twice]);
    check_run("--plan --devices", &plan);
    let text = String::from_utf8_lossy(&plan.stdout);
    assert!(
        text.contains("as 2 slabs streamed through 2 devices"),
        "{text}"
    );
    for (label, words) in [
        ("two", vec!["--devices", twice.as_str()]),
        (
            "two-five",
            vec!["--devices", twice.as_str(), "--slabs", "5"],
        ),
    ] {
        let (out, raw) = run(label, &words);
        check_run(label, &out);
        assert!(
            std::fs::read(&raw).unwrap() == expected,
            "{label}: another volume"
        );
        let slabs = &sidecar(label)["vkem"]["slabs"];
        assert_eq!(slabs["devices"], 2, "{label}: {slabs}");
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(
            said.contains("streamed through 2 devices at once"),
            "{said}"
        );
    }
    for (words, says) in [
        (
            vec!["--devices", twice.as_str(), "--slabs", "1"],
            "--slabs 1: 2 devices need at least 2 slabs (a slab a device)",
        ),
        (
            vec!["--devices", twice.as_str(), "--psf", "0.2"],
            "--devices: the problem cannot be spread over 2 devices",
        ),
        (vec!["--devices", "0,9"], "--devices \"0,9\""),
        (
            vec!["--slabs", "0"],
            "--slabs \"0\": expected auto or a count from 1",
        ),
        (vec!["--slabs", "many"], "--slabs \"many\""),
        (
            vec!["--slabs", "99"],
            "--slabs 99: 99 slabs for a lattice of",
        ),
        (
            vec!["--slabs", "2", "--psf", "0.2"],
            "cannot be split into slabs with the PSF",
        ),
    ] {
        let (out, raw) = run("bad", &words);
        assert_eq!(out.status.code(), Some(2), "{words:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(says), "{words:?}: {stderr}");
        assert!(!raw.exists());
    }
}

/// `vkem reconstruct --slab I/N` in N processes at once, then `vkem stitch`,
/// writes the one-process volume to the bit and the same log figures; the
/// parts' refusals name what is wrong, and a part whose peers never come
/// stops at its timeout saying so.
#[test]
fn parts_in_processes_stitch_into_the_one_process_volume() {
    let dir = scratch("parts-cli");
    let proj = simulated_scan(
        &dir,
        &["--angles", "10", "--detector", "20,22", "--counts", "30"],
    );
    let command = |output: &str, words: &[&str]| {
        let mut c = vkem_command();
        c.arg("reconstruct")
            .arg(&proj)
            .arg("-o")
            .arg(dir.join(output))
            .args(["--iterations", "3", "--subsets", "2", "--lattice", "bcc"])
            .args(["--validate", "--model", "sampled", "--rays-per-pixel", "2"])
            .args(words);
        c
    };
    let whole = command("whole", &[]).output().unwrap();
    check_run("one process", &whole);
    for parts in [2u32, 3] {
        let name = format!("rec{parts}");
        let children: Vec<_> = (0..parts)
            .map(|i| {
                command(&name, &["--slab", &format!("{i}/{parts}")])
                    .stdout(std::process::Stdio::piped())
                    .stderr(std::process::Stdio::piped())
                    .spawn()
                    .unwrap()
            })
            .collect();
        for (i, child) in children.into_iter().enumerate() {
            let out = child.wait_with_output().unwrap();
            check_run(&format!("part {i} of {parts}"), &out);
            let said = String::from_utf8_lossy(&out.stdout);
            assert!(
                said.contains(&format!("part {i} of {parts} (--slab)")),
                "{said}"
            );
        }
        let stitched = vkem_command()
            .arg("stitch")
            .arg(dir.join(&name))
            .output()
            .unwrap();
        check_run("stitch", &stitched);
        assert!(
            std::fs::read(dir.join(format!("{name}.raw"))).unwrap()
                == std::fs::read(dir.join("whole.raw")).unwrap(),
            "{parts} parts: another volume"
        );
        assert!(!dir.join(format!("{name}.exchange")).exists());
        let figures = |log: &str| -> Vec<String> {
            std::fs::read_to_string(dir.join(log))
                .unwrap()
                .lines()
                .map(|l| {
                    l.split(',')
                        .take(3)
                        .chain(l.split(',').skip(4).take(12))
                        .collect()
                })
                .collect()
        };
        assert_eq!(
            figures(&format!("{name}.log.csv")).len(),
            figures("whole.log.csv").len()
        );
        let json: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(format!("{name}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(json["vkem"]["slabs"]["parts"], parts, "{json}");
        assert!(json["vkem"].get("part").is_none());
        // Stitching again would replace the volume: refused.
        let again = vkem_command()
            .arg("stitch")
            .arg(dir.join(&name))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&again.stderr);
        assert!(
            !again.status.success() && stderr.contains("--overwrite"),
            "{stderr}"
        );
    }
    // A missing part is named.
    std::fs::remove_file(dir.join("rec3.part-1-of-3.json")).unwrap();
    let out = vkem_command()
        .args(["stitch", "--overwrite"])
        .arg(dir.join("rec3"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("part 1 of 3 is missing"), "{stderr}");
    // Parts started with other settings stop at their first meeting,
    // saying so, and write nothing.
    let children: Vec<_> = [("1", "0/2"), ("2", "1/2")]
        .iter()
        .map(|(initial, slab)| {
            command("mixed", &["--slab", slab, "--initial", initial])
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for child in children {
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{stderr}");
        assert!(
            stderr.contains("runs another problem, other options or other settings"),
            "{stderr}"
        );
    }
    assert!(!dir.join("mixed.part-0-of-2.raw").exists());
    // A part alone waits for its peers, then says who did not come.
    let out = command("alone", &["--slab", "0/2", "--exchange-timeout", "1"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("part 1 of 2 sent nothing"), "{stderr}");
    assert!(!dir.join("alone.part-0-of-2.raw").exists());
    // Its folder holds that run's files: a new run is refused until it goes.
    let out = command("alone", &["--slab", "0/2"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("holds an earlier run's files"), "{stderr}");
    for (words, says) in [
        (vec!["--slab", "2/2"], "--slab 2/2: needs 0 <= I < N"),
        (
            vec!["--slab", "0/2", "--slabs", "1"],
            "need at least 2 slabs",
        ),
        (vec!["--slab", "0/2", "--truth", "x"], "--truth with --slab"),
        (
            vec!["--slab", "0/2", "--export", "nii"],
            "a part writes vkem's raw pair",
        ),
    ] {
        let out = command("bad", &words).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{words:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(says), "{words:?}: {stderr}");
    }
}
