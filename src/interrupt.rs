//! Ctrl-C. A long run stops at the next submit, between iterations, with
//! an error that says where it stopped. Outputs are written under a
//! temporary name and renamed (src/io.rs), so an interrupted run leaves
//! nothing half-written under a final name.

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Asks the running work to stop (what the Ctrl-C handler does).
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Withdraws a stop request once it has been acted on, so that the next
/// run goes ahead (a library host, such as the Python bindings, stops
/// one reconstruction and keeps the process).
pub fn clear() {
    REQUESTED.store(false, Ordering::SeqCst);
}

/// True once a stop was asked for.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

/// Installs the process's Ctrl-C handler. The first Ctrl-C asks the work to
/// stop at its next submit; a second one ends the process at once with
/// status 130.
pub fn install() -> anyhow::Result<()> {
    ctrlc::set_handler(|| {
        if REQUESTED.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
    })?;
    Ok(())
}
