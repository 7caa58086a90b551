//! vkem inside a host application's own Vulkan pipeline (the append model):
//!
//! 1. the host creates the instance, the device, the queue, a command
//!    buffer, a fence, and its own image for the volume;
//! 2. it lends the device to vkem (`Device::from_raw`) and builds an
//!    engine on its image (`Engine::with_host_volume`: vkem reads and
//!    writes the estimate there, nothing is copied);
//! 3. in one command buffer of its own it records its own work, then
//!    vkem's MLEM iterations (`Engine::record`), then a barrier and a copy
//!    of the result into its own buffer; it submits with its own fence;
//! 4. it uses the result, and checks it against vkem's own reconstruction
//!    of the same data on a device vkem opens itself (bit for bit).
//!
//! `cargo run --release --example host_pipeline` (lavapipe or a GPU; the
//! validation layer is used where it is installed, and any error it reports
//! fails the run). The rules a host keeps are in the rustdoc of
//! `Engine::with_host_volume`, `Engine::record` and `Device::from_raw`.

use anyhow::{anyhow, bail, Context as _, Result};
use ash::vk;
use std::ffi::c_void;
use std::sync::atomic::{AtomicUsize, Ordering};
use vkem::engine::{Engine, EngineOptions, MlemSettings};
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};
use vkem::model::phantom::Phantom;
use vkem::vk::{Device, DeviceOptions, HostDevice};

static VALIDATION_ERRORS: AtomicUsize = AtomicUsize::new(0);

unsafe extern "system" fn on_message(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    _user: *mut c_void,
) -> vk::Bool32 {
    if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
        VALIDATION_ERRORS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: the layer passes a valid message for the call's duration.
        let text = unsafe { std::ffi::CStr::from_ptr((*data).p_message) };
        eprintln!("validation error: {}", text.to_string_lossy());
    }
    vk::FALSE
}

/// The problem: 16 angles of 24 x 24 over 360 degrees, CC 24^3, the
/// small-spheres phantom's exact projections, 6 MLEM iterations.
fn problem() -> Result<(Sampling, Vec<f32>, MlemSettings)> {
    let geometry = ParallelBeam::unit_square(16, 24);
    let h = geometry.pixel_size[0];
    let lattice = Lattice::for_box(LatticeKind::Cc, 2.0, 2.0, h)?;
    let sampling = Sampling::new(geometry, lattice, h / 2.0)?;
    let data = Phantom::small_spheres(h)
        .project(&sampling.geometry)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let settings = MlemSettings {
        iterations: 6,
        iterations_per_submit: 6,
        ..Default::default()
    };
    Ok((sampling, data, settings))
}

/// Memory for `needs` of a type with `flags`.
///
/// # Safety
/// `device` was created from `instance` on `physical`.
unsafe fn allocate(
    instance: &ash::Instance,
    physical: vk::PhysicalDevice,
    device: &ash::Device,
    needs: vk::MemoryRequirements,
    flags: vk::MemoryPropertyFlags,
) -> Result<vk::DeviceMemory> {
    // SAFETY: `physical` came from this instance.
    let props = unsafe { instance.get_physical_device_memory_properties(physical) };
    let index = (0..props.memory_type_count)
        .find(|&i| {
            needs.memory_type_bits & (1 << i) != 0
                && props.memory_types[i as usize]
                    .property_flags
                    .contains(flags)
        })
        .ok_or_else(|| anyhow!("no memory type with {flags:?}"))?;
    let info = vk::MemoryAllocateInfo::default()
        .allocation_size(needs.size)
        .memory_type_index(index);
    // SAFETY: a valid allocate info on a live device.
    Ok(unsafe { device.allocate_memory(&info, None) }?)
}

// Also run by tests/it/host_integration.rs, which includes this file.
#[cfg_attr(test, allow(dead_code))]
fn main() -> Result<()> {
    run(false)
}

/// The whole example; with `require_validation`, a missing validation
/// layer is an error (the tests' rule).
pub fn run(require_validation: bool) -> Result<()> {
    let (sampling, data, settings) = problem()?;
    let dims = sampling.lattice.dims;
    let start = vec![1.0f32; sampling.lattice.len()];

    // What vkem gives on a device it opens itself.
    let own = Device::new(&DeviceOptions::default())?;
    let expected = Engine::new(&own, sampling.clone())?.reconstruct(&data, &settings, |_, _| {})?;
    let device_name = own.info.name.clone();
    drop(own);

    // SAFETY (the host's side): Vulkan set-up and teardown in the order the
    // specification requires, on this thread; every handle is destroyed
    // after the work that used it has completed.
    unsafe {
        let entry = ash::Entry::load().context("no Vulkan loader")?;
        let layer = c"VK_LAYER_KHRONOS_validation";
        let validation = entry
            .enumerate_instance_layer_properties()?
            .iter()
            .any(|l| l.layer_name_as_c_str() == Ok(layer));
        if require_validation && !validation {
            bail!("the validation layer {layer:?} is not installed");
        }
        let layers = if validation {
            vec![layer.as_ptr()]
        } else {
            vec![]
        };
        let extensions = if validation {
            vec![ash::ext::debug_utils::NAME.as_ptr()]
        } else {
            vec![]
        };
        let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_1);
        let instance = entry.create_instance(
            &vk::InstanceCreateInfo::default()
                .application_info(&app)
                .enabled_layer_names(&layers)
                .enabled_extension_names(&extensions),
            None,
        )?;
        let debug = validation.then(|| ash::ext::debug_utils::Instance::new(&entry, &instance));
        let messenger = match &debug {
            Some(d) => Some(
                d.create_debug_utils_messenger(
                    &vk::DebugUtilsMessengerCreateInfoEXT::default()
                        .message_severity(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR)
                        .message_type(
                            vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                                | vk::DebugUtilsMessageTypeFlagsEXT::GENERAL,
                        )
                        .pfn_user_callback(Some(on_message)),
                    None,
                )?,
            ),
            None => None,
        };
        // The device vkem chose above, so that both runs use the same.
        let physical = *instance
            .enumerate_physical_devices()?
            .iter()
            .find(|&&p| {
                let props = instance.get_physical_device_properties(p);
                props
                    .device_name_as_c_str()
                    .map(|n| n.to_string_lossy() == device_name)
                    == Ok(true)
            })
            .ok_or_else(|| anyhow!("device {device_name:?} not found"))?;
        let family = instance
            .get_physical_device_queue_family_properties(physical)
            .iter()
            .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
            .ok_or_else(|| anyhow!("no compute queue"))? as u32;
        let priorities = [1.0];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(family)
            .queue_priorities(&priorities)];
        let device = instance.create_device(
            physical,
            &vk::DeviceCreateInfo::default().queue_create_infos(&queues),
            None,
        )?;
        let queue = device.get_device_queue(family, 0);
        let pool = device.create_command_pool(
            // The host records its command buffer more than once.
            &vk::CommandPoolCreateInfo::default()
                .queue_family_index(family)
                .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER),
            None,
        )?;
        let cmd = device.allocate_command_buffers(
            &vk::CommandBufferAllocateInfo::default()
                .command_pool(pool)
                .level(vk::CommandBufferLevel::PRIMARY)
                .command_buffer_count(1),
        )?[0];
        let fence = device.create_fence(&vk::FenceCreateInfo::default(), None)?;

        // The host's volume image, as Engine::with_host_volume requires it.
        let image = device.create_image(
            &vk::ImageCreateInfo::default()
                .image_type(vk::ImageType::TYPE_3D)
                .format(vk::Format::R32_SFLOAT)
                .extent(vk::Extent3D {
                    width: dims[0],
                    height: dims[1],
                    depth: dims[2],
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
                .initial_layout(vk::ImageLayout::UNDEFINED),
            None,
        )?;
        let image_memory = allocate(
            &instance,
            physical,
            &device,
            device.get_image_memory_requirements(image),
            vk::MemoryPropertyFlags::DEVICE_LOCAL,
        )?;
        device.bind_image_memory(image, image_memory, 0)?;
        // The host's buffer for the result, which it reads on the CPU.
        let bytes = 4 * sampling.lattice.len() as u64;
        let buffer = device.create_buffer(
            &vk::BufferCreateInfo::default()
                .size(bytes)
                .usage(vk::BufferUsageFlags::TRANSFER_DST | vk::BufferUsageFlags::TRANSFER_SRC),
            None,
        )?;
        let buffer_memory = allocate(
            &instance,
            physical,
            &device,
            device.get_buffer_memory_requirements(buffer),
            vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT,
        )?;
        device.bind_buffer_memory(buffer, buffer_memory, 0)?;

        let whole = vk::ImageSubresourceRange {
            aspect_mask: vk::ImageAspectFlags::COLOR,
            base_mip_level: 0,
            level_count: 1,
            base_array_layer: 0,
            layer_count: 1,
        };
        let submit = |record: &dyn Fn()| -> Result<()> {
            device.begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default())?;
            record();
            device.end_command_buffer(cmd)?;
            let cmds = [cmd];
            device.queue_submit(
                queue,
                &[vk::SubmitInfo::default().command_buffers(&cmds)],
                fence,
            )?;
            device.wait_for_fences(&[fence], true, u64::MAX)?;
            device.reset_fences(&[fence])?;
            Ok(())
        };
        // The host's image goes to GENERAL, where vkem expects it.
        submit(&|| {
            let to_general = [vk::ImageMemoryBarrier::default()
                .dst_access_mask(vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE)
                .old_layout(vk::ImageLayout::UNDEFINED)
                .new_layout(vk::ImageLayout::GENERAL)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .image(image)
                .subresource_range(whole)];
            device.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::TOP_OF_PIPE,
                vk::PipelineStageFlags::ALL_COMMANDS,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &to_general,
            );
        })?;

        let result = {
            // vkem borrows the device and the image; both outlive it.
            let lent = Device::from_raw(HostDevice {
                entry: entry.clone(),
                instance: instance.clone(),
                physical,
                device: device.clone(),
                queue,
                queue_family: family,
            })?;
            let options = EngineOptions {
                iterations_per_submit: settings.iterations,
                ..Default::default()
            };
            let mut engine = Engine::with_host_volume(&lent, sampling.clone(), options, image)?;
            engine.prepare_reconstruction(&data, &start, &settings)?;
            let ops = engine.iteration_ops(0, settings.iterations)?;
            // One command buffer: the host's own work, vkem's iterations,
            // the host's barrier and copy of the result.
            submit(&|| {
                device.cmd_fill_buffer(cmd, buffer, 0, vk::WHOLE_SIZE, 0);
                // Engine::record's contract: recording on vkem's device and
                // queue family; the host orders its own work on vkem's
                // resources around it (the barrier below); the engine
                // outlives the execution (waited for by the fence).
                engine.record(cmd, &ops);
                let done = [vk::MemoryBarrier::default()
                    .src_access_mask(
                        vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE,
                    )
                    .dst_access_mask(
                        vk::AccessFlags::TRANSFER_READ | vk::AccessFlags::TRANSFER_WRITE,
                    )];
                device.cmd_pipeline_barrier(
                    cmd,
                    vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                    vk::PipelineStageFlags::TRANSFER,
                    vk::DependencyFlags::empty(),
                    &done,
                    &[],
                    &[],
                );
                let region = vk::BufferImageCopy {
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
                        width: dims[0],
                        height: dims[1],
                        depth: dims[2],
                    },
                };
                device.cmd_copy_image_to_buffer(
                    cmd,
                    image,
                    vk::ImageLayout::GENERAL,
                    buffer,
                    &[region],
                );
            })?;
            let records = engine.host_records(0, settings.iterations)?;
            let last = records.last().expect("iterations ran").log_likelihood;
            println!(
                "host pipeline: {} iterations recorded into the host's command buffer; \
                 log-likelihood {:.6e} (vkem's own run: {:.6e})",
                records.len(),
                last,
                expected
                    .records
                    .last()
                    .expect("iterations ran")
                    .log_likelihood
            );
            // The host reads its own buffer.
            let mapped = device.map_memory(buffer_memory, 0, bytes, vk::MemoryMapFlags::empty())?;
            let values =
                std::slice::from_raw_parts(mapped as *const f32, sampling.lattice.len()).to_vec();
            device.unmap_memory(buffer_memory);
            values
        };

        // vkem has released everything; the host tears down its own.
        device.destroy_buffer(buffer, None);
        device.free_memory(buffer_memory, None);
        device.destroy_image(image, None);
        device.free_memory(image_memory, None);
        device.destroy_fence(fence, None);
        device.destroy_command_pool(pool, None);
        device.destroy_device(None);
        if let (Some(d), Some(m)) = (&debug, messenger) {
            d.destroy_debug_utils_messenger(m, None);
        }
        instance.destroy_instance(None);

        let errors = VALIDATION_ERRORS.load(Ordering::SeqCst);
        if errors > 0 {
            bail!("the validation layer reported {errors} error(s)");
        }
        if result != expected.volume {
            let worst = result
                .iter()
                .zip(&expected.volume)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            bail!(
                "the host pipeline's volume differs from vkem's own (largest difference {worst:e})"
            );
        }
        println!(
            "the host's buffer holds vkem's own result, bit for bit ({} values{})",
            result.len(),
            if validation {
                ", validation layer clean"
            } else {
                ""
            }
        );
    }
    Ok(())
}
