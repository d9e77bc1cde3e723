//! The three networks of the method, composed from `nn` layers:
//! the body-part phase autoencoder (`pae`), the mixture-of-experts next-pose model (`moe`), and the motion
//! sampler (`sampler`) with its style encoder (`style`).

pub mod context_phase;
pub mod gradcheck;
pub mod moe;
pub mod pae;
pub mod sampler;
pub mod style;
