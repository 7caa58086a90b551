//! The SPIR-V of every shader variant, compiled by build.rs from its table.

/// One compiled (GLSL file, #defines) variant.
#[derive(Clone, Copy, Debug)]
pub struct ShaderVariant {
    /// Constant name in the table.
    pub name: &'static str,
    /// Source file in `glsl/`.
    pub file: &'static str,
    /// Preprocessor symbols defined for this variant.
    pub defines: &'static [&'static str],
    /// SPIR-V words as little-endian bytes.
    pub spirv: &'static [u8],
}

include!(concat!(env!("OUT_DIR"), "/shaders.rs"));
