//! Descriptor set layout, pipeline layout, compute pipelines and descriptor sets.

use super::{Buffer, Device, Image3d};
use anyhow::{Context as _, Result};
use ash::vk;
use std::sync::Arc;

/// One binding of the shared set.
#[derive(Clone, Copy, Debug)]
pub enum BindingKind {
    Uniform,
    Storage,
    StorageImage,
}

impl BindingKind {
    fn descriptor_type(self) -> vk::DescriptorType {
        match self {
            BindingKind::Uniform => vk::DescriptorType::UNIFORM_BUFFER,
            BindingKind::Storage => vk::DescriptorType::STORAGE_BUFFER,
            BindingKind::StorageImage => vk::DescriptorType::STORAGE_IMAGE,
        }
    }
}

/// A descriptor set layout with a push-constant range, and the pipeline
/// layout built from them.
pub struct PipelineLayout {
    device: Arc<Device>,
    pub(crate) set_layout: vk::DescriptorSetLayout,
    pub(crate) raw: vk::PipelineLayout,
    bindings: Vec<BindingKind>,
}

impl PipelineLayout {
    /// Bindings `0..kinds.len()` visible to compute, plus `push_bytes` of push constants.
    pub fn new(device: &Arc<Device>, kinds: &[BindingKind], push_bytes: u32) -> Result<Self> {
        let bindings: Vec<_> = kinds
            .iter()
            .enumerate()
            .map(|(i, k)| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(i as u32)
                    .descriptor_type(k.descriptor_type())
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let info = vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings);
        // SAFETY: valid create info on a live device.
        let set_layout = unsafe { device.raw.create_descriptor_set_layout(&info, None) }
            .context("vkCreateDescriptorSetLayout failed")?;
        let ranges = [vk::PushConstantRange {
            stage_flags: vk::ShaderStageFlags::COMPUTE,
            offset: 0,
            size: push_bytes,
        }];
        let layouts = [set_layout];
        let info = vk::PipelineLayoutCreateInfo::default()
            .set_layouts(&layouts)
            .push_constant_ranges(&ranges);
        // SAFETY: `set_layout` is live; arrays outlive the call.
        let raw = match unsafe { device.raw.create_pipeline_layout(&info, None) } {
            Ok(r) => r,
            Err(e) => {
                // SAFETY: not used by anything yet.
                unsafe { device.raw.destroy_descriptor_set_layout(set_layout, None) };
                return Err(e).context("vkCreatePipelineLayout failed");
            }
        };
        Ok(PipelineLayout {
            device: device.clone(),
            set_layout,
            raw,
            bindings: kinds.to_vec(),
        })
    }
}

impl Drop for PipelineLayout {
    fn drop(&mut self) {
        // SAFETY: pipelines and sets using the layout hold no reference past
        // their own drop, which their owners order before this one.
        unsafe {
            self.device.raw.destroy_pipeline_layout(self.raw, None);
            self.device
                .raw
                .destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}

/// A compute pipeline made from one SPIR-V variant.
pub struct ComputePipeline {
    device: Arc<Device>,
    pub(crate) raw: vk::Pipeline,
}

impl ComputePipeline {
    /// Builds the pipeline; `specialisation` lists (constant_id, 4-byte value).
    pub fn new(
        device: &Arc<Device>,
        layout: &PipelineLayout,
        name: &'static str,
        spirv: &[u8],
        specialisation: &[(u32, [u8; 4])],
    ) -> Result<Self> {
        let code = ash::util::read_spv(&mut std::io::Cursor::new(spirv))
            .with_context(|| format!("shader {name}: invalid SPIR-V"))?;
        let info = vk::ShaderModuleCreateInfo::default().code(&code);
        // SAFETY: `code` is SPIR-V produced by build.rs.
        let module = unsafe { device.raw.create_shader_module(&info, None) }
            .with_context(|| format!("vkCreateShaderModule failed for {name}"))?;
        let entries: Vec<_> = specialisation
            .iter()
            .enumerate()
            .map(|(i, (id, _))| vk::SpecializationMapEntry {
                constant_id: *id,
                offset: 4 * i as u32,
                size: 4,
            })
            .collect();
        let data: Vec<u8> = specialisation.iter().flat_map(|(_, v)| *v).collect();
        let spec = vk::SpecializationInfo::default()
            .map_entries(&entries)
            .data(&data);
        let stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(module)
            .name(c"main")
            .specialization_info(&spec);
        let info = [vk::ComputePipelineCreateInfo::default()
            .stage(stage)
            .layout(layout.raw)];
        // SAFETY: module and layout are live; arrays outlive the call.
        let result = unsafe {
            device
                .raw
                .create_compute_pipelines(device.pipeline_cache, &info, None)
        };
        // SAFETY: a module may be destroyed once its pipelines exist.
        unsafe { device.raw.destroy_shader_module(module, None) };
        let raw = result
            .map_err(|(_, e)| e)
            .with_context(|| {
                format!("pipeline creation failed for shader {name}; the driver may not support it, try another --device")
            })?[0];
        Ok(ComputePipeline {
            device: device.clone(),
            raw,
        })
    }
}

impl Drop for ComputePipeline {
    fn drop(&mut self) {
        // SAFETY: owners wait for the GPU before dropping pipelines.
        unsafe { self.device.raw.destroy_pipeline(self.raw, None) };
    }
}

/// What one binding of a descriptor set points at.
pub enum Bound<'a> {
    Buffer(&'a Buffer),
    Image(&'a Image3d),
}

/// A pool holding exactly one descriptor set of a layout.
pub struct DescriptorSet {
    device: Arc<Device>,
    pool: vk::DescriptorPool,
    pub(crate) raw: vk::DescriptorSet,
}

impl DescriptorSet {
    /// Allocates the set and writes every binding.
    pub fn new(device: &Arc<Device>, layout: &PipelineLayout, bound: &[Bound]) -> Result<Self> {
        assert_eq!(
            bound.len(),
            layout.bindings.len(),
            "one resource per binding"
        );
        let mut sizes: Vec<vk::DescriptorPoolSize> = Vec::new();
        for kind in &layout.bindings {
            let ty = kind.descriptor_type();
            match sizes.iter_mut().find(|s| s.ty == ty) {
                Some(s) => s.descriptor_count += 1,
                None => sizes.push(vk::DescriptorPoolSize {
                    ty,
                    descriptor_count: 1,
                }),
            }
        }
        let info = vk::DescriptorPoolCreateInfo::default()
            .max_sets(1)
            .pool_sizes(&sizes);
        // SAFETY: valid create info.
        let pool = unsafe { device.raw.create_descriptor_pool(&info, None) }
            .context("vkCreateDescriptorPool failed")?;
        let mut set = DescriptorSet {
            device: device.clone(),
            pool,
            raw: vk::DescriptorSet::null(),
        };
        let layouts = [layout.set_layout];
        let info = vk::DescriptorSetAllocateInfo::default()
            .descriptor_pool(pool)
            .set_layouts(&layouts);
        // SAFETY: the pool was sized for exactly this layout.
        set.raw = unsafe { device.raw.allocate_descriptor_sets(&info) }
            .context("vkAllocateDescriptorSets failed")?[0];

        let buffer_infos: Vec<[vk::DescriptorBufferInfo; 1]> = bound
            .iter()
            .map(|b| match b {
                Bound::Buffer(buf) => [vk::DescriptorBufferInfo {
                    buffer: buf.raw,
                    offset: 0,
                    range: vk::WHOLE_SIZE,
                }],
                Bound::Image(_) => [vk::DescriptorBufferInfo::default()],
            })
            .collect();
        let image_infos: Vec<[vk::DescriptorImageInfo; 1]> = bound
            .iter()
            .map(|b| match b {
                Bound::Image(img) => [vk::DescriptorImageInfo {
                    sampler: vk::Sampler::null(),
                    image_view: img.view,
                    image_layout: vk::ImageLayout::GENERAL,
                }],
                Bound::Buffer(_) => [vk::DescriptorImageInfo::default()],
            })
            .collect();
        let writes: Vec<_> = bound
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let w = vk::WriteDescriptorSet::default()
                    .dst_set(set.raw)
                    .dst_binding(i as u32)
                    .descriptor_type(layout.bindings[i].descriptor_type());
                match b {
                    Bound::Buffer(_) => w.buffer_info(&buffer_infos[i]),
                    Bound::Image(_) => w.image_info(&image_infos[i]),
                }
            })
            .collect();
        // SAFETY: every write names a live resource of the binding's type.
        unsafe { device.raw.update_descriptor_sets(&writes, &[]) };
        Ok(set)
    }
}

impl Drop for DescriptorSet {
    fn drop(&mut self) {
        // SAFETY: destroying the pool frees its set; owners wait for the GPU first.
        unsafe { self.device.raw.destroy_descriptor_pool(self.pool, None) };
    }
}
