//! The stage-2 recipe end to end at tiny size: a dataset built from the real walk fixture, stand-in phase
//! labels (synthetic sinusoids: each part/channel advances at its own constant frequency, so the labels are
//! exactly periodic and dS is that frequency), a randomly initialised tiny BPMoE (frozen), and a few steps of
//! the shared training loop. Checks that it runs, writes its checkpoint, stays finite, and leaves the BPMoE
//! untouched.

use std::sync::Arc;

mod sampler_support;
use phasewise::models::moe::PoseLayout;
use phasewise::models::sampler::{Sampler, SamplerConfig};
use phasewise::params::Params;
use phasewise::rng::Rng;
use phasewise::train::common::{self, RunOptions};
use phasewise::train::sampler::{default_train_config, SamplerData, SamplerWorker, MAX_LEN};
use sampler_support::{stand_in_labels, tiny_moe, walk_dataset};

#[test]
fn a_few_recipe_steps_run_finite_and_keep_the_moe_frozen() {
    let root = std::env::temp_dir().join(format!("phasewise-sampler-train-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let ds = walk_dataset(&root);
    let pose = PoseLayout::from_dataset(&ds).unwrap();
    let (parts, channels) = (2, 2);
    let labels = stand_in_labels(&ds, parts, channels);
    let data = SamplerData::build(&ds, &pose, &labels, 2, 7).unwrap();
    assert!(data.train_chunks.len() >= 2, "{} chunks", data.train_chunks.len());
    assert!(data.windows.iter().all(|w| w.frames >= 10 + MAX_LEN));
    let mut rng = Rng::new(5);
    let (mcfg, pd, moe) = tiny_moe(&pose, parts, channels, &mut rng);
    let moe_before = pd.as_slice().to_vec();
    let cfg = SamplerConfig::tiny(pose.state_dim(), &[channels; 2], mcfg.z_dim, 1.0 / 30.0);
    let mut p = Params::new();
    let sampler = Sampler::new(&mut p, cfg.clone(), &mut rng);
    let pd = Arc::new(pd);
    let worker =
        SamplerWorker::new(Arc::new(sampler), Arc::new(moe), Arc::clone(&pd), Arc::new(pose), Arc::new(data), 4);
    assert_eq!(worker.max_len_at(0), 20);
    assert_eq!(worker.max_len_at(2), 30);
    assert_eq!(worker.max_len_at(100), 40);
    let mut tc = default_train_config(6, 11);
    tc.checkpoint_every = 3;
    tc.val_every = 3;
    let out = root.join("run");
    let outcome =
        common::train(&worker, &mut p, &serde_json::json!({"tiny": true}), &tc, &RunOptions::new(&out), &mut |_| {})
            .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(outcome.steps_done, 6);
    assert!(outcome.log.iter().all(|r| r.loss.is_finite() && r.grad_norm.is_finite()), "{:?}", outcome.log);
    assert!(out.join(common::CHECKPOINT_FILE).exists() && out.join(common::MODEL_FILE).exists());
    assert!(p.as_slice().iter().all(|v| v.is_finite()));
    assert_eq!(pd.as_slice(), &moe_before[..], "the BPMoE changed");
    let _ = std::fs::remove_dir_all(&root);
}
