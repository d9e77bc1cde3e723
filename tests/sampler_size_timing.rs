//! Sizes of the two configurations on RSMT's 23-joint skeleton, and (ignored by default: a measurement, not a
//! test) the time of one training step at batch 32 over 40 frames through a randomly initialised BPMoE.
//! `cargo test --release -p phasewise --test sampler_size_timing -- --ignored --nocapture`

use std::time::Instant;

use phasewise::kernels::Par;
use phasewise::models::moe::PoseLayout;
use phasewise::models::sampler::moe_step::MoeStep;
use phasewise::models::sampler::{
    macs, param_count, rollout_loss, LossWeights, PhaseTargets, Sampler, SamplerConfig, SeqCache,
};
use phasewise::params::Params;
use phasewise::rng::Rng;

mod timing_support;

use timing_support::{random_models, transition, RandomModels, PHASE_CHANNELS, STYLE_FRAMES};

fn rsmt_pose() -> PoseLayout {
    let p: [i32; 23] = [-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 12, 13, 12, 15, 16, 17, 12, 19, 20, 21];
    let parents: Vec<Option<usize>> = p.iter().map(|&q| (q >= 0).then_some(q as usize)).collect();
    PoseLayout::new(&parents, 0, &[3, 4, 7, 8], &[5.0; 69]).expect("RSMT layout")
}

/// P = 10 phase channels (2 parts x 5), z 32: the per-frame MACs of the paper config should come out near
/// METHOD §7's 17.27 M minus the BPMoE's 4.58 M (gate + experts) = 12.69 M, the parameters near 22.97 M minus
/// 4.08 M (BPMoE) and minus ~0.12 M (the style CNN reads 20 phase channels, not 264) = 18.77 M. Our state is
/// 234 wide (RSMT's 222 plus the hip's 12) and the offset encoder reads all of it (RSMT: 180), which adds
/// ~0.03 M; both within 2%.
#[test]
fn paper_config_matches_method_section_7() {
    let pose = rsmt_pose();
    let cfg = SamplerConfig::paper(pose.state_dim(), &[5, 5], 32, 1.0 / 30.0);
    let mut p = Params::new();
    Sampler::new(&mut p, cfg.clone(), &mut Rng::new(1));
    let n = param_count(&p, "sampler.") as f64;
    let (per, once) = macs(&cfg, 119);
    println!("paper: {n} parameters, {per} MACs per frame, {once} MACs once");
    // RSMT's AdaIN MLPs hold an unused 512 x 512 `affine3` (0.26 M each, 2 of them) that we do not build.
    let want_params = 18.77e6 - 2.0 * 262_656.0;
    assert!((n - want_params).abs() / want_params < 0.02, "paper parameters {n} vs {want_params}");
    assert!((per as f64 - 12.69e6).abs() / 12.69e6 < 0.02, "paper MACs per frame {per}");
    let small = SamplerConfig::small(pose.state_dim(), &[5, 5], 32, 1.0 / 30.0);
    let mut ps = Params::new();
    Sampler::new(&mut ps, small.clone(), &mut Rng::new(1));
    let (per_s, once_s) = macs(&small, 119);
    println!("small: {} parameters, {per_s} MACs per frame, {once_s} MACs once", param_count(&ps, "sampler."));
}

#[test]
#[ignore]
fn time_one_training_step_batch32_len40() {
    let pose = rsmt_pose();
    let pch = PHASE_CHANNELS;
    for size in ["small", "paper"] {
        for threads in [1usize, 2] {
            let par = if threads == 1 { Par::Seq } else { Par::Rayon(threads) };
            let mut rng = Rng::new(3);
            let RandomModels { moe, moe_params: pd, config: cfg, mut sampler, params: p } =
                random_models(size, &pose, &mut rng);
            sampler.set_par(par);
            let (b, len) = (32, 40);
            let t = cfg.context + len;
            let s = pose.state_dim();
            let states: Vec<f32> = (0..t * b * s).map(|_| 0.3 * rng.normal()).collect();
            let phases: Vec<f32> = (0..t * b * 2 * pch).map(|_| rng.normal()).collect();
            let amps: Vec<f32> = (0..t * b * pch).map(|_| rng.normal()).collect();
            let style: Vec<f32> = (0..b * cfg.style_channels * STYLE_FRAMES).map(|_| rng.normal()).collect();
            let noise = sampler.draw_noise(b, &mut rng);
            let tr = transition(b, len, &states, &phases, &style, &noise);
            let dec = MoeStep::new(&moe.decoder, &pose);
            let mut seq = SeqCache::default();
            let mut g = p.new_grads();
            let mut gd = pd.new_grads();
            let mut dout = Vec::new();
            let mut times = Vec::new();
            for _ in 0..3 {
                let t0 = Instant::now();
                sampler.rollout_forward(&p, &dec, &pd, &tr, &mut seq);
                let gt = PhaseTargets { amps: &amps, freqs: &amps };
                rollout_loss(&cfg, &dec.layout, &LossWeights::default(), &tr, &gt, &seq, &mut dout);
                g.zero();
                sampler.rollout_backward(&p, &mut g, &dec, &pd, &mut gd, &mut seq, &dout);
                times.push(t0.elapsed().as_secs_f64());
            }
            println!("{size} sampler step, batch 32 x 40 frames (+8 warm-up), GEMM threads {threads}: {:.3} s (min of 3; {times:?})", times.iter().cloned().fold(f64::MAX, f64::min));
        }
    }
}
