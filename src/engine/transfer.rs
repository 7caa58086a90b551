//! Uploads into and downloads from the engine's resources, through staging
//! buffers, each in a submit of its own.

use super::table::Size;
use super::{Engine, Resource};
use crate::vk::Buffer;
use anyhow::{ensure, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;

impl Engine {
    /// A full barrier between transfers and compute work in a helper submit.
    pub(super) fn full_barrier(&self, cmd: vk::CommandBuffer) {
        let b = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::MEMORY_WRITE)
            .dst_access_mask(vk::AccessFlags::MEMORY_READ | vk::AccessFlags::MEMORY_WRITE)];
        // SAFETY: `cmd` is recording.
        unsafe {
            self.device.raw.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::ALL_COMMANDS,
                vk::PipelineStageFlags::ALL_COMMANDS,
                vk::DependencyFlags::empty(),
                &b,
                &[],
                &[],
            )
        };
    }

    /// With ordered subsets, a projection-sized resource's angle blocks in
    /// the engine's order (`to_engine`) or back in the acquisition's;
    /// `None` where nothing moves (any other resource, or MLEM).
    fn reorder(&self, r: Resource, values: &[f32], to_engine: bool) -> Option<Vec<f32>> {
        let order = self.angle_order.as_ref()?;
        if !matches!(r.row().size, Size::Projections | Size::ProjectionsIf(_)) {
            return None;
        }
        let view = self.sampling.geometry.pixels_per_view();
        let mut out = vec![0.0; values.len()];
        for (position, &angle) in order.iter().enumerate() {
            let (from, to) = if to_engine {
                (angle, position)
            } else {
                (position, angle)
            };
            out[to * view..(to + 1) * view]
                .copy_from_slice(&values[from * view..(from + 1) * view]);
        }
        Some(out)
    }

    /// Uploads f32 values into an image or buffer resource (projections
    /// in the acquisition's angle order).
    pub fn upload(&mut self, r: Resource, values: &[f32]) -> Result<()> {
        let expected = self.resources.len(r);
        ensure!(
            values.len() == expected,
            "{r:?}: {} values given, {expected} expected",
            values.len()
        );
        let reordered = self.reorder(r, values, true);
        let values = reordered.as_deref().unwrap_or(values);
        self.write_words(r, bytemuck::cast_slice(values))?;
        if r == Resource::Sensitivity {
            self.sensitivity_ready = true;
        }
        if r == Resource::Volume {
            // Where the volume is non-zero (the update keeps this up to
            // date on the device).
            let bounds = slice_bounds(values, self.sampling.lattice.dims);
            self.write_words(Resource::SliceOccupancy, &bounds)?;
        }
        Ok(())
    }

    /// Copies 4-byte words into an image or buffer resource, as they are.
    pub(super) fn write_words(&mut self, r: Resource, words: &[u32]) -> Result<()> {
        debug_assert_eq!(words.len(), self.resources.len(r));
        let staging = Buffer::with_data(
            &self.device,
            "upload staging",
            bytemuck::cast_slice(words),
            vk::BufferUsageFlags::TRANSFER_SRC,
        )?;
        let cmd = self.commands.begin()?;
        self.full_barrier(cmd);
        // SAFETY: `cmd` is recording; source and destination are live and
        // large enough; images are in GENERAL layout.
        unsafe {
            if let Some(img) = self.resources.image(r) {
                self.device.raw.cmd_copy_buffer_to_image(
                    cmd,
                    staging.raw,
                    img.raw,
                    vk::ImageLayout::GENERAL,
                    &[img.copy_region()],
                );
            } else if let Some(buf) = self.resources.buffer(r) {
                let region = vk::BufferCopy {
                    src_offset: 0,
                    dst_offset: 0,
                    size: (words.len() * 4) as u64,
                };
                self.device
                    .raw
                    .cmd_copy_buffer(cmd, staging.raw, buf.raw, &[region]);
            }
        }
        self.full_barrier(cmd);
        self.commands.submit_and_wait("upload")?;
        Ok(())
    }

    /// Downloads an image or buffer resource as f32 values (projections in
    /// the acquisition's angle order).
    pub fn download(&mut self, r: Resource) -> Result<Vec<f32>> {
        let values = self.download_as(r)?;
        Ok(self.reorder(r, &values, false).unwrap_or(values))
    }

    /// Downloads a resource as 4-byte values of type `T`.
    pub(super) fn download_as<T: bytemuck::Pod>(&mut self, r: Resource) -> Result<Vec<T>> {
        let n = self.resources.len(r);
        let staging = Buffer::new(
            &self.device,
            "download staging",
            (n * 4) as u64,
            vk::BufferUsageFlags::TRANSFER_DST,
            MemoryLocation::GpuToCpu,
        )?;
        let cmd = self.commands.begin()?;
        self.full_barrier(cmd);
        // SAFETY: as in `upload`, in the other direction.
        unsafe {
            if let Some(img) = self.resources.image(r) {
                self.device.raw.cmd_copy_image_to_buffer(
                    cmd,
                    img.raw,
                    vk::ImageLayout::GENERAL,
                    staging.raw,
                    &[img.copy_region()],
                );
            } else if let Some(buf) = self.resources.buffer(r) {
                let region = vk::BufferCopy {
                    src_offset: 0,
                    dst_offset: 0,
                    size: (n * 4) as u64,
                };
                self.device
                    .raw
                    .cmd_copy_buffer(cmd, buf.raw, staging.raw, &[region]);
            }
        }
        self.full_barrier(cmd);
        self.commands.submit_and_wait("download")?;
        let bytes = staging.read()?;
        Ok(bytemuck::pod_collect_to_vec(&bytes[..n * 4]))
    }
}

/// The slice occupancy of `values` (a lattice of `dims`, x fastest):
/// per storage slice, the bounding rectangle of its non-zero points
/// encoded as glsl/include/occupancy.glsl reads it (nx - x_min, x_max + 1,
/// ny - y_min, y_max + 1; all 0 for a slice of zeros).
pub fn slice_bounds(values: &[f32], dims: [u32; 3]) -> Vec<u32> {
    let [nx, ny, _] = dims;
    let mut bounds = Vec::with_capacity(4 * dims[2] as usize);
    for slice in values.chunks((nx * ny) as usize) {
        let mut b = [0u32; 4];
        for (i, _) in slice.iter().enumerate().filter(|(_, &v)| v != 0.0) {
            let (x, y) = ((i as u32) % nx, (i as u32) / nx);
            b = [
                b[0].max(nx - x),
                b[1].max(x + 1),
                b[2].max(ny - y),
                b[3].max(y + 1),
            ];
        }
        bounds.extend_from_slice(&b);
    }
    bounds
}

/// Every slice occupied, whole: what a forward projection of whatever the
/// volume image holds may assume.
pub fn every_slice_occupied(dims: [u32; 3]) -> Vec<u32> {
    let [nx, ny, nz] = dims;
    [1, nx, 1, ny].repeat(nz as usize)
}
