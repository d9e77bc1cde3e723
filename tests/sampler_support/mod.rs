//! The tiny stage-2 world `tests/sampler_train.rs` and `tests/sampler_motion_style.rs` train in: a dataset
//! built from the real walk fixture, exactly periodic stand-in phase labels, and a randomly initialised tiny
//! BPMoE (frozen by the tests).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use phasewise::data::build::{self, BuildOptions};
use phasewise::data::phase_labels::{wrap_half, PhaseLabels, PhaseLabelsMeta};
use phasewise::data::{Dataset, Settings};
use phasewise::models::moe::{Moe, MoeConfig, PoseLayout};
use phasewise::motion::profile::builtin;
use phasewise::motion::{bvh, kinematics};
use phasewise::params::Params;
use phasewise::rng::Rng;

/// Six takes of the real walk fixture slowed 4.2x..5.2x (31 frames: 130..161 frames each, so each holds a
/// 120-frame style clip), written as BVH to `root/dataset-1`. Returns that folder.
pub fn walk_folder(root: &Path) -> PathBuf {
    let d = root.join("dataset-1");
    std::fs::create_dir_all(&d).unwrap();
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bvh/real/dataset-1_walk_normal_002.bvh");
    let clip = bvh::load(&src).unwrap();
    for take in 1..=6u32 {
        let slow = 4.0 + 0.2 * take as f64;
        let mut c = kinematics::resample(&clip, 30.0 * slow);
        c.frame_time = 1.0 / 30.0;
        bvh::write(&c, &d.join(format!("dataset-1_walk_normal_{take:03}.bvh"))).unwrap();
    }
    d
}

/// The bandai dataset of [`walk_folder`] (written under `root`; the caller removes `root`).
pub fn walk_dataset(root: &Path) -> Dataset {
    let opts = BuildOptions {
        folders: vec![walk_folder(root)],
        profile: builtin("bandai").unwrap(),
        settings: Settings::default(),
    };
    build::build(&opts, &|_| {}).unwrap_or_else(|e| panic!("{e}"))
}

/// Exactly periodic stand-in phase labels: channel c advances at 1 + c/4 Hz with amplitude 1 + c/10 and shift
/// offset c/10, so dS is that frequency.
pub fn stand_in_labels(ds: &Dataset, parts: usize, channels: usize) -> PhaseLabels {
    let n: usize = ds.sequences.iter().map(|s| s.frames).sum();
    let w = parts * channels;
    let fps = ds.settings.fps as f32;
    let (mut amp, mut shift, mut dshift) = (vec![0.0; n * w], vec![0.0; n * w], vec![0.0; n * w]);
    for seq in &ds.sequences {
        for t in 0..seq.frames {
            for c in 0..w {
                let f = 1.0 + 0.25 * c as f32; // Hz
                let i = (seq.offset + t) * w + c;
                amp[i] = 1.0 + 0.1 * c as f32;
                shift[i] = wrap_half(f * t as f32 / fps + 0.1 * c as f32);
                dshift[i] = f;
            }
        }
    }
    let meta = PhaseLabelsMeta {
        parts,
        part_names: (0..parts).map(|i| format!("p{i}")).collect(),
        channels,
        fps,
        frames: n,
        model: "stand-in".into(),
    };
    PhaseLabels { meta, freq: dshift.clone(), offset: vec![0.0; n * w], amp, shift, dshift }
}

/// A randomly initialised tiny BPMoE for `parts` x `channels` phases on `pose`, drawn from `rng` into fresh
/// parameters: (its config, its parameters, the model).
pub fn tiny_moe(pose: &PoseLayout, parts: usize, channels: usize, rng: &mut Rng) -> (MoeConfig, Params, Moe) {
    let mcfg = MoeConfig::tiny(2 * parts * channels);
    let mut pd = Params::new();
    let moe = Moe::new(&mut pd, pose, &mcfg, rng);
    (mcfg, pd, moe)
}
