//! A randomly initialised sampler + BPMoE on RSMT's 23-joint skeleton, with random context, target, style
//! clip and noise: the world the runtime tests (equivalence, allocation) run in.
#![allow(dead_code)]

use phasewise::models::moe::{Moe, MoeConfig, PoseLayout};
use phasewise::models::sampler::{PhaseDecoderKind, Sampler, SamplerConfig};
use phasewise::params::Params;
use phasewise::rng::Rng;

pub fn rsmt_pose() -> PoseLayout {
    let p: [i32; 23] = [-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 12, 13, 12, 15, 16, 17, 12, 19, 20, 21];
    let parents: Vec<Option<usize>> = p.iter().map(|&q| (q >= 0).then_some(q as usize)).collect();
    let offsets: Vec<f32> = (0..69).map(|i| 3.0 + (i % 7) as f32).collect();
    PoseLayout::new(&parents, 0, &[3, 4, 7, 8], &offsets).expect("RSMT layout")
}

pub struct World {
    pub pose: PoseLayout,
    pub moe: Moe,
    pub pd: Params,
    pub sampler: Sampler,
    pub p: Params,
    pub batch: usize,
    pub len: usize,
    pub style_frames: usize,
    /// `(ctx, B, S)`, `(ctx, B, 2P)`, `(B, S)`, `(B, C, T)`, `(B, 2E)`.
    pub context: Vec<f32>,
    pub context_phases: Vec<f32>,
    pub target: Vec<f32>,
    pub style: Vec<f32>,
    pub noise: Vec<f32>,
}

impl World {
    /// `size` is `small` or `paper` (the real shapes); P = 10 channels in 2 parts of 5, z 32.
    pub fn new(size: &str, kind: PhaseDecoderKind, batch: usize, len: usize, seed: u64) -> World {
        Self::build(size, kind, batch, len, seed, false)
    }

    /// [`World::new`] with the offset encoder's pace input on the hip's ground-plane position.
    pub fn with_pace(size: &str, kind: PhaseDecoderKind, batch: usize, len: usize, seed: u64) -> World {
        Self::build(size, kind, batch, len, seed, true)
    }

    fn build(size: &str, kind: PhaseDecoderKind, batch: usize, len: usize, seed: u64, pace: bool) -> World {
        let pose = rsmt_pose();
        let mut rng = Rng::new(seed);
        let pch = 10;
        let mcfg = if size == "paper" { MoeConfig::paper(2 * pch) } else { MoeConfig::small(2 * pch) };
        let mut pd = Params::new();
        let moe = Moe::new(&mut pd, &pose, &mcfg, &mut rng);
        // Non-trivial normalisation buffers, as a trained model has.
        let s = pose.state_dim();
        let mean: Vec<f32> = (0..s).map(|_| 0.1 * rng.normal()).collect();
        let std: Vec<f32> = (0..s).map(|_| 0.5 + rng.uniform()).collect();
        let ostd: Vec<f32> = (0..pose.out_dim()).map(|_| 0.2 + 0.5 * rng.uniform()).collect();
        pd.value_mut(moe.decoder.norm.mean).copy_from_slice(&mean);
        pd.value_mut(moe.decoder.norm.std).copy_from_slice(&std);
        pd.value_mut(moe.decoder.norm.out_std).copy_from_slice(&ostd);
        let mut cfg = if size == "paper" {
            SamplerConfig::paper(s, &[5, 5], mcfg.z_dim, 1.0 / 30.0)
        } else {
            SamplerConfig::small(s, &[5, 5], mcfg.z_dim, 1.0 / 30.0)
        };
        cfg.decoder = kind;
        if pace {
            let hip = pose.hip_pos();
            cfg.pace_from = vec![hip.start, hip.start + 2];
        }
        let mut p = Params::new();
        let sampler = Sampler::new(&mut p, cfg.clone(), &mut rng);
        let ctx = cfg.context;
        let style_frames = 40;
        let context = (0..ctx * batch * s).map(|_| 0.3 * rng.normal()).collect();
        let context_phases = (0..ctx * batch * 2 * pch).map(|_| 0.5 * rng.normal()).collect();
        let target = (0..batch * s).map(|_| 0.3 * rng.normal()).collect();
        let style = (0..batch * cfg.style_channels * style_frames).map(|_| rng.normal()).collect();
        let noise = sampler.draw_noise(batch, &mut rng);
        World { pose, moe, pd, sampler, p, batch, len, style_frames, context, context_phases, target, style, noise }
    }
}
