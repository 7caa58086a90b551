//! `vkem info`: the Vulkan devices, the one vkem uses, and the limits that matter.

use super::DeviceArgs;
use crate::vk::{choose_adapter, list_adapters};
use anyhow::Result;

pub fn run(args: &DeviceArgs) -> Result<()> {
    let list = list_adapters()?;
    let chosen = choose_adapter(&list, args.device.as_deref())?;
    for a in &list {
        let mark = if a.index == chosen { "*" } else { " " };
        let l = &a.limits;
        println!(
            "{mark} {}: {} ({}), Vulkan {}",
            a.index,
            a.name,
            a.type_name(),
            a.vulkan_version()
        );
        println!(
            "      maxImageDimension3D {}, maxStorageBufferRange {} MiB, maxMemoryAllocationSize {} MiB, device-local heap {} MiB",
            l.max_image_dimension3_d,
            l.max_storage_buffer_range >> 20,
            a.max_allocation_bytes >> 20,
            a.heap_bytes >> 20
        );
        println!(
            "      maxComputeWorkGroupCount {:?}, maxComputeWorkGroupInvocations {}, push constants {} B, timestamps {}",
            l.max_compute_work_group_count,
            l.max_compute_work_group_invocations,
            l.max_push_constants_size,
            if l.timestamp_compute_and_graphics == ash::vk::TRUE { "yes" } else { "no" }
        );
    }
    println!("(* = the device vkem uses; choose another with --device INDEX or --device NAME)");
    Ok(())
}
