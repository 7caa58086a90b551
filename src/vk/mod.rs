//! The thin unsafe layer: RAII wrappers over ash. Every object holds the
//! [`Device`] it came from (an `Arc`) and frees itself in `Drop`; the device
//! returns all memory to its allocator before it is destroyed. Only the
//! device and the adapter listing are public (a host lends its device
//! through [`Device::from_raw`]); the objects the engine makes are
//! `pub(crate)`, so no outside code holds a raw resource.

mod command;
mod device;
mod memory;
mod pipeline;

pub(crate) use command::{Commands, Timestamps};
pub use device::{
    choose_adapter, list_adapters, AdapterInfo, Device, DeviceOptions, HostDevice, ValidationLog,
};
pub(crate) use memory::{Buffer, Image3d};
pub(crate) use pipeline::{BindingKind, Bound, ComputePipeline, DescriptorSet, PipelineLayout};
