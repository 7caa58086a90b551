//! Instance, physical-device choice, logical device, queue and allocator.

use crate::error::DeviceFault;
use anyhow::{anyhow, bail, Context as _, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use std::ffi::{c_void, CStr};
use std::mem::ManuallyDrop;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// How to open a device.
#[derive(Clone, Debug, Default)]
pub struct DeviceOptions {
    /// Index (as listed by `vkem info`) or a case-insensitive part of the name.
    /// Default: discrete GPU, then integrated, virtual, CPU.
    pub selector: Option<String>,
    /// Enable the Khronos validation layer and record its errors.
    pub validation: bool,
    /// Also enable the layer's synchronisation validation (hazards between
    /// commands are reported as errors). Slow; for tests.
    pub synchronization_validation: bool,
}

/// A physical device as `vkem info` shows it.
#[derive(Clone, Debug)]
pub struct AdapterInfo {
    pub index: usize,
    pub name: String,
    pub device_type: vk::PhysicalDeviceType,
    pub api_version: u32,
    pub limits: vk::PhysicalDeviceLimits,
    pub heap_bytes: u64,
    /// The largest single allocation (Vulkan 1.1 maxMemoryAllocationSize).
    pub max_allocation_bytes: u64,
    /// What a pipeline cache's header must match (and what identifies the
    /// driver build for vkem's on-disk caches).
    pub vendor_id: u32,
    pub device_id: u32,
    pub driver_version: u32,
    pub pipeline_cache_uuid: [u8; vk::UUID_SIZE],
    /// Compute shaders have subgroup arithmetic and ballot operations.
    pub subgroup_reductions: bool,
}

impl AdapterInfo {
    /// The Vulkan version the device supports, "major.minor.patch".
    pub fn vulkan_version(&self) -> String {
        format!(
            "{}.{}.{}",
            vk::api_version_major(self.api_version),
            vk::api_version_minor(self.api_version),
            vk::api_version_patch(self.api_version)
        )
    }

    /// Human-readable type.
    pub fn type_name(&self) -> &'static str {
        match self.device_type {
            vk::PhysicalDeviceType::DISCRETE_GPU => "discrete GPU",
            vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated GPU",
            vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual GPU",
            vk::PhysicalDeviceType::CPU => "CPU",
            _ => "other",
        }
    }

    fn preference(&self) -> u32 {
        match self.device_type {
            vk::PhysicalDeviceType::DISCRETE_GPU => 0,
            vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
            vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
            vk::PhysicalDeviceType::CPU => 3,
            _ => 4,
        }
    }
}

/// Messages of severity error from the validation layer.
#[derive(Default)]
pub struct ValidationLog {
    errors: Mutex<Vec<String>>,
}

impl ValidationLog {
    /// Every error reported so far.
    pub fn errors(&self) -> Vec<String> {
        self.errors
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }
}

unsafe extern "system" fn on_validation_message(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) && !user.is_null() {
        // SAFETY: `user` is the ValidationLog kept alive by the Device that owns
        // the messenger; `data` and its message are valid for this call.
        let (log, message) = unsafe {
            let log = &*(user as *const ValidationLog);
            let msg = if data.is_null() || (*data).p_message.is_null() {
                String::from("(no message)")
            } else {
                CStr::from_ptr((*data).p_message)
                    .to_string_lossy()
                    .into_owned()
            };
            (log, msg)
        };
        log.errors
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(message);
    }
    vk::FALSE
}

/// The logical device and everything it needs; shared by every object made
/// from it, which keeps it alive until the last of them is dropped.
pub struct Device {
    _entry: ash::Entry,
    instance: ash::Instance,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    validation: Arc<ValidationLog>,
    pub(crate) physical: vk::PhysicalDevice,
    pub(crate) raw: ash::Device,
    pub(crate) queue: vk::Queue,
    pub(crate) queue_family: u32,
    /// Held while submitting to `queue` or waiting for the device: Vulkan
    /// wants both externally synchronised, and engines on one device may
    /// run on several threads (a Python program's, for one).
    queue_lock: Mutex<()>,
    allocator: ManuallyDrop<Mutex<Allocator>>,
    /// Bytes of vkem's live allocations, and the most they have been since
    /// the device was made or [`Device::reset_peak_bytes`].
    live_bytes: AtomicU64,
    peak_bytes: AtomicU64,
    /// Every pipeline vkem builds goes through it; a batch saves it to disk
    /// and merges it back ([`Device::merge_pipeline_cache`]).
    pub(crate) pipeline_cache: vk::PipelineCache,
    pub info: AdapterInfo,
    /// Nanoseconds per timestamp tick; `None` when the queue has no timestamps.
    pub timestamp_period_ns: Option<f64>,
    /// False for a device the host application created ([`Device::from_raw`]):
    /// vkem then frees only its own objects and memory.
    owned: bool,
}

/// A device created by a host application, for [`Device::from_raw`].
pub struct HostDevice {
    pub entry: ash::Entry,
    pub instance: ash::Instance,
    pub physical: vk::PhysicalDevice,
    pub device: ash::Device,
    /// A queue with compute capability, and its family.
    pub queue: vk::Queue,
    pub queue_family: u32,
}

fn load_entry() -> Result<ash::Entry> {
    // SAFETY: loading the system Vulkan loader has no preconditions beyond
    // the library being a conforming loader.
    unsafe { ash::Entry::load() }.map_err(|e| {
        anyhow::Error::new(DeviceFault(format!(
            "no Vulkan loader found ({e}); install libvulkan1 and a driver \
             (mesa-vulkan-drivers provides lavapipe)"
        )))
    })
}

fn create_instance(entry: &ash::Entry, validation: bool, sync: bool) -> Result<ash::Instance> {
    let mut layers = Vec::new();
    let mut extensions = Vec::new();
    if validation {
        // SAFETY: plain enumeration query on a loaded entry.
        let available = unsafe { entry.enumerate_instance_layer_properties() }?;
        let found = available
            .iter()
            .any(|l| l.layer_name_as_c_str().ok() == Some(VALIDATION_LAYER));
        if !found {
            return Err(DeviceFault(
                "the Vulkan validation layer VK_LAYER_KHRONOS_validation was requested \
                 but is not installed (Debian: vulkan-validationlayers)"
                    .into(),
            )
            .into());
        }
        layers.push(VALIDATION_LAYER.as_ptr());
        extensions.push(ash::ext::debug_utils::NAME.as_ptr());
    }
    let app = vk::ApplicationInfo::default()
        .application_name(c"vkem")
        .engine_name(c"vkem")
        .api_version(vk::API_VERSION_1_1);
    let enables = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
    let mut features = vk::ValidationFeaturesEXT::default().enabled_validation_features(&enables);
    let mut info = vk::InstanceCreateInfo::default()
        .application_info(&app)
        .enabled_layer_names(&layers)
        .enabled_extension_names(&extensions);
    if validation && sync {
        info = info.push_next(&mut features);
    }
    // SAFETY: the create info and the strings it points to outlive the call.
    unsafe { entry.create_instance(&info, None) }.context("vkCreateInstance failed")
}

fn adapter_info(instance: &ash::Instance, index: usize, pd: vk::PhysicalDevice) -> AdapterInfo {
    // SAFETY: `pd` came from this instance.
    let (props, mem) = unsafe {
        (
            instance.get_physical_device_properties(pd),
            instance.get_physical_device_memory_properties(pd),
        )
    };
    let heap_bytes = mem.memory_heaps[..mem.memory_heap_count as usize]
        .iter()
        .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
        .map(|h| h.size)
        .max()
        .unwrap_or(0);
    let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
    let mut maintenance3 = vk::PhysicalDeviceMaintenance3Properties::default();
    let mut props2 = vk::PhysicalDeviceProperties2::default()
        .push_next(&mut subgroup)
        .push_next(&mut maintenance3);
    // SAFETY: `pd` came from this instance, which is Vulkan 1.1 (core
    // vkGetPhysicalDeviceProperties2); the chain outlives the call.
    unsafe { instance.get_physical_device_properties2(pd, &mut props2) };
    let needed = vk::SubgroupFeatureFlags::ARITHMETIC | vk::SubgroupFeatureFlags::BALLOT;
    let subgroup_reductions = subgroup
        .supported_stages
        .contains(vk::ShaderStageFlags::COMPUTE)
        && subgroup.supported_operations.contains(needed);
    let name = props
        .device_name_as_c_str()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|_| String::from("(unnamed)"));
    AdapterInfo {
        index,
        name,
        device_type: props.device_type,
        api_version: props.api_version,
        limits: props.limits,
        heap_bytes,
        max_allocation_bytes: maintenance3.max_memory_allocation_size,
        vendor_id: props.vendor_id,
        device_id: props.device_id,
        driver_version: props.driver_version,
        pipeline_cache_uuid: props.pipeline_cache_uuid,
        subgroup_reductions,
    }
}

fn empty_pipeline_cache(device: &ash::Device) -> Result<vk::PipelineCache> {
    let info = vk::PipelineCacheCreateInfo::default();
    // SAFETY: valid create info on a live device.
    unsafe { device.create_pipeline_cache(&info, None) }.context("vkCreatePipelineCache failed")
}

/// True when `data` starts with the version-one pipeline cache header
/// (Vulkan spec, "Pipeline Cache"; little-endian words: header length 32,
/// version 1, vendor ID, device ID, then the 16-byte cache UUID) of the
/// device `info` describes.
pub fn pipeline_cache_header_matches(data: &[u8], info: &AdapterInfo) -> bool {
    let word = |i: usize| u32::from_le_bytes([data[i], data[i + 1], data[i + 2], data[i + 3]]);
    data.len() >= 32
        && word(0) >= 32
        && word(4) == vk::PipelineCacheHeaderVersion::ONE.as_raw() as u32
        && word(8) == info.vendor_id
        && word(12) == info.device_id
        && data[16..32] == info.pipeline_cache_uuid
}

fn timestamp_period(
    instance: &ash::Instance,
    physical: vk::PhysicalDevice,
    family: u32,
    info: &AdapterInfo,
) -> Option<f64> {
    // SAFETY: `physical` belongs to `instance`.
    let families = unsafe { instance.get_physical_device_queue_family_properties(physical) };
    let bits = families
        .get(family as usize)
        .map_or(0, |f| f.timestamp_valid_bits);
    (bits > 0 && info.limits.timestamp_compute_and_graphics == vk::TRUE)
        .then_some(f64::from(info.limits.timestamp_period))
}

fn create_allocator(
    instance: &ash::Instance,
    device: &ash::Device,
    physical: vk::PhysicalDevice,
) -> Result<Allocator> {
    Allocator::new(&AllocatorCreateDesc {
        instance: instance.clone(),
        device: device.clone(),
        physical_device: physical,
        debug_settings: Default::default(),
        buffer_device_address: false,
        allocation_sizes: Default::default(),
    })
    .context("cannot create the GPU memory allocator")
}

fn adapters(instance: &ash::Instance) -> Result<Vec<(vk::PhysicalDevice, AdapterInfo)>> {
    // SAFETY: queries on a valid instance.
    let devices = unsafe { instance.enumerate_physical_devices() }?;
    Ok(devices
        .into_iter()
        .enumerate()
        .map(|(index, pd)| (pd, adapter_info(instance, index, pd)))
        .collect())
}

/// Lists the Vulkan devices of this machine.
pub fn list_adapters() -> Result<Vec<AdapterInfo>> {
    let entry = load_entry()?;
    let instance = create_instance(&entry, false, false)?;
    let list = adapters(&instance);
    // SAFETY: nothing was created from the instance.
    unsafe { instance.destroy_instance(None) };
    Ok(list?.into_iter().map(|(_, i)| i).collect())
}

/// Picks an adapter by the selector, or the most capable one.
pub fn choose_adapter(list: &[AdapterInfo], selector: Option<&str>) -> Result<usize> {
    if list.is_empty() {
        return Err(DeviceFault(
            "no Vulkan device found; install a driver (mesa-vulkan-drivers provides lavapipe) \
             or check VK_DRIVER_FILES / VK_ICD_FILENAMES"
                .into(),
        )
        .into());
    }
    let names = || {
        list.iter()
            .map(|a| format!("{}: {}", a.index, a.name))
            .collect::<Vec<_>>()
            .join(", ")
    };
    match selector {
        Some(sel) => {
            if let Ok(i) = sel.parse::<usize>() {
                if i < list.len() {
                    return Ok(i);
                }
                bail!(
                    "--device {i}: there are {} devices ({})",
                    list.len(),
                    names()
                );
            }
            let needle = sel.to_lowercase();
            list.iter()
                .position(|a| a.name.to_lowercase().contains(&needle))
                .ok_or_else(|| anyhow!("--device {sel:?} matches no device ({})", names()))
        }
        None => Ok(list
            .iter()
            .min_by_key(|a| (a.preference(), a.index))
            .map(|a| a.index)
            .unwrap_or(0)),
    }
}

impl Device {
    /// Opens a device with one compute queue.
    pub fn new(options: &DeviceOptions) -> Result<Arc<Device>> {
        let entry = load_entry()?;
        let instance = create_instance(
            &entry,
            options.validation,
            options.synchronization_validation,
        )?;
        // From here on, `guard` destroys what exists if a later step fails.
        let mut guard = Partial {
            instance: Some(instance.clone()),
            debug: None,
            device: None,
        };
        let validation = Arc::new(ValidationLog::default());
        if options.validation {
            let loader = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(
                    vk::DebugUtilsMessageSeverityFlagsEXT::ERROR
                        | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING,
                )
                .message_type(
                    vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                        | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                        | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
                )
                .pfn_user_callback(Some(on_validation_message))
                .user_data(Arc::as_ptr(&validation) as *mut c_void);
            // SAFETY: the callback's user data outlives the messenger (both
            // are owned by the Device, the messenger is destroyed first).
            let messenger = unsafe { loader.create_debug_utils_messenger(&info, None) }?;
            guard.debug = Some((loader, messenger));
        }
        let list = adapters(&instance)?;
        let infos: Vec<AdapterInfo> = list.iter().map(|(_, i)| i.clone()).collect();
        let index = choose_adapter(&infos, options.selector.as_deref())?;
        let (physical, info) = list[index].clone();

        // SAFETY: `physical` belongs to `instance`.
        let families = unsafe { instance.get_physical_device_queue_family_properties(physical) };
        let queue_family = families
            .iter()
            .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
            .map(|i| i as u32)
            .ok_or_else(|| anyhow!("device {:?} has no compute queue", info.name))?;
        let timestamp_period_ns = timestamp_period(&instance, physical, queue_family, &info);

        let priorities = [1.0f32];
        let queue_info = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(queue_family)
            .queue_priorities(&priorities)];
        let device_info = vk::DeviceCreateInfo::default().queue_create_infos(&queue_info);
        // SAFETY: create info and arrays outlive the call; `physical` is valid.
        let raw = unsafe { instance.create_device(physical, &device_info, None) }
            .with_context(|| format!("vkCreateDevice failed on {:?}", info.name))?;
        guard.device = Some(raw.clone());
        // SAFETY: the family and index were requested at device creation.
        let queue = unsafe { raw.get_device_queue(queue_family, 0) };
        let allocator = create_allocator(&instance, &raw, physical)?;
        let pipeline_cache = empty_pipeline_cache(&raw)?;
        let debug = guard.debug.take();
        guard.device = None;
        guard.instance = None;
        Ok(Arc::new(Device {
            _entry: entry,
            instance,
            debug,
            validation,
            physical,
            raw,
            queue,
            queue_family,
            queue_lock: Mutex::new(()),
            allocator: ManuallyDrop::new(Mutex::new(allocator)),
            live_bytes: AtomicU64::new(0),
            peak_bytes: AtomicU64::new(0),
            pipeline_cache,
            info,
            timestamp_period_ns,
            owned: true,
        }))
    }

    /// Wraps a device the host application created, so that vkem's engine
    /// can record into the host's command buffers (append model). vkem needs
    /// Vulkan 1.1 and no optional feature; it allocates its own memory with
    /// its own allocator and destroys only what it created.
    ///
    /// # Safety
    /// The handles must be valid and outlive the returned `Device` and every
    /// object made from it; `queue` must belong to `queue_family`, support
    /// compute, and not be used by the host while vkem submits to it.
    pub unsafe fn from_raw(host: HostDevice) -> Result<Arc<Device>> {
        let info = adapter_info(&host.instance, 0, host.physical);
        let timestamp_period_ns =
            timestamp_period(&host.instance, host.physical, host.queue_family, &info);
        let allocator = create_allocator(&host.instance, &host.device, host.physical)?;
        let pipeline_cache = empty_pipeline_cache(&host.device)?;
        Ok(Arc::new(Device {
            _entry: host.entry,
            instance: host.instance,
            debug: None,
            validation: Arc::new(ValidationLog::default()),
            physical: host.physical,
            raw: host.device,
            queue: host.queue,
            queue_family: host.queue_family,
            queue_lock: Mutex::new(()),
            allocator: ManuallyDrop::new(Mutex::new(allocator)),
            live_bytes: AtomicU64::new(0),
            peak_bytes: AtomicU64::new(0),
            pipeline_cache,
            info,
            timestamp_period_ns,
            owned: false,
        }))
    }

    /// The allocator (locked).
    pub(crate) fn allocator(&self) -> MutexGuard<'_, Allocator> {
        self.allocator.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Bytes of device memory held now by vkem's live allocations (each
    /// as large as its resource's memory requirements), from the
    /// allocator's report: what a memory plan's total is measured against.
    pub fn allocated_bytes(&self) -> u64 {
        self.allocator().generate_report().total_allocated_bytes
    }

    /// Counts an allocation of `bytes` made (vk::memory's allocate).
    pub(crate) fn count_allocation(&self, bytes: u64) {
        let live = self.live_bytes.fetch_add(bytes, Ordering::Relaxed) + bytes;
        self.peak_bytes.fetch_max(live, Ordering::Relaxed);
    }

    /// Counts an allocation of `bytes` given back.
    pub(crate) fn count_free(&self, bytes: u64) {
        self.live_bytes.fetch_sub(bytes, Ordering::Relaxed);
    }

    /// The most device memory vkem's allocations (resources and staging
    /// buffers, each as large as its memory requirements) have held at
    /// once since the device was made or the last reset.
    pub fn peak_bytes(&self) -> u64 {
        self.peak_bytes.load(Ordering::Relaxed)
    }

    /// Starts a new peak from what is held now.
    pub fn reset_peak_bytes(&self) {
        self.peak_bytes
            .store(self.live_bytes.load(Ordering::Relaxed), Ordering::Relaxed);
    }

    /// Errors the validation layer reported so far (empty when it is off).
    pub fn validation_errors(&self) -> Vec<String> {
        self.validation.errors()
    }

    /// True when the validation layer is on.
    pub fn validation_enabled(&self) -> bool {
        self.debug.is_some()
    }

    /// The ash instance (for hosts that share the device).
    pub fn instance(&self) -> &ash::Instance {
        &self.instance
    }

    /// The physical device (for hosts that share the device).
    pub fn physical_device(&self) -> vk::PhysicalDevice {
        self.physical
    }

    /// The ash device (for hosts that record vkem's work into their own command buffers).
    pub fn raw(&self) -> &ash::Device {
        &self.raw
    }

    /// The pipeline cache's contents, to store and give back to
    /// [`Device::merge_pipeline_cache`] in a later run.
    pub fn pipeline_cache_data(&self) -> Result<Vec<u8>> {
        // SAFETY: the cache is this device's and lives as long as it.
        unsafe { self.raw.get_pipeline_cache_data(self.pipeline_cache) }
            .context("vkGetPipelineCacheData failed")
    }

    /// Merges pipeline cache data an earlier run stored into this
    /// device's cache. Data whose header does not name this device and
    /// driver (vendor, device, cache UUID) is not handed to the driver:
    /// false. The caller checks the data's integrity (the driver trusts
    /// what follows the header).
    pub fn merge_pipeline_cache(&self, data: &[u8]) -> Result<bool> {
        if !pipeline_cache_header_matches(data, &self.info) {
            return Ok(false);
        }
        let info = vk::PipelineCacheCreateInfo::default().initial_data(data);
        // SAFETY: valid create info; `data` outlives the call.
        let loaded = unsafe { self.raw.create_pipeline_cache(&info, None) }
            .context("vkCreatePipelineCache failed")?;
        // SAFETY: both caches are this device's; the source is not in use.
        let merged = unsafe {
            self.raw
                .merge_pipeline_caches(self.pipeline_cache, &[loaded])
        };
        // SAFETY: merged (or failed); nothing else uses it.
        unsafe { self.raw.destroy_pipeline_cache(loaded, None) };
        merged.context("vkMergePipelineCaches failed")?;
        Ok(true)
    }

    /// Waits until the device is idle.
    pub fn wait_idle(&self) -> Result<()> {
        let _queue = self.lock_queue();
        // SAFETY: the device is valid; the queue lock keeps our submits out.
        unsafe { self.raw.device_wait_idle() }.context("vkDeviceWaitIdle failed (device lost?)")
    }

    /// The queue's lock, for a submit (a poisoned lock guards nothing
    /// broken: it holds no data).
    pub(crate) fn lock_queue(&self) -> MutexGuard<'_, ()> {
        self.queue_lock
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: every object made from this device holds an Arc to it, so
        // none is left; a host's device is only waited for; allocations go back before the device is destroyed,
        // the messenger before the instance.
        unsafe {
            let _ = self.raw.device_wait_idle();
            ManuallyDrop::drop(&mut self.allocator);
            self.raw.destroy_pipeline_cache(self.pipeline_cache, None);
            if !self.owned {
                // The host's device and instance are the host's to destroy.
                return;
            }
            self.raw.destroy_device(None);
            if let Some((loader, messenger)) = self.debug.take() {
                loader.destroy_debug_utils_messenger(messenger, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

/// Destroys a half-built device on an early error return.
struct Partial {
    instance: Option<ash::Instance>,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    device: Option<ash::Device>,
}

impl Drop for Partial {
    fn drop(&mut self) {
        // SAFETY: only objects that were created and not handed over remain.
        unsafe {
            if let Some(d) = self.device.take() {
                d.destroy_device(None);
            }
            if let Some((loader, m)) = self.debug.take() {
                loader.destroy_debug_utils_messenger(m, None);
            }
            if let Some(i) = self.instance.take() {
                i.destroy_instance(None);
            }
        }
    }
}
