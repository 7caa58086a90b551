//! The application layer: the jobs vkem runs from files, as the command
//! line, a batch and a host call them. A [`Request`] says what one
//! reconstruction reads, how it reconstructs and what it writes;
//! [`reconstruct::Reconstructor`] runs requests on one device, reusing its
//! engine and caching sensitivities between them. The CLI (`crate::cli`)
//! is parsing plus a call into this module; the Python bindings use its
//! rules (`StartSpec`, `choose_model`) and nothing of the CLI.
//!
//! - [`request`]: the request, its defaults, and its options as a
//!   manifest or Python's keywords give them;
//! - [`batch`](mod@batch): many requests in one process, on one or more
//!   devices, resumable and shardable;
//! - [`manifest`]: a batch's scans, each with its options read into a
//!   request;
//! - [`reconstruct`]: its validation and its run;
//! - [`stitch`]: the parts of a problem spread over processes joined;
//! - [`scan`]: reading vkem's projection files or a scanner's TIFFs with
//!   the geometry given;
//! - [`options`]: the device, lattice and step options every job shares.

pub mod batch;
pub mod manifest;
pub mod options;
pub mod reconstruct;
pub mod request;
pub mod scan;
pub mod stitch;

pub use reconstruct::{choose_model, run_record, Outcome, Reconstructor, RunRecord, StartSpec};
pub use request::Request;
