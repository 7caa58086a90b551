//! vkem: MLEM emission tomography on the Cartesian (CC) and body-centred
//! cubic (BCC) lattices, as a raw Vulkan compute engine.
//!
//! Layers, from the problem down to the driver:
//! - [`lattice`], [`geometry`], [`kernel`], [`phantom`]: the problem's
//!   definitions (DESIGN sections 1 to 3, 6 and 7), shared by GPU and CPU code;
//! - [`mlem`]: the algorithm's safety rules and its log;
//! - [`reference`](mod@reference): the f64 CPU twin of every pass, the tests' oracle;
//! - [`engine`]: the safe engine of passes (resources, recording, barriers);
//! - [`vk`]: the thin unsafe layer of RAII wrappers over ash;
//! - [`io`] and [`formats`]: raw, TIFF and OpenEXR data with JSON sidecars;
//!   [`picture`]: slices, renderings and plots;
//! - [`simulate`]: Poisson noise at a count scale or a target PSNR;
//! - [`experiment`] and [`bench`](mod@bench): the paper's experiments and the run time
//!   against error of every projector pair;
//! - [`interrupt`]: Ctrl-C stops a long run between submits.

pub mod bench;
pub mod engine;
pub mod experiment;
pub mod formats;
pub mod geometry;
pub mod interrupt;
pub mod io;
pub mod kernel;
pub mod lattice;
pub mod mlem;
pub mod phantom;
pub mod picture;
pub mod reference;
pub mod shaders;
pub mod simulate;
pub mod vk;
