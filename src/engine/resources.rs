//! The GPU resources of one problem, allocated, bound and initialised from
//! the one table ([`super::table::RESOURCES`]): the [`Resource`] enum is generated
//! from it, each row's [`Size`] rule gives its extent, its
//! [`ResourceKind`] its descriptor type, and its index its binding.

use super::limits;
use super::recording::{Dispatches, GatherForm, SubsetSensitivity};
use super::table::{Need, Per, ResourceKind, ResourceRow, Size, RESOURCES};
use crate::model::collimator::DetectorResponse;
use crate::model::geometry::Sampling;
use crate::model::kernel::Prefilter;
use crate::model::psf::PsfWeights;
use crate::vk::{
    BindingKind, Bound, Buffer, Commands, DescriptorSet, Device, Image3d, PipelineLayout,
};
use anyhow::{anyhow, ensure, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;
use std::sync::Arc;

include!(concat!(env!("OUT_DIR"), "/resources.rs"));

impl Resource {
    /// Its row of the table.
    pub fn row(self) -> &'static ResourceRow {
        &RESOURCES[self as usize]
    }

    /// Its binding in the shared descriptor set.
    pub fn binding(self) -> u32 {
        self as u32
    }

    /// Filled once from the host when the engine is built; no pass writes it.
    pub fn is_host_data(self) -> bool {
        self.row().size == Size::HostData
    }
}

/// The contents of a [`Size::HostData`] resource for a problem (a new
/// host-data row adds its case here; the table test checks there is one).
fn host_data(
    r: Resource,
    sampling: &Sampling,
    psf: Option<&PsfWeights>,
    response: Option<&DetectorResponse>,
) -> Option<Vec<u8>> {
    Some(match r {
        Resource::SamplingConstants => bytemuck::bytes_of(&sampling.constants).to_vec(),
        Resource::AngleTable => bytemuck::cast_slice(&sampling.angle_table).to_vec(),
        Resource::ChordTable => bytemuck::cast_slice(&sampling.chord_table).to_vec(),
        // One zero entry for a circular orbit (no pass reads it then).
        Resource::ViewTable => match &sampling.views {
            Some(views) => bytemuck::cast_slice(views).to_vec(),
            None => bytemuck::bytes_of(&crate::model::angles::ViewEntry::default()).to_vec(),
        },
        Resource::PrefilterFactors => {
            let dims = sampling.lattice.dims;
            let factors: Vec<[f32; 2]> = match sampling.kernel.prefilter() {
                Some(Prefilter::CubicSpline) => dims
                    .iter()
                    .flat_map(|&n| crate::model::kernel::prefilter_factors(n))
                    .collect(),
                Some(Prefilter::QuinticBox) => {
                    let (gamma, omega) = crate::model::kernel::quintic_prefilter_weights();
                    omega.iter().map(|&w| [gamma as f32, w as f32]).collect()
                }
                None => vec![[0.0; 2]],
            };
            bytemuck::cast_slice(&factors).to_vec()
        }
        // Radius 0 and no weights without a PSF (no pass reads it then).
        Resource::PsfWeights => {
            let words = psf.map_or_else(|| vec![0u32], PsfWeights::to_words);
            bytemuck::cast_slice(&words).to_vec()
        }
        // One plane and no kernels without a response (no pass reads them).
        Resource::CollimatorKernels => {
            let words = response.map_or_else(|| vec![1u32, 0, 0, 0], DetectorResponse::to_words);
            bytemuck::cast_slice(&words).to_vec()
        }
        _ => return None,
    })
}

/// What a resource's size rule resolves to for one problem.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Extent {
    /// A 3D image of r32f texels.
    Image([u32; 3]),
    /// A buffer of this many bytes.
    Buffer(u64),
}

impl Extent {
    /// Bytes of device memory.
    pub(crate) fn bytes(self) -> u64 {
        match self {
            Extent::Image(d) => 4 * d.iter().map(|&n| u64::from(n)).product::<u64>(),
            Extent::Buffer(b) => b,
        }
    }
}

/// What decides the extents of the resources of one engine.
pub(crate) struct Problem<'a> {
    pub sampling: &'a Sampling,
    pub dispatches: &'a Dispatches,
    pub slots: u32,
    pub figures_of_merit: bool,
    pub ray_factors: bool,
    pub background: bool,
    pub attenuation: bool,
    /// The image-space PSF's weights on the lattice, where there is one.
    pub psf: Option<&'a PsfWeights>,
    /// The collimator-detector response, where there is one.
    pub response: Option<&'a DetectorResponse>,
}

impl Problem<'_> {
    fn needs(&self, need: Need) -> bool {
        match need {
            Need::FiguresOfMerit => self.figures_of_merit,
            Need::FilteredVolume => self.sampling.kernel.prefiltered() || self.psf.is_some(),
            Need::Iterates => {
                self.sampling.kernel.prefilter() == Some(Prefilter::QuinticBox)
                    || self.psf.is_some()
            }
            Need::Collimator => self.response.is_some(),
            Need::BccPsf => {
                self.psf.is_some()
                    && self.sampling.lattice.kind == crate::model::lattice::LatticeKind::Bcc
            }
            Need::SliceBinnedGather => {
                matches!(self.dispatches.gather, GatherForm::SliceBinned { .. })
            }
            Need::RayFactors => self.ray_factors,
            Need::Background => self.background,
            Need::Attenuation => self.attenuation,
            Need::Prior => self.dispatches.prior,
        }
    }

    /// The extent of `r` by its row's rule.
    pub(crate) fn extent(&self, r: Resource) -> Extent {
        let c = &self.sampling.constants;
        let lattice = self.sampling.lattice.dims;
        match r.row().size {
            Size::HostData => Extent::Buffer(
                host_data(r, self.sampling, self.psf, self.response).map_or(0, |d| d.len() as u64),
            ),
            Size::Lattice => Extent::Image(lattice),
            Size::LatticeIf(need) => {
                Extent::Image(if self.needs(need) { lattice } else { [1, 1, 1] })
            }
            // Projection sets are images, so that no storage-buffer range limits them.
            Size::Projections => Extent::Image([c.nu, c.nv, c.n_angles]),
            Size::ProjectionsIf(need) => Extent::Image(if self.needs(need) {
                [c.nu, c.nv, c.n_angles]
            } else {
                [1, 1, 1]
            }),
            Size::SliceBinsIf(need) => Extent::Image(if self.needs(need) {
                [c.nu, c.nz, c.n_angles]
            } else {
                [1, 1, 1]
            }),
            Size::SubsetStack => Extent::Image(
                if self.dispatches.subset_sensitivity == SubsetSensitivity::Stored {
                    let s = self.dispatches.subsets.len() as u32;
                    [lattice[0], lattice[1], lattice[2] * s]
                } else {
                    [1, 1, 1]
                },
            ),
            Size::PlaneProjections => Extent::Image(match self.response {
                Some(r) => [c.nu, c.nv, c.n_angles * r.planes],
                None => [1, 1, 1],
            }),
            Size::PointsByAnglesIf(need) => Extent::Buffer(if self.needs(need) {
                4 * self.sampling.lattice.len() as u64 * u64::from(c.n_angles)
            } else {
                4
            }),
            // Four words per slice (its occupied rectangle).
            Size::Slices => Extent::Buffer(16 * u64::from(lattice[2])),
            Size::PerSlot { words, per } => {
                let d = self.dispatches;
                let units = match per {
                    Per::Slot => 1,
                    Per::CorrectionGroup => d.correction_groups(),
                    Per::MetricsGroup if self.figures_of_merit => d.metrics_groups(),
                    Per::MetricsGroup => 1,
                    Per::LatticeGroup => d.point_groups(),
                };
                Extent::Buffer(4 * u64::from(self.slots) * u64::from(units * words))
            }
        }
    }
}

/// How a row's buffer is used: host data is written once through its
/// mapping, the others are copied to and from.
fn buffer_usage(row: &ResourceRow) -> vk::BufferUsageFlags {
    match (row.kind, row.size) {
        (ResourceKind::UniformBuffer, _) => vk::BufferUsageFlags::UNIFORM_BUFFER,
        (_, Size::HostData) => vk::BufferUsageFlags::STORAGE_BUFFER,
        _ => {
            vk::BufferUsageFlags::STORAGE_BUFFER
                | vk::BufferUsageFlags::TRANSFER_SRC
                | vk::BufferUsageFlags::TRANSFER_DST
        }
    }
}

/// The device memory `row`'s resource of `extent` takes on `device` (its
/// memory requirements), without allocating it.
pub(crate) fn memory_bytes(device: &Device, row: &ResourceRow, extent: Extent) -> Result<u64> {
    match extent {
        Extent::Image(dims) => Image3d::memory_bytes(device, dims),
        Extent::Buffer(bytes) => Buffer::memory_bytes(device, bytes, buffer_usage(row)),
    }
}

/// One allocated resource.
enum Allocation {
    Buffer(Buffer),
    Image(Image3d),
}

/// Every resource of an engine, in binding order, with the descriptor set
/// that binds them all.
pub(crate) struct Resources {
    items: Vec<Allocation>,
    pub(crate) layout: PipelineLayout,
    pub(crate) set: DescriptorSet,
}

fn binding_kind(kind: ResourceKind) -> BindingKind {
    match kind {
        ResourceKind::UniformBuffer => BindingKind::Uniform,
        ResourceKind::StorageBuffer => BindingKind::Storage,
        ResourceKind::StorageImage => BindingKind::StorageImage,
    }
}

impl Resources {
    /// Allocates every row's resource for `problem`, fills the host data,
    /// builds the descriptor-set and pipeline layouts (with `push_bytes` of
    /// push constants) and binds everything.
    ///
    /// `host_volume`, when given, is the host application's image for the
    /// volume (see [`super::Engine::with_host_volume`] for what it must be).
    pub(crate) fn new(
        device: &Arc<Device>,
        problem: &Problem,
        push_bytes: u32,
        host_volume: Option<vk::Image>,
    ) -> Result<Self> {
        let mut items = Vec::with_capacity(RESOURCES.len());
        for r in Resource::ALL {
            let row = r.row();
            let item = match (row.kind, problem.extent(r)) {
                (ResourceKind::StorageImage, Extent::Image(dims))
                    if r == Resource::Volume && host_volume.is_some() =>
                {
                    let raw = host_volume.expect("checked");
                    // SAFETY: Engine::with_host_volume's contract.
                    Allocation::Image(unsafe { Image3d::borrowed(device, row.label, raw, dims)? })
                }
                (ResourceKind::StorageImage, Extent::Image(dims)) => {
                    Allocation::Image(Image3d::new(device, row.label, dims)?)
                }
                (_, Extent::Buffer(bytes)) if row.size == Size::HostData => {
                    let usage = buffer_usage(row);
                    let data = host_data(r, problem.sampling, problem.psf, problem.response)
                        .ok_or_else(|| {
                            anyhow!("table row {}: host data without contents", row.name)
                        })?;
                    debug_assert_eq!(data.len() as u64, bytes);
                    Allocation::Buffer(Buffer::with_data(device, row.label, &data, usage)?)
                }
                (ResourceKind::StorageBuffer, Extent::Buffer(bytes)) => {
                    let usage = buffer_usage(row);
                    Allocation::Buffer(Buffer::new(
                        device,
                        row.label,
                        bytes,
                        usage,
                        MemoryLocation::GpuOnly,
                    )?)
                }
                (kind, extent) => unreachable!(
                    "table row {}: a {kind:?} cannot have the extent {extent:?}",
                    row.name
                ),
            };
            items.push(item);
        }
        let kinds: Vec<BindingKind> = RESOURCES.iter().map(|r| binding_kind(r.kind)).collect();
        let layout = PipelineLayout::new(device, &kinds, push_bytes)?;
        let bound: Vec<Bound> = items
            .iter()
            .map(|item| match item {
                Allocation::Buffer(b) => Bound::Buffer(b),
                Allocation::Image(i) => Bound::Image(i),
            })
            .collect();
        let set = DescriptorSet::new(device, &layout, &bound)?;
        Ok(Resources { items, layout, set })
    }

    pub(crate) fn image(&self, r: Resource) -> Option<&Image3d> {
        match &self.items[r as usize] {
            Allocation::Image(i) => Some(i),
            Allocation::Buffer(_) => None,
        }
    }

    pub(crate) fn buffer(&self, r: Resource) -> Option<&Buffer> {
        match &self.items[r as usize] {
            Allocation::Buffer(b) => Some(b),
            Allocation::Image(_) => None,
        }
    }

    /// A host-data buffer, to rewrite between submits (a slab's constants).
    pub(crate) fn host_buffer_mut(&mut self, r: Resource) -> Option<&mut Buffer> {
        match &mut self.items[r as usize] {
            Allocation::Buffer(b) if r.is_host_data() => Some(b),
            _ => None,
        }
    }

    /// The resource's size in 4-byte values.
    pub(crate) fn len(&self, r: Resource) -> usize {
        match &self.items[r as usize] {
            Allocation::Image(i) => i.texel_count(),
            Allocation::Buffer(b) => (b.size / 4) as usize,
        }
    }

    /// Moves every image to GENERAL layout once; they stay there.
    pub(crate) fn initialise_images(&self, device: &Device, commands: &mut Commands) -> Result<()> {
        let cmd = commands.begin()?;
        let barriers: Vec<_> = self
            .items
            .iter()
            .filter_map(|item| match item {
                // A host's image is in GENERAL already, holding its data.
                Allocation::Image(img) if !img.borrowed => Some(img),
                _ => None,
            })
            .map(|img| {
                img.to_general(
                    vk::ImageLayout::UNDEFINED,
                    vk::AccessFlags::empty(),
                    vk::AccessFlags::MEMORY_READ | vk::AccessFlags::MEMORY_WRITE,
                )
            })
            .collect();
        // SAFETY: `cmd` is recording; the images are live and unused.
        unsafe {
            device.raw.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::TOP_OF_PIPE,
                vk::PipelineStageFlags::ALL_COMMANDS,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &barriers,
            );
        }
        commands.submit_and_wait("image initialisation")
    }
}

/// Checks a problem against the device's limits before anything is allocated.
pub(crate) fn check_limits(device: &Device, problem: &Problem) -> Result<()> {
    let sampling = problem.sampling;
    let l = &device.info.limits;
    let dims = sampling.lattice.dims;
    let max3d = l.max_image_dimension3_d;
    for (axis, n) in ["x", "y", "z"].iter().zip(dims) {
        ensure!(
            n <= max3d,
            "lattice storage {dims:?}: {n} texels along {axis} exceeds the device's \
             maxImageDimension3D = {max3d}"
        );
    }
    let g = &sampling.geometry;
    for (what, n) in [
        ("Nu", g.nu),
        ("Nv", g.nv),
        ("angles", g.angles.len() as u32),
    ] {
        ensure!(
            n <= max3d,
            "the projection set is stored as a 3D image of Nu x Nv x angles = {} x {} x {}: \
             {what} = {n} exceeds the device's maxImageDimension3D = {max3d}",
            g.nu,
            g.nv,
            g.angles.len()
        );
    }
    if let Some(r) = problem.response {
        let depth = u64::from(r.planes) * g.angles.len() as u64;
        ensure!(
            depth <= u64::from(max3d),
            "the collimator response's {} depth planes of {} angles are stored as {depth} \
             layers of a 3D image, beyond the device's maxImageDimension3D = {max3d}: use fewer \
             angles or a response that grows more slowly with depth",
            r.planes,
            g.angles.len()
        );
    }
    ensure!(
        sampling.geometry.len() < u32::MAX as usize,
        "projection set of {} values exceeds 2^32 - 1",
        sampling.geometry.len()
    );
    let counts = l.max_compute_work_group_count;
    let m = sampling.geometry.angles.len() as u32;
    ensure!(
        m <= counts[2],
        "{m} angles exceed the device's maxComputeWorkGroupCount[2] = {}",
        counts[2]
    );
    // A single gather angle or forward ray beyond lavapipe's loop limit
    // would come out silently short: refuse it there.
    if device.info.name.contains("llvmpipe") {
        // The bound of the gather this problem runs (the column forms are
        // chosen only within the budget, so they never refuse).
        let gather = match problem.dispatches.gather {
            GatherForm::SliceBinned { .. } => {
                let (binned, bins) = limits::binned_iterations_per_angle(sampling);
                binned.max(bins)
            }
            GatherForm::BccColumns { .. } => limits::bcc_column_iterations_per_angle(sampling),
            GatherForm::PerPoint => limits::gather_iterations_per_angle(sampling),
        };
        let forward = limits::forward_iterations(sampling);
        ensure!(
            gather <= 65_535 && forward <= 65_535,
            "on lavapipe one shader invocation stops after 65535 loop iterations, and this \
             problem needs up to {} (a basis function's footprint of one angle: {gather}; one \
             pixel's rays: {forward}); use a larger step, fewer rays per pixel or a coarser \
             detector, or a GPU",
            gather.max(forward)
        );
    }
    if problem.attenuation {
        // One storage buffer holds every angle's transmission.
        let bytes = problem.extent(Resource::Transmission).bytes();
        let range = u64::from(l.max_storage_buffer_range);
        ensure!(
            bytes <= range,
            "attenuation: the transmission table of {} lattice points x {m} angles is {bytes} \
             bytes, beyond the device's maxStorageBufferRange = {range}; use fewer angles or a \
             coarser lattice",
            sampling.lattice.len()
        );
    }
    // The heap, the budget and every allocation's limits: the memory plan
    // (plan.rs) checks them next, naming the resources.
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_is_a_resource_in_binding_order() {
        assert_eq!(Resource::ALL.len(), RESOURCES.len());
        for (i, r) in Resource::ALL.iter().enumerate() {
            assert_eq!(r.binding() as usize, i);
            assert_eq!(format!("{r:?}"), r.row().name);
        }
    }

    #[test]
    fn every_host_data_row_has_contents_and_nothing_else_does() {
        use crate::model::geometry::{ParallelBeam, Sampling};
        use crate::model::lattice::{Lattice, LatticeKind};
        let lattice = Lattice::centred(LatticeKind::Cc, [4, 4, 4], 0.5).unwrap();
        let geometry = ParallelBeam {
            angles: ParallelBeam::full_circle(3),
            nu: 4,
            nv: 4,
            pixel_size: [0.5, 0.5],
            center_offset: [0.0, 0.0],
        };
        let sampling = Sampling::new(geometry, lattice, 0.25).unwrap();
        for r in Resource::ALL {
            assert_eq!(
                host_data(r, &sampling, None, None).is_some(),
                r.is_host_data(),
                "{r:?}"
            );
        }
    }

    #[test]
    fn host_data_is_buffers_and_images_follow_the_lattice_or_the_data() {
        for row in RESOURCES {
            match row.size {
                Size::HostData
                | Size::PerSlot { .. }
                | Size::Slices
                | Size::PointsByAnglesIf(_) => {
                    assert_ne!(row.kind, ResourceKind::StorageImage, "{}", row.name)
                }
                _ => assert_eq!(row.kind, ResourceKind::StorageImage, "{}", row.name),
            }
        }
    }
}
