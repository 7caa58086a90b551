//! What a failure is the fault of, at the library's edge: the user's
//! input, the file system, the device, a stop the user asked for, or vkem
//! itself. The CLI's exit status and the Python package's exception class
//! follow from [`kind`], which reads the error's chain of causes by type,
//! never its message.
//!
//! The library reports errors as `anyhow::Error`. Device faults carry a
//! Vulkan result (`ash::vk::Result`, kept in the chain by `.context`), a
//! gpu-allocator error or a [`DeviceFault`]; vkem's own faults an
//! [`Internal`]; a Ctrl-C an [`Interrupted`]; file-system failures a
//! `std::io::Error`. Everything else is a refusal of the input: a file, a
//! field, a value or a setting, named in the message.

/// What a failure is the fault of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorKind {
    /// The input: a file's contents, an argument, a setting, or a problem
    /// the device cannot hold. The message names it.
    Input,
    /// The file system: a file that cannot be opened, read or written.
    Io,
    /// The device or its driver: no Vulkan, out of device memory, a lost
    /// device, a failed submit.
    Device,
    /// The user stopped the run (Ctrl-C, a Python `KeyboardInterrupt`).
    Interrupted,
    /// vkem itself: a broken invariant or a validation-layer error.
    Internal,
}

impl ErrorKind {
    /// The CLI's exit status: 2 for input (as clap's for a bad command
    /// line), the sysexits codes for the file system (74), the device (69)
    /// and vkem itself (70), 130 after Ctrl-C.
    pub fn exit_code(self) -> i32 {
        match self {
            ErrorKind::Input => 2,
            ErrorKind::Io => 74,
            ErrorKind::Device => 69,
            ErrorKind::Interrupted => 130,
            ErrorKind::Internal => 70,
        }
    }
}

/// A device fault described in words (the Vulkan result, where there is
/// one, is in the message).
#[derive(Debug)]
pub struct DeviceFault(pub String);

/// A fault of vkem's own.
#[derive(Debug)]
pub struct Internal(pub String);

/// The run was stopped at the user's request.
#[derive(Debug)]
pub struct Interrupted(pub String);

/// `Display` (the message) and `std::error::Error` for an error type that
/// is one message, `struct Name(String)`.
macro_rules! message_error {
    ($($t:ty),*) => {$(
        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(&self.0)
            }
        }
        impl std::error::Error for $t {}
    )*};
}
pub(crate) use message_error;

message_error!(DeviceFault, Internal, Interrupted);

/// What `e` is the fault of, from the types in its chain: the first of
/// interrupted, internal, device and file system found, else input.
pub fn kind(e: &anyhow::Error) -> ErrorKind {
    let chain = || e.chain();
    if chain().any(|c| c.is::<Interrupted>()) {
        ErrorKind::Interrupted
    } else if chain().any(|c| c.is::<Internal>()) {
        ErrorKind::Internal
    } else if chain().any(|c| {
        c.is::<DeviceFault>()
            || c.is::<ash::vk::Result>()
            || c.is::<ash::LoadingError>()
            || c.is::<gpu_allocator::AllocationError>()
    }) {
        ErrorKind::Device
    } else if chain().any(|c| c.is::<std::io::Error>()) {
        ErrorKind::Io
    } else {
        ErrorKind::Input
    }
}

/// The file-system error in `e`'s chain, if any (for a caller that tells
/// a missing file from an existing one).
pub fn io_error(e: &anyhow::Error) -> Option<&std::io::Error> {
    e.chain().find_map(|c| c.downcast_ref::<std::io::Error>())
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::{anyhow, Context as _};

    #[test]
    fn the_kind_follows_the_causes_types_not_the_message() {
        let input = anyhow!("device lost, out of memory, cannot read: only words");
        assert_eq!(kind(&input), ErrorKind::Input);
        let vulkan: Result<(), ash::vk::Result> = Err(ash::vk::Result::ERROR_DEVICE_LOST);
        let e = vulkan
            .context("vkQueueSubmit")
            .context("MLEM iterations")
            .unwrap_err();
        assert_eq!(kind(&e), ErrorKind::Device);
        let file = std::fs::read("/nonexistent/vkem/file").context("reading the input");
        let e = file.unwrap_err();
        assert_eq!(kind(&e), ErrorKind::Io);
        assert_eq!(
            io_error(&e).map(std::io::Error::kind),
            Some(std::io::ErrorKind::NotFound)
        );
        let e = anyhow::Error::new(DeviceFault("submit failed".into())).context("a run");
        assert_eq!(kind(&e), ErrorKind::Device);
        let e = anyhow::Error::new(Internal("validation".into())).context("a run");
        assert_eq!(kind(&e), ErrorKind::Internal);
        let e = anyhow::Error::new(Interrupted("Ctrl-C".into())).context("a run");
        assert_eq!(kind(&e), ErrorKind::Interrupted);
        assert_eq!(kind(&e).exit_code(), 130);
    }
}
