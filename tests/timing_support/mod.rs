//! The randomly initialised models the ignored timing measurements (`tests/eval_timing.rs`,
//! `tests/sampler_size_timing.rs`) run: a BPMoE and a sampler of one named size at the real shapes, 10 phase
//! channels in 2 parts of 5, z 32, 30 fps, and 119-frame style inputs.
#![allow(dead_code)]

use phasewise::models::moe::{Moe, MoeConfig, PoseLayout};
use phasewise::models::sampler::{Sampler, SamplerConfig, Transition};
use phasewise::params::Params;
use phasewise::rng::Rng;

/// Phase channels in all (2 parts x 5).
pub const PHASE_CHANNELS: usize = 10;

/// Frames of the style input.
pub const STYLE_FRAMES: usize = 119;

/// A BPMoE and a sampler, each with its parameters.
pub struct RandomModels {
    pub moe: Moe,
    pub moe_params: Params,
    pub config: SamplerConfig,
    pub sampler: Sampler,
    pub params: Params,
}

/// The `size` ("small" or "paper") BPMoE and sampler on `pose`, drawn from `rng` in that order.
pub fn random_models(size: &str, pose: &PoseLayout, rng: &mut Rng) -> RandomModels {
    let pch = PHASE_CHANNELS;
    let mcfg = if size == "small" { MoeConfig::small(2 * pch) } else { MoeConfig::paper(2 * pch) };
    let mut moe_params = Params::new();
    let moe = Moe::new(&mut moe_params, pose, &mcfg, rng);
    let config = if size == "small" {
        SamplerConfig::small(pose.state_dim(), &[5, 5], 32, 1.0 / 30.0)
    } else {
        SamplerConfig::paper(pose.state_dim(), &[5, 5], 32, 1.0 / 30.0)
    };
    let mut params = Params::new();
    let sampler = Sampler::new(&mut params, config.clone(), rng);
    RandomModels { moe, moe_params, config, sampler, params }
}

/// The transition of `batch` sequences generating `len` frames from these time-major inputs.
pub fn transition<'a>(
    batch: usize, len: usize, states: &'a [f32], phases: &'a [f32], style: &'a [f32], noise: &'a [f32],
) -> Transition<'a> {
    Transition { batch, len, states, phases, style, style_frames: STYLE_FRAMES, noise }
}
