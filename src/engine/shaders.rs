//! The SPIR-V of every shader variant, compiled by build.rs from its
//! variant table, with what SPIR-V reflection found each one binds, and the
//! generated table of which variant runs which pass ([`PASS_VARIANTS`]).

use super::recording::{ChebyshevStep, DetectorStep, Pass, PrefilterTarget};
use super::Resource;
use crate::model::chord::Model;
use crate::model::kernel::{BackProjector, Kernel};
use crate::model::lattice::LatticeKind;

/// One compiled (GLSL file, #defines) variant.
#[derive(Clone, Copy, Debug)]
pub struct ShaderVariant {
    /// Constant name in the table.
    pub name: &'static str,
    /// Source file in `glsl/`.
    pub file: &'static str,
    /// Its row in [`super::pass_table::PASSES`].
    pub row: usize,
    /// Preprocessor symbols defined for this variant.
    pub defines: &'static [&'static str],
    /// Workgroup shape (`WORKGROUP_X`, `_Y`, `_Z`), from `table::*_GROUP`.
    pub workgroup: [u32; 3],
    /// Every binding the entry point uses, from its SPIR-V decorations.
    pub uses: &'static [BindingUse],
    /// SPIR-V words as little-endian bytes.
    pub spirv: &'static [u8],
}

/// How a variant uses one binding: `readonly` is read, `writeonly` written,
/// neither both.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BindingUse {
    pub resource: Resource,
    pub read: bool,
    pub written: bool,
}

/// One row of [`PASS_VARIANTS`]: `variant` runs `pass` for the problems it
/// matches (`None`: any lattice, kernel, back-projector or model).
#[derive(Clone, Copy, Debug)]
pub struct PassVariant {
    pub pass: Pass,
    pub lattice: Option<LatticeKind>,
    pub kernels: Option<&'static [Kernel]>,
    pub back: Option<BackProjector>,
    pub model: Option<Model>,
    pub variant: ShaderVariant,
}

include!(concat!(env!("OUT_DIR"), "/shaders.rs"));

// The Rust structs that mirror GLSL blocks, checked against the SPIR-V.
include!(concat!(env!("OUT_DIR"), "/layouts.rs"));
