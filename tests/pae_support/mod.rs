//! The shipped PAE models (`assets/models/pae-{1,2,5}part`) and the phases of the shipped clips
//! (`assets/clips/`), for the tests and figure writers that measure them.
#![allow(dead_code)]

use std::path::PathBuf;

use phasewise::models::pae::{self, Pae};
use phasewise::params::Params;
use phasewise::train::pae::{clip_phases, ClipPhases};

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The shipped PAE of the `parts`-part scheme.
pub fn model(parts: usize) -> (Pae, Params) {
    pae::load(&root().join(format!("assets/models/pae-{parts}part/model.safetensors"))).unwrap()
}

/// The phases model `m` gives the shipped clip `name`.
pub fn clip(m: &(Pae, Params), name: &str) -> ClipPhases {
    clip_phases(&m.0, &m.1, &root().join("assets/clips").join(name)).unwrap()
}
