//! Buffers and 3D images with their gpu-allocator memory.

use super::Device;
use anyhow::{anyhow, Context as _, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;
use std::sync::Arc;

fn allocate(
    device: &Device,
    name: &str,
    requirements: vk::MemoryRequirements,
    location: MemoryLocation,
    linear: bool,
) -> Result<Allocation> {
    let allocation = device
        .allocator()
        .allocate(&AllocationCreateDesc {
            name,
            requirements,
            location,
            linear,
            allocation_scheme: AllocationScheme::GpuAllocatorManaged,
        })
        .map_err(|e| {
            anyhow!(
                "cannot allocate {} bytes for {name} on {:?}: {e}; try a smaller volume or projection set",
                requirements.size,
                device.info.name
            )
        })?;
    device.count_allocation(allocation.size());
    Ok(allocation)
}

/// Gives `allocation` back to the device's allocator.
fn free(device: &Device, allocation: Allocation) {
    device.count_free(allocation.size());
    let _ = device.allocator().free(allocation);
}

/// A buffer and its memory.
pub struct Buffer {
    device: Arc<Device>,
    pub(crate) raw: vk::Buffer,
    allocation: Option<Allocation>,
    pub size: u64,
}

impl Buffer {
    /// The device memory a buffer of `size` bytes and `usage` takes (its
    /// memory requirements), found without allocating any: the buffer is
    /// created, asked and destroyed.
    pub fn memory_bytes(device: &Device, size: u64, usage: vk::BufferUsageFlags) -> Result<u64> {
        let info = vk::BufferCreateInfo::default()
            .size(size.max(4))
            .usage(usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: valid create info on a live device.
        let raw = unsafe { device.raw.create_buffer(&info, None) }
            .with_context(|| format!("vkCreateBuffer failed for a buffer of {size} bytes"))?;
        // SAFETY: `raw` was just created from this device, has no memory
        // bound and is used by nothing.
        let bytes = unsafe {
            let r = device.raw.get_buffer_memory_requirements(raw);
            device.raw.destroy_buffer(raw, None);
            r.size
        };
        Ok(bytes)
    }

    /// Creates a buffer of `size` bytes in `location`.
    pub fn new(
        device: &Arc<Device>,
        name: &str,
        size: u64,
        usage: vk::BufferUsageFlags,
        location: MemoryLocation,
    ) -> Result<Buffer> {
        let size = size.max(4);
        let info = vk::BufferCreateInfo::default()
            .size(size)
            .usage(usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: valid create info on a live device.
        let raw = unsafe { device.raw.create_buffer(&info, None) }
            .with_context(|| format!("vkCreateBuffer failed for {name} ({size} bytes)"))?;
        // SAFETY: `raw` was just created from this device.
        let requirements = unsafe { device.raw.get_buffer_memory_requirements(raw) };
        let allocation = match allocate(device, name, requirements, location, true) {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: the buffer is unused and unbound.
                unsafe { device.raw.destroy_buffer(raw, None) };
                return Err(e);
            }
        };
        let buffer = Buffer {
            device: device.clone(),
            raw,
            allocation: Some(allocation),
            size,
        };
        let a = buffer.allocation.as_ref().expect("just set");
        // SAFETY: memory is fresh, large enough and of a type the buffer accepts.
        unsafe { device.raw.bind_buffer_memory(raw, a.memory(), a.offset()) }
            .with_context(|| format!("vkBindBufferMemory failed for {name}"))?;
        Ok(buffer)
    }

    /// A host-visible buffer initialised with `data`.
    pub fn with_data(
        device: &Arc<Device>,
        name: &str,
        data: &[u8],
        usage: vk::BufferUsageFlags,
    ) -> Result<Buffer> {
        let mut b = Buffer::new(
            device,
            name,
            data.len() as u64,
            usage,
            MemoryLocation::CpuToGpu,
        )?;
        b.write(data)?;
        Ok(b)
    }

    /// Copies `data` into a host-visible buffer.
    pub fn write(&mut self, data: &[u8]) -> Result<()> {
        let slice = self
            .allocation
            .as_mut()
            .and_then(|a| a.mapped_slice_mut())
            .ok_or_else(|| anyhow!("buffer is not host-visible"))?;
        slice[..data.len()].copy_from_slice(data);
        Ok(())
    }

    /// Reads from a host-visible buffer.
    pub fn read(&self) -> Result<&[u8]> {
        self.allocation
            .as_ref()
            .and_then(|a| a.mapped_slice())
            .map(|s| &s[..self.size as usize])
            .ok_or_else(|| anyhow!("buffer is not host-visible"))
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        // SAFETY: the owner waits for the GPU before dropping resources in use;
        // memory is freed after the buffer that used it is destroyed.
        unsafe { self.device.raw.destroy_buffer(self.raw, None) };
        if let Some(a) = self.allocation.take() {
            free(&self.device, a);
        }
    }
}

/// A 3D R32_SFLOAT storage image (one lattice's values), kept in GENERAL layout.
pub struct Image3d {
    device: Arc<Device>,
    pub(crate) raw: vk::Image,
    pub(crate) view: vk::ImageView,
    allocation: Option<Allocation>,
    pub extent: [u32; 3],
    /// A host application's image ([`Image3d::borrowed`]): vkem destroys
    /// only its view, and never changes its layout.
    pub(crate) borrowed: bool,
}

impl Image3d {
    fn create_info(extent: [u32; 3]) -> vk::ImageCreateInfo<'static> {
        vk::ImageCreateInfo::default()
            .image_type(vk::ImageType::TYPE_3D)
            .format(vk::Format::R32_SFLOAT)
            .extent(vk::Extent3D {
                width: extent[0],
                height: extent[1],
                depth: extent[2],
            })
            .mip_levels(1)
            .array_layers(1)
            .samples(vk::SampleCountFlags::TYPE_1)
            .tiling(vk::ImageTiling::OPTIMAL)
            .usage(
                vk::ImageUsageFlags::STORAGE
                    | vk::ImageUsageFlags::TRANSFER_SRC
                    | vk::ImageUsageFlags::TRANSFER_DST,
            )
            .sharing_mode(vk::SharingMode::EXCLUSIVE)
            .initial_layout(vk::ImageLayout::UNDEFINED)
    }

    /// The device memory an image of `extent` takes (its memory
    /// requirements: drivers pad rows and slices), found without
    /// allocating any: the image is created, asked and destroyed.
    pub fn memory_bytes(device: &Device, extent: [u32; 3]) -> Result<u64> {
        let info = Self::create_info(extent);
        // SAFETY: valid create info; the caller checked the extent against
        // the device's limits.
        let raw = unsafe { device.raw.create_image(&info, None) }
            .with_context(|| format!("vkCreateImage failed for an image of {extent:?}"))?;
        // SAFETY: `raw` was just created from this device, has no memory
        // bound and is used by nothing.
        let bytes = unsafe {
            let r = device.raw.get_image_memory_requirements(raw);
            device.raw.destroy_image(raw, None);
            r.size
        };
        Ok(bytes)
    }

    /// Creates the image (layout UNDEFINED: the first use transitions it).
    pub fn new(device: &Arc<Device>, name: &str, extent: [u32; 3]) -> Result<Image3d> {
        let info = Self::create_info(extent);
        // SAFETY: valid create info; limits were checked by the caller.
        let raw = unsafe { device.raw.create_image(&info, None) }
            .with_context(|| format!("vkCreateImage failed for {name} {extent:?}"))?;
        // SAFETY: `raw` was just created from this device.
        let requirements = unsafe { device.raw.get_image_memory_requirements(raw) };
        let allocation = match allocate(device, name, requirements, MemoryLocation::GpuOnly, false)
        {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: unused, unbound image.
                unsafe { device.raw.destroy_image(raw, None) };
                return Err(e);
            }
        };
        let mut image = Image3d {
            device: device.clone(),
            raw,
            view: vk::ImageView::null(),
            allocation: Some(allocation),
            extent,
            borrowed: false,
        };
        let a = image.allocation.as_ref().expect("just set");
        // SAFETY: fresh memory of a type the image accepts.
        unsafe { device.raw.bind_image_memory(raw, a.memory(), a.offset()) }
            .with_context(|| format!("vkBindImageMemory failed for {name}"))?;
        let view_info = vk::ImageViewCreateInfo::default()
            .image(raw)
            .view_type(vk::ImageViewType::TYPE_3D)
            .format(vk::Format::R32_SFLOAT)
            .subresource_range(Self::range());
        // SAFETY: the image is bound and the view matches its format and type.
        image.view = unsafe { device.raw.create_image_view(&view_info, None) }
            .with_context(|| format!("vkCreateImageView failed for {name}"))?;
        Ok(image)
    }

    /// Wraps an image the host application created, with a view of its
    /// own; vkem destroys the view only.
    ///
    /// # Safety
    /// `raw` is a live image of `device`: 3D, `R32_SFLOAT`, of `extent`,
    /// one mip level and layer, one sample, usage including `STORAGE`,
    /// `TRANSFER_SRC` and `TRANSFER_DST`, exclusive to vkem's queue family,
    /// bound to memory, in layout `GENERAL` whenever vkem's work on it
    /// runs, and it outlives the returned value.
    pub unsafe fn borrowed(
        device: &Arc<Device>,
        name: &str,
        raw: vk::Image,
        extent: [u32; 3],
    ) -> Result<Image3d> {
        let view_info = vk::ImageViewCreateInfo::default()
            .image(raw)
            .view_type(vk::ImageViewType::TYPE_3D)
            .format(vk::Format::R32_SFLOAT)
            .subresource_range(Self::range());
        // SAFETY: the caller's contract: a bound 3D R32_SFLOAT image.
        let view = unsafe { device.raw.create_image_view(&view_info, None) }
            .with_context(|| format!("vkCreateImageView failed for the host's {name}"))?;
        Ok(Image3d {
            device: device.clone(),
            raw,
            view,
            allocation: None,
            extent,
            borrowed: true,
        })
    }

    /// The whole image.
    pub(crate) fn range() -> vk::ImageSubresourceRange {
        vk::ImageSubresourceRange {
            aspect_mask: vk::ImageAspectFlags::COLOR,
            base_mip_level: 0,
            level_count: 1,
            base_array_layer: 0,
            layer_count: 1,
        }
    }

    /// A barrier on the whole image into GENERAL, the layout vkem keeps its
    /// images in, from `old` (UNDEFINED the first time, else GENERAL),
    /// ordering the accesses `src` before `dst`.
    pub(crate) fn to_general(
        &self,
        old: vk::ImageLayout,
        src: vk::AccessFlags,
        dst: vk::AccessFlags,
    ) -> vk::ImageMemoryBarrier<'static> {
        vk::ImageMemoryBarrier::default()
            .src_access_mask(src)
            .dst_access_mask(dst)
            .old_layout(old)
            .new_layout(vk::ImageLayout::GENERAL)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(self.raw)
            .subresource_range(Image3d::range())
    }

    /// Number of texels.
    pub fn texel_count(&self) -> usize {
        self.extent.iter().map(|&n| n as usize).product()
    }

    /// Region covering the whole image for buffer copies.
    pub(crate) fn copy_region(&self) -> vk::BufferImageCopy {
        vk::BufferImageCopy {
            buffer_offset: 0,
            buffer_row_length: 0,
            buffer_image_height: 0,
            image_subresource: vk::ImageSubresourceLayers {
                aspect_mask: vk::ImageAspectFlags::COLOR,
                mip_level: 0,
                base_array_layer: 0,
                layer_count: 1,
            },
            image_offset: vk::Offset3D::default(),
            image_extent: vk::Extent3D {
                width: self.extent[0],
                height: self.extent[1],
                depth: self.extent[2],
            },
        }
    }
}

impl Drop for Image3d {
    fn drop(&mut self) {
        // SAFETY: no pending GPU use (owners wait first); view before image,
        // image before its memory.
        unsafe {
            if self.view != vk::ImageView::null() {
                self.device.raw.destroy_image_view(self.view, None);
            }
            if !self.borrowed {
                self.device.raw.destroy_image(self.raw, None);
            }
        }
        if let Some(a) = self.allocation.take() {
            free(&self.device, a);
        }
    }
}
