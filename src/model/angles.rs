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

/// Per-view table entry of a per-view geometry (`ViewTable` in
/// glsl/include/sampling.glsl; [`crate::model::vectors`]): sample `s` of
/// the ray through detector coordinates `(u, v)` of the view sits at
/// `origin + u u_axis + v v_axis + t_s ray`. The axes are orthogonal to the
/// ray (so `t` is the position along it, `x . ray`, for every ray), and the
/// duals recover `(u, v)` from a point: `u = (x - origin) . u_dual`. The
/// `reach_*` are the half-extents of one basis function's support, grown
/// by the margin, along u, v (detector units) and t; `inv_area` is
/// `1 / |u_axis x v_axis|`, the detector's pixels per unit area across the
/// rays, for the voxel-driven back-projector.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ViewEntry {
    pub origin: [f32; 3],
    pub reach_u: f32,
    pub u_axis: [f32; 3],
    pub reach_v: f32,
    pub v_axis: [f32; 3],
    pub reach_t: f32,
    pub ray: [f32; 3],
    pub inv_area: f32,
    pub u_dual: [f32; 3],
    pub pad0: f32,
    pub v_dual: [f32; 3],
    pub pad1: f32,
}
