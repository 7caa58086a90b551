//! vkem: MLEM emission tomography on the Cartesian (CC) and body-centred
//! cubic (BCC) lattices, as a raw Vulkan compute engine.
//!
//! Layers, from the problem down to the driver; each uses only those below:
//! - [`model`]: the problem's definitions (lattices, geometry and sample
//!   placement, kernels, phantoms, noise; DESIGN sections 1 to 3, 6 and 7),
//!   shared by GPU and CPU code, with no Vulkan in them;
//! - [`mlem`]: the algorithm's host math: safety rules, figures of merit,
//!   the data scale and the iteration log;
//! - [`reference`](mod@reference): the f64 CPU twin of every pass, the tests' oracle;
//! - [`engine`]: the safe engine of passes (the resource table, pipelines,
//!   limits, recording and barriers, transfers, the MLEM driver);
//! - [`vk`]: the thin unsafe layer of RAII wrappers over ash;
//! - [`io`]: raw, TIFF and OpenEXR data with JSON sidecars;
//! - [`report`]: slices, renderings and plots as PNG;
//! - [`experiments`]: the paper's experiment and the run time against error
//!   of every projector pair;
//! - [`job`]: the application layer: a reconstruction's request, its
//!   validation and its run from files, for the CLI, batches and hosts;
//! - [`cli`]: the command line, one module per subcommand, parsing plus a
//!   call into the library;
//! - [`interrupt`]: Ctrl-C stops a long run between submits;
//! - [`error`]: what a failure is the fault of (input, file system,
//!   device, interrupted, vkem itself), for exit codes and exceptions.

pub mod batch;
pub mod cli;
pub mod engine;
pub mod error;
pub mod experiments;
pub mod interrupt;
pub mod io;
pub mod job;
pub mod mlem;
pub mod model;
pub mod reference;
pub mod report;
pub mod vk;
