//! Training: the shared loop (`common`), the processes it runs on (`comm`), and one recipe per stage.

pub mod comm;
pub mod common;
pub mod context_phase;
pub mod moe;
pub mod pae;
pub mod sampler;
