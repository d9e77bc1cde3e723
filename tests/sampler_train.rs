//! The stage-2 recipe end to end at tiny size: a dataset built from the real walk fixture, stand-in phase
//! labels (synthetic sinusoids: each part/channel advances at its own constant frequency, so the labels are
//! exactly periodic and dS is that frequency), a randomly initialised tiny BPMoE (frozen), and a few steps of
//! the shared training loop. Checks that it runs, writes its checkpoint, stays finite, and leaves the BPMoE
//! untouched.

use std::sync::Arc;

mod sampler_support;
use phasewise::models::moe::PoseLayout;
use phasewise::models::sampler::{Sampler, SamplerConfig};
use phasewise::models::style::StyleInput;
use phasewise::params::Params;
use phasewise::rng::Rng;
use phasewise::train::common::{self, RunOptions};
use phasewise::train::sampler::{default_train_config, tta_cap_for, warm_start, SamplerData, SamplerWorker, MAX_LEN};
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

/// Long-transition training (`--max-len` above 51): the train split becomes sources of 10 + max_len frames,
/// and each crop is faced by itself, as the evaluation windows are. The facing frame's centre is the mean
/// hip XZ of the window (`data::features::window_facing`), so every gathered crop's hip XZ averages to 0;
/// a crop cut from features faced over its whole source would not (the walk moves metres).
#[test]
fn long_transitions_crop_sources_faced_by_themselves() {
    let root = std::env::temp_dir().join(format!("phasewise-sampler-long-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let ds = walk_dataset(&root);
    let pose = PoseLayout::from_dataset(&ds).unwrap();
    let longest = ds.sequences.iter().map(|s| s.frames).max().unwrap();
    let max_len = 90;
    assert!(longest >= 10 + max_len + 40, "the walk fixture has {longest} frames, too short for this test");
    let labels = stand_in_labels(&ds, 2, 2);
    let ds = Arc::new(ds);
    let data =
        SamplerData::build_long(Arc::clone(&ds), &pose, Arc::new(labels.clone()), 2, 7, StyleInput::Phase, max_len)
            .unwrap_or_else(|e| panic!("{e}"));
    let long = data.long.as_ref().expect("max_len 90 needs long sources");
    assert!(long.sources.iter().all(|w| w.len as usize == 10 + max_len));
    assert!(!data.train_chunks.is_empty());
    assert!(data.train_chunks.iter().flatten().all(|&i| i < long.sources.len()));
    // Validation keeps the 61-frame windows, so its loss stays comparable with a default run's.
    assert!(data.val_chunks.iter().flatten().all(|&i| data.windows[i].frames == 61));
    // Up to 51 frames the 61-frame windows hold every crop: the default data.
    let short = SamplerData::build_long(Arc::clone(&ds), &pose, Arc::new(labels), 2, 7, StyleInput::Phase, 51).unwrap();
    assert!(short.long.is_none());
    assert!(SamplerData::build_long(
        Arc::clone(&ds),
        &pose,
        Arc::new(stand_in_labels(&ds, 2, 2)),
        2,
        7,
        StyleInput::Phase,
        19
    )
    .is_err());

    let mut rng = Rng::new(5);
    let (mcfg, pd, moe) = tiny_moe(&pose, 2, 2, &mut rng);
    let mut cfg = SamplerConfig::tiny(pose.state_dim(), &[2; 2], mcfg.z_dim, 1.0 / 30.0);
    cfg.tta_cap = tta_cap_for(cfg.context, max_len);
    assert_eq!(cfg.tta_cap, 95.0);
    let mut p = Params::new();
    let sampler = Sampler::new(&mut p, cfg, &mut rng);
    let s = pose.state_dim();
    let hip = pose.hip_pos();
    let worker = SamplerWorker::new(Arc::new(sampler), Arc::new(moe), Arc::new(pd), Arc::new(pose), Arc::new(data), 0);
    assert_eq!(worker.max_len_at(0), max_len, "no curriculum: the whole range from the first step");
    // The lengths: uniform over 20..=90 by default; with a long share of 0.25, a quarter above 40.
    let mut worker = worker;
    let share_above_40 = |w: &SamplerWorker, rng: &mut Rng| {
        let lens: Vec<usize> = (0..4000).map(|_| w.draw_len(max_len, rng)).collect();
        assert!(lens.iter().all(|l| (20..=max_len).contains(l)), "a length outside 20..={max_len}");
        assert!(lens.contains(&20) && lens.contains(&max_len));
        lens.iter().filter(|&&l| l > 40).count() as f64 / lens.len() as f64
    };
    let uniform = share_above_40(&worker, &mut rng);
    assert!((uniform - 50.0 / 71.0).abs() < 0.03, "{uniform}");
    worker.long_share = Some(0.25);
    let mixed = share_above_40(&worker, &mut rng);
    assert!((mixed - 0.25).abs() < 0.03, "{mixed}");
    worker.long_share = None;
    // One length per step (`length_per_step`): a function of the seed and the step, whichever worker asks,
    // spread over the range.
    assert_eq!(worker.step_len(max_len, 3), None);
    worker.length_per_step = Some(7);
    let lens: Vec<usize> = (0..2000).map(|s| worker.step_len(max_len, s).unwrap()).collect();
    assert_eq!(lens, (0..2000).map(|s| worker.clone().step_len(max_len, s).unwrap()).collect::<Vec<_>>());
    assert!(lens.iter().all(|l| (20..=max_len).contains(l)));
    assert!((lens.iter().filter(|&&l| l > 40).count() as f64 / 2000.0 - 50.0 / 71.0).abs() < 0.05);
    worker.length_per_step = Some(8);
    assert_ne!(lens, (0..2000).map(|s| worker.step_len(max_len, s).unwrap()).collect::<Vec<_>>());
    worker.length_per_step = None;
    for len in [20, 55, max_len] {
        let t = 10 + len;
        let states = worker.train_states(0, len, &mut rng);
        let b = states.len() / (t * s);
        assert_eq!(states.len(), t * b * s);
        for bi in 0..b {
            let (mut x, mut z) = (0.0f64, 0.0f64);
            for f in 0..t {
                let row = &states[(f * b + bi) * s..(f * b + bi + 1) * s];
                x += row[hip.start] as f64;
                z += row[hip.start + 2] as f64;
            }
            let (mx, mz) = (x / t as f64, z / t as f64);
            assert!(
                mx.abs() < 1e-3 && mz.abs() < 1e-3,
                "L {len}, window {bi}: the crop's mean hip XZ is ({mx}, {mz}) cm, not 0"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// A fine-tune (`--init-from`) starts from an earlier run's weights: they load exactly, a tta cap of
/// another length and another noise scale are accepted (they have no weights), the pace input is added with
/// zero weights, another architecture is refused and leaves the weights untouched, and so does a checkpoint
/// that is not a sampler's.
#[test]
fn warm_start_loads_a_sampler_run_and_refuses_another_model() {
    let root = std::env::temp_dir().join(format!("phasewise-sampler-warm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let pose = PoseLayout::from_dataset(&walk_dataset(&root)).unwrap();
    let mut rng = Rng::new(9);
    let cfg = SamplerConfig::tiny(pose.state_dim(), &[2; 2], 4, 1.0 / 30.0);
    let mut trained = Params::new();
    let _ = Sampler::new(&mut trained, cfg.clone(), &mut rng);
    let json =
        |c: &SamplerConfig| serde_json::json!({ "model": { "kind": "sampler", "config": c }, "train": {} }).to_string();
    let file = root.join("model.safetensors");
    phasewise::io::checkpoint::save(&file, &trained, &json(&cfg), None).unwrap();

    let fresh = |c: &SamplerConfig, seed: u64| {
        let mut p = Params::new();
        let _ = Sampler::new(&mut p, c.clone(), &mut Rng::new(seed));
        p
    };
    let mut long_cfg = cfg.clone();
    long_cfg.tta_cap = tta_cap_for(long_cfg.context, 160);
    let mut p = fresh(&long_cfg, 1);
    assert_ne!(p.as_slice(), trained.as_slice());
    let (read, step) = warm_start(&mut p, &long_cfg, &root).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((read, step), (file.clone(), None));
    assert_eq!(p.as_slice(), trained.as_slice(), "the weights carry over exactly");

    // The noise's scale is a training setting: a fine-tune may change it.
    let mut quiet = cfg.clone();
    quiet.noise_std = 0.0;
    let mut p = fresh(&quiet, 1);
    warm_start(&mut p, &quiet, &root).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(p.as_slice(), trained.as_slice());

    // The pace input widens the offset encoder's first layer: the earlier weights load into the state's
    // columns, the pace columns start at zero, and every other slot is copied exactly.
    let mut paced = cfg.clone();
    paced.pace_from = vec![pose.hip_pos().start, pose.hip_pos().start + 2];
    let mut p = fresh(&paced, 1);
    warm_start(&mut p, &paced, &root).unwrap_or_else(|e| panic!("{e}"));
    let (od, sd) = (paced.offset_dim(), paced.state_dim);
    for (id, slot) in p.iter() {
        let want = trained.value(trained.id(&slot.name).unwrap());
        let got = p.value(id);
        if slot.name == "sampler.offset_enc.l1.w" {
            for (g, w) in got.chunks_exact(od).zip(want.chunks_exact(sd)) {
                assert_eq!(&g[..sd], w);
                assert_eq!(&g[sd..], &[0.0, 0.0]);
            }
        } else {
            assert_eq!(got, want, "{}", slot.name);
        }
    }

    let mut other = cfg.clone();
    other.dec_hidden += 1;
    let mut p = fresh(&other, 1);
    let before = p.as_slice().to_vec();
    let e = warm_start(&mut p, &other, &file).unwrap_err();
    assert!(e.contains("dec_hidden"), "{e}");
    assert_eq!(p.as_slice(), &before[..], "a refused start leaves the weights");

    let moe_like = root.join("moe.safetensors");
    let moe_json = serde_json::json!({ "model": { "kind": "moe", "config": cfg }, "train": {} }).to_string();
    phasewise::io::checkpoint::save(&moe_like, &trained, &moe_json, None).unwrap();
    let mut p = fresh(&cfg, 1);
    let e = warm_start(&mut p, &cfg, &moe_like).unwrap_err();
    assert!(e.contains("not a sampler"), "{e}");
    let e = warm_start(&mut p, &cfg, &root.join("nosuch")).unwrap_err();
    assert!(e.contains("nosuch"), "{e}");
    assert_eq!(p.as_slice(), fresh(&cfg, 1).as_slice());
    let _ = std::fs::remove_dir_all(&root);
}
