//! An iteration as data: an ordered list of operations, each reading and
//! writing what its pass's shader variant does (reflected from its SPIR-V,
//! [`super::PairKey::access`]), and the one function that derives the
//! barriers between them ([`plan_barriers`]).
//!
//! - `pass`: the passes, generated from the pass table, and their push
//!   constants;
//! - `barriers`: the operations and the barriers between them;
//! - `dispatches`: a problem's sizes and forms, and the dispatch of a pass;
//! - `script`: the pair's script, which passes make each step of MLEM.

mod barriers;
mod dispatches;
mod pass;
mod script;
#[cfg(test)]
mod tests;

pub use super::resources::Resource;
pub use barriers::{plan_barriers, Access, Barrier, Op};
pub use dispatches::{
    Angles, Dispatches, GatherForm, PrefilterDispatch, SubsetSensitivity, MAX_CORRECTION_GROUPS,
};
pub use pass::{ChebyshevStep, DetectorStep, Pass, PassConstants, PrefilterTarget, Threads};
pub use script::{mlem_ops, osem_ops, Phase, Recorded};
