//! phasewise: stylized, editable motion in-betweening with part-wise phase.
//!
//! Data flows through the modules in this order:
//!
//! ```text
//! BVH file --motion::bvh--> Skeleton + Clip --motion::{kinematics,features}--> per-frame features
//!          --data--> windows, normalisation, dataset cache
//!          --nn (layers, forward + backward) / params (arena) / optim / io (checkpoints)--> trained networks
//!          --> frames --motion::bvh--> BVH file
//! ```
//!
//! The numeric core (`nn`, `check`, `params`, `optim`) is written by hand on top of [`kernels`]; there is no
//! ML framework. `Result` appears only at I/O boundaries (files, configs, the command line).

pub use phasewise_kernels as kernels;

pub mod api;
pub mod bench;
pub mod check;
pub mod data;
pub mod eval;
pub mod io;
pub mod models;
pub mod motion;
pub mod nn;
pub mod optim;
pub mod params;
pub mod plot;
pub mod rng;
pub mod runtime;
pub mod train;
