//! The runs built from the engine: the paper's experiment ([`paper`],
//! Section 5 of Finkbeiner et al.) and the run time against error of every
//! projector pair ([`bench`](mod@bench)).

pub mod bench;
pub mod paper;
