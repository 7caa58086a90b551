//! What people would rather see than read: slices, maximum-intensity
//! projections and emission renderings of volumes on either lattice
//! ([`picture`]), and line plots and bar charts ([`plot`]), as PNG; the
//! Markdown tables of the reports ([`markdown`]).

pub mod markdown;
pub mod picture;
pub mod plot;
