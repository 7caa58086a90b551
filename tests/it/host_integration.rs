//! The append model: a host application creates its own instance, device and
//! command buffer, lends the device to vkem, records vkem's forward pass into
//! its own command buffer, submits it itself, and gets the same projections
//! as vkem's own submission.

use crate::common::RandomValues;
use ash::vk;
use std::ffi::c_void;
use std::sync::atomic::{AtomicUsize, Ordering};
use vkem::engine::recording::{Pass, Resource};
use vkem::engine::Engine;
use vkem::model::lattice::LatticeKind;
use vkem::vk::{Device, HostDevice};

static HOST_VALIDATION_ERRORS: AtomicUsize = AtomicUsize::new(0);

unsafe extern "system" fn count_errors(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    _user: *mut c_void,
) -> vk::Bool32 {
    if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
        HOST_VALIDATION_ERRORS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: the layer passes a valid message for the call's duration.
        let msg = unsafe { std::ffi::CStr::from_ptr((*data).p_message) };
        eprintln!("host validation error: {}", msg.to_string_lossy());
    }
    vk::FALSE
}

#[test]
fn engine_records_into_a_host_command_buffer() {
    let sampling = crate::common::awkward_sampling(LatticeKind::Bcc);
    let x = crate::common::Rng::new(5).values(sampling.lattice.len(), 0.1, 1.0);

    // vkem's own submission, the expected result.
    let own = crate::common::device();
    let expected = Engine::new(&own, sampling.clone())
        .unwrap()
        .forward(&x)
        .unwrap();
    crate::common::assert_clean(&own);

    // SAFETY (whole block): plain host-side Vulkan set-up and teardown in
    // the order the specification requires; every handle is used on the
    // thread that made it and destroyed after the work that used it.
    unsafe {
        let entry = ash::Entry::load().expect("GPU test needs a Vulkan loader");
        let layers = [c"VK_LAYER_KHRONOS_validation".as_ptr()];
        let extensions = [ash::ext::debug_utils::NAME.as_ptr()];
        let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_1);
        let instance = entry
            .create_instance(
                &vk::InstanceCreateInfo::default()
                    .application_info(&app)
                    .enabled_layer_names(&layers)
                    .enabled_extension_names(&extensions),
                None,
            )
            .expect("GPU test needs the validation layer");
        let debug = ash::ext::debug_utils::Instance::new(&entry, &instance);
        let messenger = debug
            .create_debug_utils_messenger(
                &vk::DebugUtilsMessengerCreateInfoEXT::default()
                    .message_severity(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR)
                    .message_type(
                        vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                            | vk::DebugUtilsMessageTypeFlagsEXT::GENERAL,
                    )
                    .pfn_user_callback(Some(count_errors)),
                None,
            )
            .unwrap();
        let physicals = instance.enumerate_physical_devices().unwrap();
        let physical = *physicals
            .iter()
            .find(|&&p| {
                let name = instance.get_physical_device_properties(p);
                name.device_name_as_c_str().unwrap().to_string_lossy() == own.info.name
            })
            .expect("the test device");
        let family = instance
            .get_physical_device_queue_family_properties(physical)
            .iter()
            .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
            .unwrap() as u32;
        let priorities = [1.0];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(family)
            .queue_priorities(&priorities)];
        let device = instance
            .create_device(
                physical,
                &vk::DeviceCreateInfo::default().queue_create_infos(&queues),
                None,
            )
            .unwrap();
        let queue = device.get_device_queue(family, 0);
        let pool = device
            .create_command_pool(
                &vk::CommandPoolCreateInfo::default().queue_family_index(family),
                None,
            )
            .unwrap();
        let cmd = device
            .allocate_command_buffers(
                &vk::CommandBufferAllocateInfo::default()
                    .command_pool(pool)
                    .level(vk::CommandBufferLevel::PRIMARY)
                    .command_buffer_count(1),
            )
            .unwrap()[0];

        {
            let lent = Device::from_raw(HostDevice {
                entry: entry.clone(),
                instance: instance.clone(),
                physical,
                device: device.clone(),
                queue,
                queue_family: family,
            })
            .unwrap();
            let mut engine = Engine::new(&lent, sampling).unwrap();
            engine.upload(Resource::Volume, &x).unwrap();

            device
                .begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default())
                .unwrap();
            // Engine::record's contract: `cmd` is recording on the engine's
            // device, the host orders its own work after it (below) and
            // waits for it before the engine is dropped.
            engine.record(cmd, &[engine.op(Pass::Forward, 0)]);
            // The host makes vkem's writes visible to the transfer that follows.
            let barrier = [vk::MemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::SHADER_WRITE)
                .dst_access_mask(vk::AccessFlags::TRANSFER_READ)];
            device.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::PipelineStageFlags::TRANSFER,
                vk::DependencyFlags::empty(),
                &barrier,
                &[],
                &[],
            );
            device.end_command_buffer(cmd).unwrap();
            let cmds = [cmd];
            device
                .queue_submit(
                    queue,
                    &[vk::SubmitInfo::default().command_buffers(&cmds)],
                    vk::Fence::null(),
                )
                .unwrap();
            device.queue_wait_idle(queue).unwrap();

            let got = engine.download(Resource::Model).unwrap();
            assert_eq!(
                got, expected,
                "the host's submission gave other projections"
            );
        }
        // vkem has released everything; the host tears down its own objects.
        device.destroy_command_pool(pool, None);
        device.destroy_device(None);
        debug.destroy_debug_utils_messenger(messenger, None);
        instance.destroy_instance(None);
    }
    assert_eq!(
        HOST_VALIDATION_ERRORS.load(Ordering::SeqCst),
        0,
        "validation errors on the host device"
    );
}

#[path = "../../examples/host_pipeline.rs"]
mod host_pipeline_example;

/// examples/host_pipeline.rs runs: the host's own device, command buffer,
/// fence and volume image; vkem's iterations recorded between the host's
/// work; the host's buffer then holds vkem's own result bit for bit, with
/// the validation layer clean.
#[test]
fn the_host_pipeline_example_gets_vkems_own_result() {
    host_pipeline_example::run(true).unwrap();
}
