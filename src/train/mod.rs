//! Training: the shared loop (`common`) and one recipe per stage.

pub mod common;
pub mod context_phase;
pub mod moe;
pub mod pae;
pub mod sampler;
