//! The integration tests that need a Vulkan device: lavapipe by default
//! (`VKEM_TEST_DEVICE` picks another), with the validation layer on; any
//! error it reports fails the test, and a machine without a device fails
//! every test here with a message saying so. One binary, one module per
//! subject. The GPU-free tests are in `tests/model`.

mod common;
#[path = "../support/line.rs"]
mod line;
#[path = "../support/profile.rs"]
mod profile;
#[path = "../support/rng.rs"]
mod rng;

mod adjoint;
mod attenuation;
mod bad_input;
mod batch;
mod chord;
mod collimator;
mod experiment;
mod host_integration;
mod kernels;
mod mlem;
mod osem;
mod physics;
mod plan;
mod prior;
mod processes;
mod psf;
mod reference_agreement;
mod roofline;
mod skips;
mod slabs;
mod stability;
mod stress;
mod validation;
mod views;
