//! Problems past one device's memory or limits, split into z-slabs and
//! streamed through one engine (docs/how-it-works.md, "Slabs").
//!
//! With the rotation axis along z every ray lies in a plane z = v, so a
//! detector row meets only the storage slices near its height, and a
//! lattice point only the rows near its own. A slab owns a run of storage
//! slices; its window holds those slices and the detector rows whose rays
//! can meet them, grown by the slices those rows can meet (the halo). One
//! sub-iteration of a slab uploads the window's estimate, data and
//! sensitivity, projects, corrects, gathers and updates, and keeps only
//! the owned slices of the result: every owned point gathers from every
//! row that can see it, and every such row was projected from every slice
//! it can meet, so the result is the whole problem's to the bit (the
//! shaders compute every position from global indices, SamplingConstants'
//! offsets). What the window's halo slices come to is discarded; the host
//! holds the estimate between sub-iterations (the Jacobi form of MLEM and
//! OSEM, which update every point from the same estimate).
//!
//! The log-likelihood, the projection total and the safety counts are the
//! one place slabs meet: each slab counts its own rows (a partition of the
//! detector's) and its own slices, and the host adds the slabs' shares.
//! The counts are the whole problem's exactly; the log-likelihood is
//! summed in another order (equal to rounding).
//!
//! Not split: the PSF and the collimator response (their halos are not
//! built yet), and the prefiltered kernels, whose interpolation prefilter
//! solves along every z line of the whole lattice (no finite halo holds
//! it exactly).

use super::driver::{check_attenuation, check_background, check_ray_factors};
use super::driver::{check_initial, check_start, check_start_scale, interrupted};
use super::driver::{count_matched_of, count_matched_shares};
use super::driver::{LikelihoodSchedule, ReconstructionWall, SlotStatistics};
use super::driver::{MlemResult, MlemSettings};
use super::exchange::SlabExchange;
use super::recording::{osem_ops, Recorded};
use super::{Engine, EngineOptions, MemoryPlan, Resource, Sensitivities};
use crate::mlem::{data_scale_of, data_sum, CorrectionPolicy, ExactSum, Figures};
use crate::mlem::{IterationRecord, SafetyCounts};
use crate::model::geometry::{Sampling, SamplingConstants};
use crate::model::lattice::{Lattice, LatticeKind};
use crate::vk::Device;
use anyhow::{anyhow, bail, ensure, Context, Result};
use std::ops::Range;
use std::sync::{Arc, Mutex, RwLock};
use std::time::Instant;

/// One slab's place in the whole problem (global indices).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SlabWindow {
    /// The detector rows the engine holds while it works on this slab.
    pub rows: Range<u32>,
    /// The storage slices it holds.
    pub slices: Range<u32>,
    /// The rows whose log-likelihood terms and counts are this slab's
    /// (the slabs' own rows partition the detector's).
    pub owned_rows: Range<u32>,
    /// The slices whose values this slab computes (the slabs' own slices
    /// partition the lattice's).
    pub owned_slices: Range<u32>,
}

/// A problem's split into slabs: every window has the same number of rows
/// and slices, so that one engine serves them all.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SlabSplit {
    pub windows: Vec<SlabWindow>,
    /// Rows per window.
    pub rows: u32,
    /// Storage slices per window.
    pub slices: u32,
}

/// The window engine's options: the figures of merit are the host's.
fn window_options(options: &EngineOptions) -> EngineOptions {
    EngineOptions {
        figures_of_merit: false,
        ..*options
    }
}

/// The split of a problem into `slabs` slabs and the problem its first
/// window holds (the one a window engine is built for), or why it cannot
/// be split.
fn first_window(
    sampling: &Sampling,
    options: &EngineOptions,
    slabs: u32,
) -> Result<(SlabSplit, Sampling)> {
    if let Some(what) = unsplittable(sampling, options) {
        bail!("the problem cannot be split into slabs with {what}");
    }
    let split = SlabSplit::new(sampling, options, slabs)?;
    let first = split.window_sampling(sampling, &split.windows[0]);
    Ok((split, first))
}

/// Refuses fewer slabs than devices (a device without a slab) and no
/// device.
fn check_devices(devices: usize, slabs: u32) -> Result<()> {
    ensure!(devices > 0, "no device for the slabs (internal)");
    ensure!(
        slabs as usize >= devices,
        "{slabs} slabs for {devices} devices: give at least one slab a device"
    );
    Ok(())
}

/// Why a problem cannot be split (None: it can), for the error.
pub fn unsplittable(sampling: &Sampling, options: &EngineOptions) -> Option<&'static str> {
    if options.psf.is_some() {
        Some("the PSF (its halo is not built yet)")
    } else if options.collimator.is_some() {
        Some("the collimator response (its halo is not built yet)")
    } else if options.prior.is_some() {
        Some("a prior (its neighbourhoods cross the slabs' edges; no halo is built)")
    } else if options.bsrem.is_some() {
        Some("BSREM (the slabs' updates are the multiplicative one)")
    } else if sampling.views.is_some() {
        Some("a per-view geometry (its rays may cross the slabs' rows and slices)")
    } else if sampling.kernel.prefiltered() {
        Some(
            "a prefiltered kernel (its interpolation prefilter solves along every z line of \
             the whole lattice, which no finite halo holds exactly)",
        )
    } else {
        None
    }
}

impl SlabSplit {
    /// `slabs` slabs of (nearly) equal owned slices (even counts on BCC,
    /// whose slab offsets must keep the sub-lattices' parity), each with
    /// the rows that can see its slices and the slices those rows can meet.
    ///
    /// On CC with nearest neighbour, one ray per pixel and the matched
    /// back-projector every row meets exactly one slice, the one its
    /// height rounds to (`cc_slice`, the same f32 operations as the
    /// shaders'): a slab then takes exactly the rows that round into its
    /// slices, and needs no halo.
    pub fn new(sampling: &Sampling, options: &EngineOptions, slabs: u32) -> Result<SlabSplit> {
        let c = &sampling.constants;
        let (nv, nz) = (c.nv, c.nz);
        let bcc = sampling.lattice.kind == LatticeKind::Bcc;
        // Slices are split in units of one (CC) or two (BCC) slices.
        let unit = if bcc { 2 } else { 1 };
        let units = nz.div_ceil(unit);
        ensure!(
            (1..=units).contains(&slabs),
            "{slabs} slabs for a lattice of {nz} storage slices: give 1 to {units}{}",
            if bcc {
                " (BCC slabs own pairs of slices)"
            } else {
                ""
            }
        );
        let a = f64::from(c.spacing);
        let pitch = if bcc { 0.5 * a } else { a };
        let (dv, v0, z0) = (f64::from(c.dv), f64::from(c.v0), f64::from(c.origin_z));
        // How far from a slice's height a row's rays can reach it (and a
        // row's slices from its height): the basis function's half-extent
        // along z (the cell's, or the kernel's), the margin and sub-rays'
        // half pixel, as the shaders' row_range; the bounds below take a
        // row and a slice more against rounding (a wider halo costs time,
        // never a bit).
        let sub_rays = if c.rays > 1 { 0.5 * dv } else { 0.0 };
        let reach = f64::from(c.cell_half_v) + f64::from(c.margin) + sub_rays;
        let z = |k: u32| z0 + f64::from(k) * pitch;
        let v = |b: u32| v0 + f64::from(b) * dv;
        let clamp = |x: f64, n: u32| x.clamp(0.0, f64::from(n)) as u32;
        let bounds: Vec<u32> = (0..=slabs)
            .map(|j| ((u64::from(j) * u64::from(units) / u64::from(slabs)) as u32 * unit).min(nz))
            .collect();
        let one_slice_a_row = !bcc
            && sampling.kernel == crate::model::kernel::Kernel::Nearest
            && c.rays == 1
            && options.back_projector == crate::model::kernel::BackProjector::Matched;
        // The slice row b's height rounds to (unclamped), as cc_slice.
        let row_slice = |b: u32| {
            let (_, v) = sampling.pixel_uv(0, b);
            ((v - c.origin_z) * c.inv_spacing + 0.5).floor() as i64
        };
        let mut needs = Vec::with_capacity(slabs as usize);
        for j in 0..slabs as usize {
            let owned = bounds[j]..bounds[j + 1];
            let first = j == 0;
            let last = j + 1 == slabs as usize;
            if one_slice_a_row {
                // Heights rise with the row: the rows that round into the
                // owned slices are a run (with those below and above the
                // lattice for the first and last slabs).
                let lo = if first {
                    0
                } else {
                    (0..nv)
                        .find(|&b| row_slice(b) >= i64::from(owned.start))
                        .unwrap_or(nv)
                };
                let hi = if last {
                    nv
                } else {
                    (0..nv)
                        .find(|&b| row_slice(b) >= i64::from(owned.end))
                        .unwrap_or(nv)
                };
                needs.push((owned.clone(), lo..hi.max(lo), owned));
                continue;
            }
            // The rows that can see the owned slices; the first and last
            // slabs also take the rows below and above the lattice.
            let lo = if first {
                0
            } else {
                clamp(((z(owned.start) - reach - v0) / dv).ceil() - 1.0, nv)
            };
            let hi = if last {
                nv
            } else {
                clamp(((z(owned.end - 1) + reach - v0) / dv).floor() + 2.0, nv)
            };
            let rows = lo..hi.max(lo);
            // The slices those rows can meet, and the owned ones.
            let slices = if rows.is_empty() {
                owned.clone()
            } else {
                let lo = clamp(((v(rows.start) - reach - z0) / pitch).floor() - 1.0, nz);
                let hi = clamp(((v(rows.end - 1) + reach - z0) / pitch).ceil() + 2.0, nz);
                lo.min(owned.start)..hi.max(owned.end)
            };
            needs.push((owned, rows, slices));
        }
        let rows = needs
            .iter()
            .map(|n| n.1.len() as u32)
            .max()
            .unwrap_or(0)
            .max(1);
        // On BCC one slice more, of nz's parity, so that every window can
        // start at an even slice and still hold what it needs.
        let most = needs.iter().map(|n| n.2.len() as u32).max().unwrap_or(1);
        let slices = if bcc {
            (most + 1 + ((most + 1) ^ nz) % 2).min(nz)
        } else {
            most
        };
        let mut windows = Vec::with_capacity(needs.len());
        let mut row_end = 0;
        for (j, (owned, need_rows, need_slices)) in needs.iter().enumerate() {
            let row_start = need_rows.start.min(nv - rows);
            let mut slice_start = need_slices.start.min(nz - slices);
            if bcc {
                slice_start &= !1;
            }
            // The slab's own rows: from where the last slab's ended to
            // where the next slab's rows begin, all among the rows it
            // projects from every slice they meet.
            let own_start = row_end;
            let own_end = match needs.get(j + 1) {
                Some(next) => next.1.start.max(own_start),
                None => nv,
            };
            ensure!(
                own_start == own_end || (need_rows.start <= own_start && own_end <= need_rows.end),
                "slab {j}: its own rows {own_start}..{own_end} are not among the rows it \
                 projects, {need_rows:?} (internal)"
            );
            row_end = own_end;
            windows.push(SlabWindow {
                rows: row_start..row_start + rows,
                slices: slice_start..slice_start + slices,
                owned_rows: own_start..own_end,
                owned_slices: owned.clone(),
            });
        }
        let split = SlabSplit {
            windows,
            rows,
            slices,
        };
        split.check(nv, nz, bcc)?;
        Ok(split)
    }

    /// Its shape over `devices` devices, for the memory plan.
    pub fn summary(&self, devices: u32) -> super::plan::SplitSummary {
        let w = &self.windows;
        super::plan::SplitSummary {
            slabs: w.len() as u32,
            devices,
            window_slices: self.slices,
            window_rows: self.rows,
            owned_slices: w
                .iter()
                .map(|w| w.owned_slices.len() as u32)
                .max()
                .unwrap_or(0),
            slices: w.last().map_or(0, |w| w.owned_slices.end),
        }
    }

    /// The split's invariants: windows inside the problem and holding
    /// what they own, owned rows and slices partitions, BCC offsets even.
    fn check(&self, nv: u32, nz: u32, bcc: bool) -> Result<()> {
        let mut row = 0;
        let mut slice = 0;
        for (j, w) in self.windows.iter().enumerate() {
            let inside = |r: &Range<u32>, o: &Range<u32>| {
                o.is_empty() || (r.start <= o.start && o.end <= r.end)
            };
            ensure!(
                w.rows.end <= nv
                    && w.slices.end <= nz
                    && inside(&w.rows, &w.owned_rows)
                    && inside(&w.slices, &w.owned_slices)
                    && w.owned_rows.start == row
                    && w.owned_slices.start == slice
                    && (!bcc || w.slices.start % 2 == 0),
                "slab {j} of {}: window {w:?} breaks the split (internal)",
                self.windows.len()
            );
            row = w.owned_rows.end;
            slice = w.owned_slices.end;
        }
        ensure!(
            row == nv && slice == nz,
            "the slabs own rows 0..{row} of {nv} and slices 0..{slice} of {nz} (internal)"
        );
        Ok(())
    }

    /// The problem one window holds: the whole problem's constants, with
    /// the window's rows, slices, offsets and own parts.
    pub fn window_sampling(&self, whole: &Sampling, w: &SlabWindow) -> Sampling {
        let mut s = whole.clone();
        s.geometry.nv = self.rows;
        s.lattice = slab_lattice(&whole.lattice, &w.slices);
        s.geometry.center_offset[1] += whole.geometry.pixel_size[1]
            * (f64::from(w.rows.start)
                + 0.5 * (f64::from(self.rows) - f64::from(whole.geometry.nv)));
        s.constants.nv = self.rows;
        s.constants.nz = self.slices;
        place(&mut s.constants, w);
        s
    }
}

/// The lattice of a run of storage `slices` of `lattice`: its points, at
/// their places (a window's, or a part's own slices written as a volume).
pub fn slab_lattice(lattice: &Lattice, slices: &Range<u32>) -> Lattice {
    let pitch = match lattice.kind {
        LatticeKind::Cc => lattice.spacing,
        LatticeKind::Bcc => 0.5 * lattice.spacing,
    };
    let mut slab = lattice.clone();
    slab.dims[2] = slices.len() as u32;
    slab.origin[2] += pitch * f64::from(slices.start);
    slab
}

/// A window's offsets and own parts in the constants of its engine.
fn place(c: &mut SamplingConstants, w: &SlabWindow) {
    c.row_offset = w.rows.start;
    c.slice_offset = w.slices.start;
    c.owned_row_lo = w.owned_rows.start - w.rows.start;
    c.owned_row_hi = w.owned_rows.end - w.rows.start;
    c.owned_slice_lo = w.owned_slices.start - w.slices.start;
    c.owned_slice_hi = w.owned_slices.end - w.slices.start;
}

/// The rows `rows` of every view of projections `[M][Nv][Nu]`.
fn rows_of(values: &[f32], nu: u32, nv: u32, rows: &Range<u32>) -> Vec<f32> {
    let (nu, nv) = (nu as usize, nv as usize);
    let (lo, hi) = (rows.start as usize, rows.end as usize);
    values
        .chunks_exact(nu * nv)
        .flat_map(|view| &view[lo * nu..hi * nu])
        .copied()
        .collect()
}

/// The storage slices `slices` of a volume (x fastest, then y, then z).
fn slices_of<'a>(values: &'a [f32], plane: usize, slices: &Range<u32>) -> &'a [f32] {
    &values[slices.start as usize * plane..slices.end as usize * plane]
}

/// Copies a window's own rows (the window holding `rows` rows of every
/// view, from `w.rows.start`) into the whole projections.
fn put_rows(whole: &mut [f32], window: &[f32], nu: u32, nv: u32, w: &SlabWindow, rows: u32) {
    let (nu, nv, rows) = (nu as usize, nv as usize, rows as usize);
    let (lo, hi) = (w.owned_rows.start as usize, w.owned_rows.end as usize);
    let at = w.rows.start as usize;
    for (dst, src) in whole
        .chunks_exact_mut(nu * nv)
        .zip(window.chunks_exact(nu * rows))
    {
        dst[lo * nu..hi * nu].copy_from_slice(&src[(lo - at) * nu..(hi - at) * nu]);
    }
}

/// The slab's own slices of what a window holds.
fn own_slices<'a>(window: &'a [f32], plane: usize, w: &SlabWindow) -> &'a [f32] {
    let (lo, hi) = (w.owned_slices.start as usize, w.owned_slices.end as usize);
    let at = w.slices.start as usize;
    &window[(lo - at) * plane..(hi - at) * plane]
}

/// Puts a slab's own slices (as [`own_slices`] gave them) into the whole
/// volume.
fn put_owned(whole: &mut [f32], owned: &[f32], plane: usize, w: &SlabWindow) {
    let lo = w.owned_slices.start as usize * plane;
    whole[lo..lo + owned.len()].copy_from_slice(owned);
}

/// Copies a window's own slices into the whole volume.
fn put_slices(whole: &mut [f32], window: &[f32], plane: usize, w: &SlabWindow) {
    put_owned(whole, own_slices(window, plane, w), plane, w);
}

impl Engine {
    /// Moves an engine built for a window's problem
    /// ([`SlabSplit::window_sampling`]) to window `w` of the same split:
    /// its constants only (the images' contents are the caller's).
    fn set_window(&mut self, split: &SlabSplit, w: &SlabWindow) -> Result<()> {
        let c = &mut self.sampling.constants;
        ensure!(
            c.nv == split.rows && c.nz == split.slices,
            "an engine of {} rows and {} slices for windows of {} and {} (internal)",
            c.nv,
            c.nz,
            split.rows,
            split.slices
        );
        place(c, w);
        let bytes = bytemuck::bytes_of(&self.sampling.constants).to_vec();
        self.resources
            .host_buffer_mut(Resource::SamplingConstants)
            .context("the sampling constants are not a host buffer (internal)")?
            .write(&bytes)
    }
}

/// The data terms of a reconstruction, whole (acquisition order).
#[derive(Default)]
struct Terms {
    factors: Option<Vec<f32>>,
    background: Option<Vec<f32>>,
    attenuation: Option<Vec<f32>>,
}

/// The detector rows and storage slices of the host's arrays: the whole
/// problem's, or a part's (the union of its windows').
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Held {
    pub rows: Range<u32>,
    pub slices: Range<u32>,
}

impl Held {
    /// The values of `slices` (global, held) in a held volume of `plane`
    /// values a slice.
    fn values(&self, slices: &Range<u32>, plane: usize) -> Range<usize> {
        let at = self.slices.start;
        (slices.start - at) as usize * plane..(slices.end - at) as usize * plane
    }
}

/// What every device's worker reads: the problem, its split, its terms.
#[derive(Clone, Copy)]
struct Shared<'a> {
    whole: &'a Sampling,
    split: &'a SlabSplit,
    terms: &'a Terms,
    held: &'a Held,
}

impl Shared<'_> {
    fn plane(&self) -> usize {
        (self.whole.lattice.dims[0] * self.whole.lattice.dims[1]) as usize
    }

    /// Window `w` in the held arrays' indices.
    fn local(&self, w: &SlabWindow) -> SlabWindow {
        let (r, z) = (self.held.rows.start, self.held.slices.start);
        let shift = |x: &Range<u32>, by: u32| x.start - by..x.end - by;
        SlabWindow {
            rows: shift(&w.rows, r),
            slices: shift(&w.slices, z),
            owned_rows: shift(&w.owned_rows, r),
            owned_slices: shift(&w.owned_slices, z),
        }
    }

    /// Window `w`'s rows of held projections.
    fn rows(&self, values: &[f32], w: &SlabWindow) -> Vec<f32> {
        let nv = self.held.rows.len() as u32;
        rows_of(values, self.whole.geometry.nu, nv, &self.local(w).rows)
    }

    /// Window `w`'s slices of a held volume.
    fn slices<'v>(&self, values: &'v [f32], w: &SlabWindow) -> &'v [f32] {
        slices_of(values, self.plane(), &self.local(w).slices)
    }

    /// A window's own rows into held projections.
    fn put_rows(&self, out: &mut [f32], window: &[f32], w: &SlabWindow) {
        let nv = self.held.rows.len() as u32;
        let (nu, rows) = (self.whole.geometry.nu, self.split.rows);
        put_rows(out, window, nu, nv, &self.local(w), rows);
    }

    /// A slab's own slices ([`own_slices`]) into a held volume.
    fn put_owned(&self, out: &mut [f32], owned: &[f32], w: &SlabWindow) {
        put_owned(out, owned, self.plane(), &self.local(w));
    }

    /// A window's own slices into a held volume.
    fn put_slices(&self, out: &mut [f32], window: &[f32], w: &SlabWindow) {
        put_slices(out, window, self.plane(), &self.local(w));
    }
}

/// One device's window engine and the window it is at.
struct Worker {
    engine: Engine,
    /// The window whose constants, ray factors and transmission table the
    /// engine holds (with a window a device, it stays there).
    holds: Option<usize>,
}

impl Worker {
    /// Moves the engine to window `j` with its ray factors and attenuation
    /// (whose transmission table it computes), where it is not there yet.
    fn enter(&mut self, s: Shared, j: usize) -> Result<()> {
        if self.holds == Some(j) {
            return Ok(());
        }
        self.holds = None;
        let w = &s.split.windows[j];
        self.engine.set_window(s.split, w)?;
        if let Some(n) = &s.terms.factors {
            self.engine.upload(Resource::RayFactors, &s.rows(n, w))?;
        }
        if let Some(mu) = &s.terms.attenuation {
            self.engine.upload(Resource::Attenuation, s.slices(mu, w))?;
            let ops = self.engine.dispatches.transmission_ops();
            self.engine.run(&ops, "transmission table")?;
        }
        self.holds = Some(j);
        Ok(())
    }
}

/// The windows each of `workers` devices takes: runs in z order, as
/// nearly equal as the count allows.
fn groups(windows: usize, workers: usize) -> Vec<Range<usize>> {
    (0..workers)
        .map(|g| g * windows / workers..(g + 1) * windows / workers)
        .collect()
}

/// Runs `work` on every worker with its group of windows, each worker on
/// a thread of its own (the devices work at once), and gives the groups'
/// results in group order.
fn across<T: Send>(
    workers: &mut [Worker],
    groups: &[Range<usize>],
    work: impl Fn(&mut Worker, Range<usize>) -> Result<T> + Sync,
) -> Result<Vec<T>> {
    std::thread::scope(|scope| {
        let work = &work;
        let handles: Vec<_> = workers
            .iter_mut()
            .zip(groups.iter().cloned())
            .map(|(worker, group)| scope.spawn(move || work(worker, group)))
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .map_err(|_| anyhow!("a device's slab worker panicked (internal)"))?
            })
            .collect()
    })
}

fn lock_error<T>(_: T) -> anyhow::Error {
    anyhow!("another device's slab worker failed while it held the estimate (internal)")
}

/// One problem reconstructed slab by slab through the engines of one or
/// more devices: the whole problem's results, with the device memory of
/// one window a device. Each device takes a run of windows in z order and
/// the devices work at once (docs/how-it-works.md, "Slabs").
pub struct SlabEngine {
    whole: Sampling,
    split: SlabSplit,
    workers: Vec<Worker>,
    options: EngineOptions,
    terms: Terms,
    /// Each window's sensitivities (computed once per geometry and terms).
    sensitivities: Option<Vec<Sensitivities>>,
    /// The ground truth and homogeneous region of the figures of merit.
    truth: Option<(Vec<f32>, Option<Vec<f32>>)>,
    /// The windows this process computes: all, or a part's run of them
    /// when the problem is spread over processes.
    mine: Range<usize>,
    /// The rows and slices of the host arrays the calls take and give.
    held: Held,
    /// How a part meets the others (None: it is the whole problem).
    exchange: Option<Box<dyn SlabExchange>>,
    /// The exchange's step.
    step: u64,
    /// What every part of one run shares (the problem, the options, the
    /// split and, in a reconstruction, its settings), checked at every
    /// meeting: parts started with other options stop at once.
    key: u64,
}

/// The windows part `index` of `parts` computes, and its held rows and
/// slices (the union of theirs) and own slices.
fn part_extent(split: &SlabSplit, index: u32, parts: u32) -> (Range<usize>, Held, Range<u32>) {
    let mine = groups(split.windows.len(), parts as usize)[index as usize].clone();
    let w = &split.windows[mine.clone()];
    let held = Held {
        rows: w.iter().map(|w| w.rows.start).min().unwrap_or(0)
            ..w.iter().map(|w| w.rows.end).max().unwrap_or(0),
        slices: w.iter().map(|w| w.slices.start).min().unwrap_or(0)
            ..w.iter().map(|w| w.slices.end).max().unwrap_or(0),
    };
    let owned =
        w.first().map_or(0, |w| w.owned_slices.start)..w.last().map_or(0, |w| w.owned_slices.end);
    (mine, held, owned)
}

fn overlap(a: &Range<u32>, b: &Range<u32>) -> Range<u32> {
    a.start.max(b.start)..a.end.min(b.end).max(a.start.max(b.start))
}

impl SlabEngine {
    /// An engine for the windows of `slabs` slabs of the problem.
    pub fn new(
        device: &Arc<Device>,
        sampling: Sampling,
        options: EngineOptions,
        slabs: u32,
    ) -> Result<SlabEngine> {
        Self::across(std::slice::from_ref(device), sampling, options, slabs)
    }

    /// An engine for the windows of `slabs` slabs of the problem spread
    /// over `devices` (one window engine on each; a device named twice
    /// holds two), at least one slab a device.
    pub fn across(
        devices: &[Arc<Device>],
        sampling: Sampling,
        options: EngineOptions,
        slabs: u32,
    ) -> Result<SlabEngine> {
        check_devices(devices.len(), slabs)?;
        let (split, first) = first_window(&sampling, &options, slabs)?;
        let workers = devices
            .iter()
            .map(|device| {
                Ok(Worker {
                    engine: Engine::with_options(device, first.clone(), window_options(&options))?,
                    holds: None,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let held = Held {
            rows: 0..sampling.geometry.nv,
            slices: 0..sampling.lattice.dims[2],
        };
        Ok(SlabEngine {
            whole: sampling,
            mine: 0..split.windows.len(),
            split,
            workers,
            options,
            terms: Terms::default(),
            sensitivities: None,
            truth: None,
            held,
            exchange: None,
            step: 0,
            key: 0,
        })
    }

    /// One part of a problem spread over processes (machines): the run of
    /// the `slabs` slabs that part `exchange.part()` takes, computed on
    /// `devices`, meeting the other parts through `exchange` after every
    /// sub-iteration. Its arrays are the held ones ([`SlabEngine::held`]):
    /// the rows and slices of its windows.
    pub fn part(
        devices: &[Arc<Device>],
        sampling: Sampling,
        options: EngineOptions,
        slabs: u32,
        exchange: Box<dyn SlabExchange>,
    ) -> Result<SlabEngine> {
        let (index, parts) = exchange.part();
        ensure!(
            slabs >= parts && slabs as usize >= devices.len() * parts as usize,
            "{slabs} slabs for {parts} parts of {} devices each: give at least a slab a device",
            devices.len()
        );
        let mut e = Self::across(devices, sampling, options, slabs)?;
        // Every device of the part takes a slab of its own.
        let (mine, held, _) = part_extent(&e.split, index, parts);
        ensure!(
            mine.len() >= devices.len(),
            "part {index} of {parts} has {} slabs for {} devices",
            mine.len(),
            devices.len()
        );
        e.mine = mine;
        e.held = held;
        e.exchange = Some(exchange);
        e.key = crate::io::fnv1a64(format!("{:?} {:?} {slabs}", e.whole, e.options).as_bytes());
        Ok(e)
    }

    /// Whether this engine is a part of a problem spread over processes.
    pub fn is_part(&self) -> bool {
        self.exchange.is_some()
    }

    /// The rows and slices of the arrays the calls take and give: the
    /// whole problem's, or a part's.
    pub fn held(&self) -> &Held {
        &self.held
    }

    /// The held rows of whole projections (not copied for the whole
    /// problem).
    pub fn held_rows_of<'v>(&self, whole: &'v [f32]) -> std::borrow::Cow<'v, [f32]> {
        let (nu, nv) = (self.whole.geometry.nu, self.whole.geometry.nv);
        if self.held.rows == (0..nv) {
            return whole.into();
        }
        rows_of(whole, nu, nv, &self.held.rows).into()
    }

    /// The held slices of a whole volume.
    pub fn held_slices_of<'v>(&self, whole: &'v [f32]) -> &'v [f32] {
        slices_of(whole, self.plane(), &self.held.slices)
    }

    /// This engine's own slices of a held volume (a result's).
    pub fn owned_of_held<'v>(&self, held: &'v [f32]) -> &'v [f32] {
        &held[self.held_values(&self.owned_slices())]
    }

    /// The values of held `slices` (global) in a held volume.
    fn held_values(&self, slices: &Range<u32>) -> Range<usize> {
        self.held.values(slices, self.plane())
    }

    /// The slices this engine computes (all, or its part's own).
    pub fn owned_slices(&self) -> Range<u32> {
        let w = &self.split.windows[self.mine.clone()];
        w[0].owned_slices.start..w[w.len() - 1].owned_slices.end
    }

    /// The detector rows whose terms this engine counts (all, or its
    /// part's own).
    pub fn owned_rows(&self) -> Range<u32> {
        let w = &self.split.windows[self.mine.clone()];
        w[0].owned_rows.start..w[w.len() - 1].owned_rows.end
    }

    /// The memory plan of one window's engine (what the split needs on
    /// the device).
    pub fn plan(
        device: &Arc<Device>,
        sampling: &Sampling,
        options: &EngineOptions,
        slabs: u32,
    ) -> Result<(SlabSplit, MemoryPlan)> {
        Self::plan_across(std::slice::from_ref(device), sampling, options, slabs)
    }

    /// The memory plan of one window's engine on each of `devices`: the
    /// first device's where the window fits them all, else the first one
    /// it does not fit.
    pub fn plan_across(
        devices: &[Arc<Device>],
        sampling: &Sampling,
        options: &EngineOptions,
        slabs: u32,
    ) -> Result<(SlabSplit, MemoryPlan)> {
        check_devices(devices.len(), slabs)?;
        let (split, first) = first_window(sampling, options, slabs)?;
        let mut chosen = None;
        for device in devices {
            let plan = Engine::plan(device, &first, &window_options(options), None)?;
            let fits = plan.fits();
            if chosen.is_none() || !fits {
                chosen = Some(plan);
            }
            if !fits {
                break;
            }
        }
        let mut plan = chosen.context("no device (internal)")?;
        plan.split = (slabs > 1).then(|| split.summary(devices.len() as u32));
        Ok((split, plan))
    }

    /// The fewest slabs whose window fits the device and the options'
    /// budget, with its split and plan; an error naming what does not fit
    /// where even the thinnest slabs do not.
    pub fn fewest_slabs(
        device: &Arc<Device>,
        sampling: &Sampling,
        options: &EngineOptions,
    ) -> Result<(SlabSplit, MemoryPlan)> {
        Self::fewest_slabs_across(std::slice::from_ref(device), sampling, options, 1)
    }

    /// As [`SlabEngine::fewest_slabs`] for `devices`: the fewest slabs,
    /// a multiple of `multiple` (the devices' count, or parts times
    /// devices: an equal share each) where the lattice has the slices,
    /// whose window fits every device.
    pub fn fewest_slabs_across(
        devices: &[Arc<Device>],
        sampling: &Sampling,
        options: &EngineOptions,
        multiple: u32,
    ) -> Result<(SlabSplit, MemoryPlan)> {
        let unit = match sampling.lattice.kind {
            LatticeKind::Cc => 1,
            LatticeKind::Bcc => 2,
        };
        let most = sampling.lattice.dims[2].div_ceil(unit);
        let d = multiple.max(1);
        ensure!(
            d <= most,
            "{d} slabs (a slab a device) for a lattice of {} storage slices: at most {most}{}",
            sampling.lattice.dims[2],
            if unit == 2 {
                ", BCC slabs own pairs of slices"
            } else {
                ""
            }
        );
        // More slabs make thinner windows, down to the halo alone.
        let mut n = d;
        loop {
            let (split, plan) = Self::plan_across(devices, sampling, options, n)?;
            if plan.fits() {
                return Ok((split, plan));
            }
            if n == most {
                let refusal = plan.check().err().context("the plan does not fit")?;
                return Err(refusal.context(format!(
                    "even {most} slabs (the thinnest, {} slices and {} rows a window) do not \
                     fit the device",
                    split.slices, split.rows
                )));
            }
            n = (n + 1).max(n * 5 / 4).next_multiple_of(d).min(most);
        }
    }

    /// The split.
    pub fn split(&self) -> &SlabSplit {
        &self.split
    }

    /// The devices' count.
    pub fn devices(&self) -> usize {
        self.workers.len()
    }

    /// The most device memory a window engine planned (on any device).
    pub fn planned_device_bytes(&self) -> u64 {
        self.workers
            .iter()
            .map(|w| w.engine.planned_device_bytes())
            .max()
            .unwrap_or(0)
    }

    /// The whole problem.
    pub fn sampling(&self) -> &Sampling {
        &self.whole
    }

    fn plane(&self) -> usize {
        (self.whole.lattice.dims[0] * self.whole.lattice.dims[1]) as usize
    }

    /// The values of held projections.
    fn n_data(&self) -> usize {
        self.whole.geometry.nu as usize * self.held.rows.len() * self.whole.geometry.angles.len()
    }

    /// The values of a held volume.
    fn n_points(&self) -> usize {
        self.plane() * self.held.slices.len()
    }

    /// The devices' workers with what they read, and their groups of this
    /// engine's windows.
    fn parts(&mut self) -> (&mut [Worker], Shared<'_>, Vec<Range<usize>>) {
        let base = self.mine.start;
        let groups = groups(self.mine.len(), self.workers.len())
            .into_iter()
            .map(|g| g.start + base..g.end + base)
            .collect();
        let shared = Shared {
            whole: &self.whole,
            split: &self.split,
            terms: &self.terms,
            held: &self.held,
        };
        (&mut self.workers, shared, groups)
    }

    /// The terms changed: every window is entered again.
    fn leave_windows(&mut self) {
        for w in &mut self.workers {
            w.holds = None;
        }
        self.sensitivities = None;
    }

    /// As [`Engine::set_ray_factors`], for the whole problem.
    pub fn set_ray_factors(&mut self, factors: &[f32]) -> Result<()> {
        check_ray_factors(self.options.ray_factors, factors, self.n_data())?;
        self.terms.factors = Some(factors.to_vec());
        self.leave_windows();
        Ok(())
    }

    /// As [`Engine::set_background`], for the whole problem.
    pub fn set_background(&mut self, background: &[f32]) -> Result<()> {
        check_background(self.options.background, background, self.n_data())?;
        self.terms.background = Some(background.to_vec());
        Ok(())
    }

    /// As [`Engine::set_attenuation`], for the whole problem.
    pub fn set_attenuation(&mut self, mu: &[f32]) -> Result<()> {
        let points = self.n_points();
        check_attenuation(self.options.attenuation, mu, points)?;
        self.terms.attenuation = Some(mu.to_vec());
        self.leave_windows();
        Ok(())
    }

    /// Computes every window's sensitivities where they are not yet.
    pub fn prepare_sensitivities(&mut self) -> Result<()> {
        if self.sensitivities.is_some() {
            return Ok(());
        }
        let (workers, shared, groups) = self.parts();
        let per_group = across(workers, &groups, |worker, group| {
            group
                .map(|j| {
                    worker.enter(shared, j)?;
                    // This window's, through its own factors and attenuation.
                    worker.engine.forget_sensitivities();
                    worker.engine.sensitivities()
                })
                .collect::<Result<Vec<_>>>()
        })?;
        self.sensitivities = Some(per_group.into_iter().flatten().collect());
        Ok(())
    }

    /// The sensitivity `s = A^T n` of the held slices, from the windows'
    /// own slices (a part's: 0 on the slices another part owns).
    pub fn sensitivity(&mut self) -> Result<Vec<f32>> {
        self.prepare_sensitivities()?;
        let mut held = vec![0.0; self.n_points()];
        let shared = Shared {
            whole: &self.whole,
            split: &self.split,
            terms: &self.terms,
            held: &self.held,
        };
        let all = self.sensitivities.as_ref().expect("prepared above");
        for (w, s) in self.split.windows[self.mine.clone()].iter().zip(all) {
            shared.put_slices(&mut held, &s.whole, w);
        }
        Ok(held)
    }

    /// `p = A l` for a whole volume, window by window.
    pub fn forward(&mut self, volume: &[f32]) -> Result<Vec<f32>> {
        ensure!(
            volume.len() == self.n_points(),
            "a volume of {} values for {} lattice points",
            volume.len(),
            self.n_points()
        );
        self.each_window(
            self.n_data(),
            |e, s, w| e.forward(s.slices(volume, w)),
            |s, out, p, w| s.put_rows(out, p, w),
        )
    }

    /// Runs `project` on every window of this engine (the devices at
    /// once) and `put` each result into a held array of `len` values.
    fn each_window(
        &mut self,
        len: usize,
        project: impl Fn(&mut Engine, Shared, &SlabWindow) -> Result<Vec<f32>> + Sync,
        put: impl Fn(Shared, &mut [f32], &[f32], &SlabWindow) + Sync,
    ) -> Result<Vec<f32>> {
        let out = Mutex::new(vec![0.0; len]);
        let (workers, shared, groups) = self.parts();
        across(workers, &groups, |worker, group| {
            for j in group {
                worker.enter(shared, j)?;
                let w = &shared.split.windows[j];
                let result = project(&mut worker.engine, shared, w)?;
                put(shared, &mut out.lock().map_err(lock_error)?, &result, w);
            }
            Ok(())
        })?;
        out.into_inner().map_err(lock_error)
    }

    /// `b = A^T c` for whole projections, window by window.
    pub fn back(&mut self, projections: &[f32]) -> Result<Vec<f32>> {
        ensure!(
            projections.len() == self.n_data(),
            "projections of {} values for a detector of {}",
            projections.len(),
            self.n_data()
        );
        self.each_window(
            self.n_points(),
            |e, s, w| e.back(&s.rows(projections, w)),
            |s, out, b, w| s.put_slices(out, b, w),
        )
    }

    /// As [`Engine::count_matched_start`]: the same sums over the whole
    /// projections, in the same order.
    pub fn count_matched_start(&mut self, measured: &[f32]) -> Result<f32> {
        let r = self.count_matched_here(measured);
        self.failing(r)
    }

    fn count_matched_here(&mut self, measured: &[f32]) -> Result<f32> {
        ensure!(
            measured.len() == self.n_data(),
            "measured projections: {} values, the detector {}",
            measured.len(),
            self.n_data()
        );
        let ones = vec![1.0f32; self.n_points()];
        let projected = self.forward(&ones)?;
        // Over this engine's own rows (a partition of the detector's), in
        // exact sums: the parts' shares add to the whole's.
        // (Borrowed, not copied, where they are the whole detector's.)
        let own = |v| self.owned_rows_of(v);
        let factors = self.terms.factors.as_deref().map(own);
        let background = self.terms.background.as_deref().map(own);
        let (model, counts) = count_matched_shares(
            &own(&projected),
            &own(measured),
            factors.as_deref(),
            background.as_deref(),
        );
        let (sums, _) = self.meet(None, vec![model, counts], vec![])?;
        count_matched_of(&sums[0], &sums[1])
    }

    /// The rows of held projections this engine owns (all of them, not
    /// copied, for the whole problem).
    fn owned_rows_of<'v>(&self, values: &'v [f32]) -> std::borrow::Cow<'v, [f32]> {
        let own = self.owned_rows();
        if own == self.held.rows {
            return values.into();
        }
        let r = self.held.rows.start;
        let nv = self.held.rows.len() as u32;
        rows_of(
            values,
            self.whole.geometry.nu,
            nv,
            &(own.start - r..own.end - r),
        )
        .into()
    }

    /// Where this engine is a part, tells the others that it failed.
    fn failing<T>(&mut self, r: Result<T>) -> Result<T> {
        if let (Err(e), Some(x)) = (&r, self.exchange.as_mut()) {
            x.fail(&format!("{e:#}"));
        }
        r
    }

    /// Where this engine is a part of a problem spread over processes,
    /// meets the others (one exchange step): sends them its own slices
    /// their windows hold and receives theirs into `estimate` (held), and
    /// gives every part's `sums` and `counts` added (exactly, so in any
    /// order the same bits). For the whole problem, gives them back.
    fn meet(
        &mut self,
        estimate: Option<&mut [f32]>,
        sums: Vec<ExactSum>,
        counts: Vec<u64>,
    ) -> Result<(Vec<ExactSum>, Vec<u64>)> {
        if self.exchange.is_none() {
            return Ok((sums, counts));
        }
        let own = self.owned_slices();
        let step = self.step;
        self.step += 1;
        let (split, held, plane) = (&self.split, &self.held, self.plane());
        let local = |r: &Range<u32>| held.values(r, plane);
        let x = self.exchange.as_mut().expect("checked above");
        let (me, parts) = x.part();
        if let Some(estimate) = estimate {
            for q in (0..parts).filter(|&q| q != me) {
                let (_, theirs, _) = part_extent(split, q, parts);
                let r = overlap(&own, &theirs.slices);
                if !r.is_empty() {
                    x.send(step, q, &estimate[local(&r)])?;
                }
            }
            for p in (0..parts).filter(|&p| p != me) {
                let (_, _, owned) = part_extent(split, p, parts);
                let r = overlap(&owned, &held.slices);
                if !r.is_empty() {
                    x.receive(step, p, &mut estimate[local(&r)])?;
                }
            }
        }
        // The share: the run's key (two halves, exact in f64), the counts
        // (exact below 2^53), then each sum's partials, each run led by its
        // length.
        let key = [(self.key >> 32) as f64, (self.key & 0xffff_ffff) as f64];
        let mut share: Vec<f64> = key.to_vec();
        share.extend(counts.iter().map(|&c| c as f64));
        for s in &sums {
            share.push(s.partials().len() as f64);
            share.extend_from_slice(s.partials());
        }
        let all = x.gather(step, &share)?;
        let mut total_sums = vec![ExactSum::default(); sums.len()];
        let mut total_counts = vec![0u64; counts.len()];
        for (p, share) in all.iter().enumerate() {
            let bad = || anyhow!("part {p}'s sums at step {step} do not parse (another problem?)");
            ensure!(
                share.get(..2) == Some(&key[..]),
                "part {p} of {parts} runs another problem, other options or other settings than \
                 part {me}: start every part with the same command but for --slab"
            );
            let mut at = 2 + counts.len();
            ensure!(share.len() >= at, bad());
            for (t, &c) in total_counts.iter_mut().zip(&share[2..]) {
                *t += c as u64;
            }
            for t in &mut total_sums {
                let n = *share.get(at).ok_or_else(bad)? as usize;
                let partials = share.get(at + 1..at + 1 + n).ok_or_else(bad)?;
                t.merge(&ExactSum::from_partials(partials)?);
                at += 1 + n;
            }
            ensure!(at == share.len(), bad());
        }
        Ok((total_sums, total_counts))
    }

    /// A sub-iteration's statistics, this part's and the others' added.
    fn meet_statistics(
        &mut self,
        estimate: Option<&mut [f32]>,
        s: Statistics,
    ) -> Result<Statistics> {
        let c = &s.counts;
        let counts = vec![
            c.empty_rays,
            c.unexplained_rays,
            c.capped_ratios,
            c.unseen_lattice_points,
            c.negative_updates,
            s.zero_points,
            s.skipped_rays,
        ];
        let (mut sums, n) = self.meet(estimate, vec![s.log_likelihood], counts)?;
        Ok(Statistics {
            log_likelihood: sums.pop().expect("one sum"),
            counts: SafetyCounts {
                empty_rays: n[0],
                unexplained_rays: n[1],
                capped_ratios: n[2],
                unseen_lattice_points: n[3],
                negative_updates: n[4],
            },
            zero_points: n[5],
            skipped_rays: n[6],
        })
    }

    /// As [`Engine::reconstruct`].
    pub fn reconstruct(
        &mut self,
        measured: &[f32],
        settings: &MlemSettings,
        progress: impl FnMut(u32, u32),
    ) -> Result<MlemResult> {
        check_initial(settings.initial)?;
        let r = self.run(
            measured,
            Start::Constant(settings.initial),
            settings,
            progress,
        );
        self.failing(r)
    }

    /// As [`Engine::reconstruct_from`], slab by slab: the same estimates
    /// to the bit, the same counts, and the log-likelihood summed over
    /// the slabs' own rows (equal to rounding). The figures of merit
    /// ([`SlabEngine::set_truth`]) are computed on the host.
    pub fn reconstruct_from(
        &mut self,
        measured: &[f32],
        start: &[f32],
        settings: &MlemSettings,
        progress: impl FnMut(u32, u32),
    ) -> Result<MlemResult> {
        let r = self.run(measured, Start::Volume(start), settings, progress);
        self.failing(r)
    }

    /// [`SlabEngine::reconstruct_from`] from a start volume or a constant
    /// (which is never made a volume of its own: at 1024^3 each whole
    /// volume the host holds is 4 GiB).
    fn run(
        &mut self,
        measured: &[f32],
        start: Start,
        settings: &MlemSettings,
        mut progress: impl FnMut(u32, u32),
    ) -> Result<MlemResult> {
        ensure!(settings.iterations > 0, "iterations must be at least 1");
        ensure!(
            !settings.stop.any(),
            "a stopping rule is not applied to slabs yet: run the iterations it allows"
        );
        ensure!(
            settings.policy == CorrectionPolicy::default(),
            "the correction policy is built into the pipelines; only the default is supported"
        );
        let clock = Instant::now();
        let mut held_lattice = self.whole.lattice.clone();
        held_lattice.dims[2] = self.held.slices.len() as u32;
        let largest = match start {
            Start::Volume(v) => check_start(&held_lattice, v)?,
            Start::Constant(x) => x,
        };
        ensure!(
            measured.len() == self.n_data(),
            "measured projections: {} values, the detector {}",
            measured.len(),
            self.n_data()
        );
        crate::io::check_non_negative("measured projections", measured)?;
        if self.exchange.is_some() {
            // This reconstruction's settings are the parts' to share too.
            self.key = crate::io::fnv1a64(format!("{} {settings:?}", self.key).as_bytes());
        }
        // The power of two of the whole data's mean, from every part's
        // exact share.
        let (sum, n) = data_sum(&self.owned_rows_of(measured));
        let (sum, n) = self.meet(None, vec![sum], vec![n])?;
        let scale = data_scale_of(&sum[0], n[0]);
        check_start_scale(largest, scale)?;
        let measured: Vec<f32> = measured.iter().map(|&v| v / scale).collect();
        let background: Option<Vec<f32>> = self
            .terms
            .background
            .as_ref()
            .map(|b| b.iter().map(|&v| v / scale).collect());
        ensure!(
            !self.options.background || background.is_some(),
            "this engine models a background: set it (SlabEngine::set_background) first"
        );
        ensure!(
            !self.options.ray_factors || self.terms.factors.is_some(),
            "this engine models ray factors: set them (SlabEngine::set_ray_factors) first"
        );
        let mut estimate: Vec<f32> = match start {
            Start::Volume(v) => v.iter().map(|&v| v / scale).collect(),
            Start::Constant(x) => vec![x / scale; self.n_points()],
        };
        self.prepare_sensitivities()?;
        let subsets = self.workers[0].engine.dispatches.subsets.len() as u32;
        if subsets > 1 {
            // As Engine::prepare: points no subset sees start at 0 (a
            // part's own; the others' come with the exchange below).
            let own = self.held_values(&self.owned_slices());
            let sensitivity = self.sensitivity()?;
            for (l, &s) in estimate[own.clone()].iter_mut().zip(&sensitivity[own]) {
                if s <= 0.0 {
                    *l = 0.0;
                }
            }
        }
        // A part's halo starts as its owners' start.
        self.meet(Some(&mut estimate), vec![], vec![])?;
        let prepared = clock.elapsed().as_secs_f64();
        let data = Data {
            measured: &measured,
            background: background.as_deref(),
            scale,
        };
        let total = settings.iterations * subsets;
        let each = subsets > 1 && settings.log_likelihood == LikelihoodSchedule::EachIteration;
        let mut records: Vec<IterationRecord> = Vec::with_capacity(total as usize);
        let mut initial_log_likelihood = f64::NAN;
        for i in 0..total {
            if crate::interrupt::requested() {
                return Err(interrupted(i / subsets, settings.iterations));
            }
            let started = Instant::now();
            let stats = self.sub_iteration(&data, &mut estimate, Some(i))?;
            let stats = self.meet_statistics(Some(&mut estimate), stats)?;
            if subsets == 1 {
                // The correction of the estimate this iteration started from.
                match records.last_mut() {
                    None => initial_log_likelihood = stats.log_likelihood.value(),
                    Some(r) => r.log_likelihood = stats.log_likelihood.value(),
                }
            }
            let mut record = IterationRecord {
                iteration: i / subsets + 1,
                subset: i % subsets + 1,
                subsets,
                seconds: 0.0,
                log_likelihood: f64::NAN,
                counts: stats.counts,
                zero_points: stats.zero_points,
                skipped_rays: stats.skipped_rays,
                figures: self.figures(&estimate, scale),
                phases: None,
                prior_value: f64::NAN,
                objective: f64::NAN,
                prior_guarded: 0,
            };
            // The last estimate's log-likelihood, and with `each` every
            // iteration's: a projection and correction of every angle.
            if i + 1 == total || (each && (i + 1) % subsets == 0) {
                let stats = self.sub_iteration(&data, &mut estimate, None)?;
                record.log_likelihood = self.meet_statistics(None, stats)?.log_likelihood.value();
            }
            record.seconds = started.elapsed().as_secs_f64();
            records.push(record);
            progress(i + 1, total);
        }
        let iterated = clock.elapsed().as_secs_f64();
        // In place: the estimate becomes the volume.
        for v in &mut estimate {
            *v *= scale;
        }
        let volume = estimate;
        Ok(MlemResult {
            volume,
            initial_log_likelihood,
            records,
            wall: ReconstructionWall::of(clock, prepared, iterated),
            stopped: None,
        })
    }

    /// Sub-iteration `i` of every slab from `estimate` (scaled units),
    /// which it leaves holding the next estimate, with the statistics of
    /// the correction of `estimate` and of the updates (added in window
    /// order, whatever the devices); with `None`, only the projection and
    /// correction of every angle (the estimate's log-likelihood), the
    /// estimate unchanged.
    ///
    /// Windows overlap by their halos, so a slab's own slices go back into
    /// the estimate only once every window that reads their old values has
    /// read them: by its device, as soon as those windows are all its own
    /// and uploaded; after every device is done where another device's
    /// window reads them. The host holds one estimate and a few slabs'
    /// results, not two estimates.
    fn sub_iteration(
        &mut self,
        data: &Data,
        estimate: &mut Vec<f32>,
        i: Option<u32>,
    ) -> Result<Statistics> {
        let sensitivities = self
            .sensitivities
            .take()
            .context("sensitivities (internal)")?;
        let mine = self.mine.clone();
        let (workers, shared, groups) = self.parts();
        let windows = &shared.split.windows;
        // The other windows of this engine whose slices hold window j's
        // own (another part's windows read that part's own copy).
        let readers: Vec<Vec<usize>> = windows
            .iter()
            .enumerate()
            .map(|(j, w)| {
                mine.clone()
                    .filter(|&k| {
                        k != j
                            && windows[k].slices.start < w.owned_slices.end
                            && w.owned_slices.start < windows[k].slices.end
                    })
                    .collect()
            })
            .collect();
        let shared_estimate = RwLock::new(std::mem::take(estimate));
        let per_group = across(workers, &groups, |worker, group| {
            let mut statistics = Vec::with_capacity(group.len());
            let mut pending: Vec<(usize, Vec<f32>)> = Vec::new();
            // The results whose readers are this device's windows before
            // `read`, back into the estimate.
            let put_back = |pending: &mut Vec<(usize, Vec<f32>)>, read: usize| -> Result<()> {
                let ready = |k: &usize| {
                    readers[*k]
                        .iter()
                        .all(|&r| group.start <= r && r < read.min(group.end))
                };
                if pending.iter().any(|(k, _)| ready(k)) {
                    let mut estimate = shared_estimate.write().map_err(lock_error)?;
                    pending.retain(|(k, owned)| {
                        let done = ready(k);
                        if done {
                            shared.put_owned(&mut estimate, owned, &windows[*k]);
                        }
                        !done
                    });
                }
                Ok(())
            };
            for j in group.clone() {
                let w = &windows[j];
                worker.enter(shared, j)?;
                let e = &mut worker.engine;
                e.upload_sensitivities(&sensitivities[j - mine.start])?;
                e.upload(Resource::Measured, &shared.rows(data.measured, w))?;
                if let Some(b) = data.background {
                    e.upload(Resource::Background, &shared.rows(b, w))?;
                }
                {
                    let estimate = shared_estimate.read().map_err(lock_error)?;
                    e.upload(Resource::Volume, shared.slices(&estimate, w))?;
                }
                put_back(&mut pending, j + 1)?;
                let recorded = Recorded {
                    timestamps: false,
                    metrics: false,
                    tail: i.is_none(),
                };
                let ops = match i {
                    Some(i) => osem_ops(i, 1, &e.dispatches, recorded),
                    None => osem_ops(0, 0, &e.dispatches, recorded),
                };
                // The statistics are read in the data's units, as the run's.
                e.data_scale = data.scale;
                let read = e
                    .run(&ops, "slab sub-iteration")
                    .and_then(|_| e.read_statistics(1));
                e.data_scale = 1.0;
                statistics.push(read?);
                if i.is_some() {
                    let result = e.download(Resource::Volume)?;
                    pending.push((j, own_slices(&result, shared.plane(), w).to_vec()));
                }
            }
            put_back(&mut pending, group.end)?;
            Ok((statistics, pending))
        });
        let mut next = shared_estimate.into_inner().map_err(lock_error)?;
        let mut total = Statistics::default();
        for (statistics, pending) in per_group? {
            for s in &statistics {
                total.add(s);
            }
            for (k, owned) in pending {
                shared.put_owned(&mut next, &owned, &windows[k]);
            }
        }
        self.sensitivities = Some(sensitivities);
        *estimate = next;
        Ok(total)
    }

    /// The figures of merit of `estimate` (scaled units) against the
    /// truth, when one was set.
    fn figures(&self, estimate: &[f32], scale: f32) -> Option<Figures> {
        let (truth, region) = self.truth.as_ref()?;
        let volume: Vec<f32> = estimate.iter().map(|&v| v * scale).collect();
        Some(crate::mlem::figures::host_figures(
            &volume,
            truth,
            region.as_deref(),
        ))
    }

    /// As [`Engine::set_truth`]; the figures of merit are computed on the
    /// host, in f64, from the whole estimate after each sub-iteration (equal
    /// to the device's f32 sums to rounding).
    pub fn set_truth(&mut self, truth: &[f32], region: Option<&[f32]>) -> Result<()> {
        ensure!(
            self.exchange.is_none(),
            "the figures of merit need the whole estimate, which no part of a problem spread \
             over processes holds: stitch the parts and compare the volume (vkem stitch)"
        );
        super::check_truth(truth, region, self.whole.lattice.len())?;
        self.truth = Some((truth.to_vec(), region.map(<[f32]>::to_vec)));
        Ok(())
    }
}

/// Where a reconstruction starts.
#[derive(Clone, Copy)]
enum Start<'a> {
    Constant(f32),
    Volume(&'a [f32]),
}

/// The scaled data of one reconstruction.
struct Data<'a> {
    measured: &'a [f32],
    background: Option<&'a [f32]>,
    scale: f32,
}

/// The slabs' statistics of one slot, added (the log-likelihood exactly,
/// so that any grouping of the slabs gives the same bits).
#[derive(Default)]
struct Statistics {
    log_likelihood: ExactSum,
    counts: SafetyCounts,
    zero_points: u64,
    skipped_rays: u64,
}

impl Statistics {
    fn add(&mut self, s: &SlotStatistics) {
        self.log_likelihood.add(s.log_likelihood[0]);
        let c = &s.counts[0];
        self.counts.empty_rays += c.empty_rays;
        self.counts.unexplained_rays += c.unexplained_rays;
        self.counts.capped_ratios += c.capped_ratios;
        self.counts.unseen_lattice_points += c.unseen_lattice_points;
        self.counts.negative_updates += c.negative_updates;
        self.zero_points += s.zero_points[0];
        self.skipped_rays += s.skipped_rays[0];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window(
        rows: Range<u32>,
        owned_rows: Range<u32>,
        slices: Range<u32>,
        owned: Range<u32>,
    ) -> SlabWindow {
        SlabWindow {
            rows,
            slices,
            owned_rows,
            owned_slices: owned,
        }
    }

    /// A window's rows and slices come out of the whole arrays and its own
    /// parts go back where they came from, and nowhere else.
    #[test]
    fn windows_cut_and_put_back_their_own_parts() {
        let (nu, nv, views) = (3u32, 7u32, 2usize);
        let whole: Vec<f32> = (0..(nu * nv) as usize * views).map(|i| i as f32).collect();
        let w = window(2..6, 3..5, 0..0, 0..0);
        let cut = rows_of(&whole, nu, nv, &w.rows);
        assert_eq!(cut.len(), (nu * 4) as usize * views);
        // View 1, window row 0 is whole row 2.
        assert_eq!(cut[(nu * 4) as usize], whole[(nu * nv + 2 * nu) as usize]);
        let mut back = vec![-1.0; whole.len()];
        put_rows(&mut back, &cut, nu, nv, &w, 4);
        for (i, (&b, &v)) in back.iter().zip(&whole).enumerate() {
            let row = (i as u32 / nu) % nv;
            let expected = if (3..5).contains(&row) { v } else { -1.0 };
            assert_eq!(b, expected, "index {i}");
        }
        let plane = 4;
        let volume: Vec<f32> = (0..plane * 9).map(|i| i as f32).collect();
        let w = window(0..0, 0..0, 2..7, 4..6);
        let cut = slices_of(&volume, plane, &w.slices);
        assert_eq!(cut, &volume[2 * plane..7 * plane]);
        let mut back = vec![-1.0; volume.len()];
        put_slices(&mut back, cut, plane, &w);
        for (i, (&b, &v)) in back.iter().zip(&volume).enumerate() {
            let expected = if (4..6).contains(&(i / plane)) {
                v
            } else {
                -1.0
            };
            assert_eq!(b, expected, "index {i}");
        }
    }
}
