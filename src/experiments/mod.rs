//! The runs built from the engine: the paper's experiment ([`paper`],
//! Section 5 of Finkbeiner et al.) and the run time against error of every
//! projector pair ([`bench`](mod@bench)); the SPECT scene of attenuation and
//! its correction ([`spect`]).

pub mod bench;
pub mod paper;
pub mod roofline;
pub mod spect;
