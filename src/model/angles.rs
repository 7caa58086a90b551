//! The per-angle table every pass reads (`AngleTable` in
//! glsl/include/sampling.glsl), below both the geometry that fills it and
//! the chord model that derives its own table from it.

use bytemuck::{Pod, Zeroable};

/// Per-angle table entry: direction cosines (rounded once from f64) and the
/// cell's half-extents along e_u and e_d at that angle.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct AngleEntry {
    pub cos: f32,
    pub sin: f32,
    pub cell_half_u: f32,
    pub cell_half_t: f32,
}
