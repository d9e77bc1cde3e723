//! A measurement, not a test (ignored by default): what one evaluation window costs a learned in-betweener,
//! i.e. the sampler's rollout through the frozen BPMoE at batch 1 on ONE thread (the evaluation runs one
//! instance per `--threads` worker, each single-threaded), for the transition lengths of the protocol. It uses
//! the training forward (with its caches), an upper bound on the inference engine. docs/EVALUATION.md turns it into
//! the time of a whole evaluation run.
//! `cargo test --release --test eval_timing -- --ignored --nocapture`

use std::time::Instant;

use phasewise::kernels::Par;
use phasewise::models::moe::PoseLayout;
use phasewise::models::sampler::moe_step::MoeStep;
use phasewise::models::sampler::SeqCache;
use phasewise::rng::Rng;

mod timing_support;

use timing_support::{random_models, transition, RandomModels, PHASE_CHANNELS, STYLE_FRAMES};

/// Bandai's 21 feature joints as a chain-free stand-in: the root and 20 children of it (the width of the
/// state is what costs, not the hierarchy).
fn pose() -> PoseLayout {
    let parents: Vec<Option<usize>> = (0..21).map(|j| (j > 0).then_some(0)).collect();
    PoseLayout::new(&parents, 0, &[3, 4, 7, 8], &[5.0; 63]).expect("layout")
}

#[test]
#[ignore]
fn time_one_window_at_batch_1_on_one_thread() {
    let pose = pose();
    let pch = PHASE_CHANNELS;
    for size in ["small", "paper"] {
        let mut rng = Rng::new(3);
        let RandomModels { moe, moe_params: pd, config: cfg, mut sampler, params: p } =
            random_models(size, &pose, &mut rng);
        sampler.set_par(Par::Seq);
        let dec = MoeStep::new(&moe.decoder, &pose);
        for len in [10usize, 40, 160] {
            let (b, t, s) = (1, cfg.context + len, pose.state_dim());
            let states: Vec<f32> = (0..t * b * s).map(|_| 0.3 * rng.normal()).collect();
            let phases: Vec<f32> = (0..t * b * 2 * pch).map(|_| rng.normal()).collect();
            let style: Vec<f32> = (0..b * cfg.style_channels * STYLE_FRAMES).map(|_| rng.normal()).collect();
            let noise = vec![0.0; b * sampler.noise_dim()];
            let tr = transition(b, len, &states, &phases, &style, &noise);
            let mut seq = SeqCache::default();
            let mut best = f64::MAX;
            for _ in 0..3 {
                let t0 = Instant::now();
                sampler.rollout_forward(&p, &dec, &pd, &tr, &mut seq);
                best = best.min(t0.elapsed().as_secs_f64());
            }
            println!("{size}: one window of L = {len} at batch 1, one thread: {:.1} ms ({:.3} ms per generated frame, style CNN and warm-up included)", 1e3 * best, 1e3 * best / len as f64);
        }
    }
}
