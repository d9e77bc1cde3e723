//! The real BVH fixtures (`tests/fixtures/bvh/real`) as clips, and the small folders of them that the dataset
//! and evaluation tests build their worlds from.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use phasewise::motion::{bvh, kinematics, Clip};

/// The real fixture `name` (a file of `tests/fixtures/bvh/real`).
pub fn fixture(name: &str) -> Clip {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bvh/real").join(name);
    bvh::load(&p).unwrap_or_else(|e| panic!("{e}"))
}

/// A real clip played `slow` times slower: resampled to 30 * slow fps, then called 30 fps.
pub fn slowed(name: &str, slow: f64) -> Clip {
    let mut c = kinematics::resample(&fixture(name), 30.0 * slow);
    c.frame_time = 1.0 / 30.0;
    c
}

/// Writes three styles of Bandai-named clips into the folder `d`: normal (two walks, ~124 and ~155 frames),
/// sad (a run, ~127) and happy (a walk, ~140).
pub fn write_three_styles(d: &Path) {
    let walk = "dataset-1_walk_normal_002.bvh";
    bvh::write(&slowed(walk, 4.0), &d.join("dataset-1_walk_normal_001.bvh")).unwrap();
    bvh::write(&slowed(walk, 5.0), &d.join("dataset-1_walk_normal_002.bvh")).unwrap();
    bvh::write(&slowed("dataset-1_run_normal_001.bvh", 5.5), &d.join("dataset-1_run_sad_001.bvh")).unwrap();
    bvh::write(&slowed(walk, 4.5), &d.join("dataset-1_walk_happy_001.bvh")).unwrap();
}
