//! The GPU-free tests of the problem's definitions (lattices and their
//! nearest-neighbour function, the chord model, phantoms and their exact
//! projections): no Vulkan device is needed, so they run first and anywhere
//! (`cargo test --test model`). The kernels' and the geometry's own unit
//! tests are in the library (`cargo test --lib`).

#[path = "../support/line.rs"]
mod line;
#[path = "../support/profile.rs"]
mod profile;
#[path = "../support/rng.rs"]
mod rng;

mod axis;
mod chord;
mod lattice;
mod phantom;
