//! What people would rather see than read: slices, maximum-intensity
//! projections and emission renderings of volumes on either lattice
//! ([`picture`]), and line plots and bar charts ([`plot`]), as PNG.

pub mod picture;
pub mod plot;
