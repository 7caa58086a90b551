//! The thin unsafe layer: RAII wrappers over ash. Every object holds the
//! [`Device`] it came from (an `Arc`) and frees itself in `Drop`; the device
//! returns all memory to its allocator before it is destroyed.

mod command;
mod device;
mod memory;
mod pipeline;

pub use command::{Commands, Timestamps};
pub use device::{
    choose_adapter, list_adapters, AdapterInfo, Device, DeviceOptions, HostDevice, ValidationLog,
};
pub use memory::{Buffer, Image3d};
pub use pipeline::{BindingKind, Bound, ComputePipeline, DescriptorSet, PipelineLayout};
