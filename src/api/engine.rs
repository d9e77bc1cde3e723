//! The internal seam between the world-space API and the state-space sampler: [`Engine::start`] takes
//! time-major state-space inputs, [`Engine::step`] writes the next `(B, S)` states. It runs the inference
//! runtime (`src/runtime/`: no allocation per frame, fused epilogues, packed weights for batches) that the
//! [`Model`] built at load, so every transition, batch, evaluation run and C ABI call runs what
//! `phasewise bench infer` measures. `models::sampler::SamplerState` (through [`MoeDecoderStep`]) is the
//! training path and the oracle the runtime is tested against (`tests/runtime_equivalence.rs`, and this
//! module's tests at the API's seam).
//!
//! Runtime options ([`runtime_options`]): one thread per transition (`Par::Seq`), because the callers that
//! run many transitions parallelise over them already (the evaluation over windows, a C ABI user over its
//! own threads), and a 2-thread frame on a 2-core machine would fight them; f32 weights, because the bf16
//! form differs from the trained model by more than float rounding.

use crate::kernels::Par;
use crate::models::moe::{MoeDecoder, MoeStepCache, PoseLayout};
use crate::models::sampler::decoder::{StateLayout, StepDecoder};
use crate::models::sampler::moe_step::state_layout;
use crate::models::sampler::PartEdits;
use crate::params::{Grads, Params};
use crate::runtime::{ExpertBlend, InferState, Precision, RuntimeOptions};

use super::bundle::Model;

/// The options of the runtime every [`Model`] builds (module docs).
pub(crate) fn runtime_options() -> RuntimeOptions {
    RuntimeOptions { par: Par::Seq, precision: Precision::F32, blend: ExpertBlend::Outputs }
}

/// The frozen BPMoE decoder as a [`StepDecoder`] that owns its layout (`moe_step::MoeStep` borrows them),
/// so a [`Model`] can hold it: the networks' description, and the oracle [`Engine`] is tested against.
#[derive(Clone, Debug)]
pub(crate) struct MoeDecoderStep {
    pub moe: MoeDecoder,
    pub pose: PoseLayout,
    layout: StateLayout,
    /// `(J, 3)` bone offsets (cm) of the decoder's FK; its FK positions feed only its training loss, never the
    /// next state, so the dataset's default offsets serve every character.
    offsets: Vec<f32>,
}

impl MoeDecoderStep {
    pub fn new(moe: MoeDecoder, pose: PoseLayout) -> Self {
        let layout = state_layout(&pose);
        let offsets = pose.offsets_cm.clone();
        MoeDecoderStep { moe, pose, layout, offsets }
    }
}

impl StepDecoder for MoeDecoderStep {
    type Cache = MoeStepCache;
    fn layout(&self) -> &StateLayout {
        &self.layout
    }
    fn phase_dim(&self) -> usize {
        self.moe.phase_dim
    }
    fn z_dim(&self) -> usize {
        self.moe.z_dim
    }
    fn forward_step(
        &self, p: &Params, state_t: &[f32], hip_next: &[f32], z: &[f32], phase_next: &[f32], batch: usize,
        cache: &mut MoeStepCache, state_next: &mut [f32],
    ) {
        self.moe.forward_step(p, &self.pose, state_t, hip_next, z, phase_next, &self.offsets, batch, cache, state_next);
    }
    fn backward_step(
        &self, p: &Params, g: &mut Grads, cache: &mut MoeStepCache, d_state_next: &[f32], d_state_t: &mut [f32],
        d_hip_next: &mut [f32], d_z: &mut [f32], d_phase_next: &mut [f32], frozen: bool,
    ) {
        self.moe.backward_step(
            p,
            g,
            &self.pose,
            cache,
            d_state_next,
            &[],
            d_state_t,
            d_hip_next,
            d_z,
            d_phase_next,
            frozen,
        );
    }
}

/// State-space inputs of a batch of B transitions (time-major like the trainers' buffers).
pub(crate) struct EngineInputs<'a> {
    pub batch: usize,
    /// L: frames to generate; the last should land on the target.
    pub len: usize,
    /// `(ctx, B, S)` context states and `(ctx, B, 2P)` their phases.
    pub context: &'a [f32],
    pub context_phases: &'a [f32],
    /// `(B, S)` the target state.
    pub target: &'a [f32],
    /// `(B, C_style, T_style)` the style encoder's input.
    pub style: &'a [f32],
    pub style_frames: usize,
    /// `(B, 2E)` the latent noise (zeros: the mean behaviour).
    pub noise: &'a [f32],
}

/// A batch of transitions in progress. `Clone` continues exactly as the original would (the API's unedited
/// chain of isolated edits forks this way).
#[derive(Clone)]
pub(crate) struct Engine<'m> {
    state: InferState<'m>,
}

impl<'m> Engine<'m> {
    /// Runs the style encoder, the target encoder and the LSTM warm-up over the context.
    pub fn start(model: &'m Model, x: &EngineInputs) -> Self {
        let mut state = InferState::new(&model.runtime);
        state.restart(x.context, x.context_phases, x.target, x.len, x.style, x.style_frames, x.noise, x.batch);
        Engine { state }
    }

    /// The next `(B, S)` states into `out`, with this step's edits.
    pub fn step(&mut self, edits: &PartEdits, out: &mut [f32]) {
        self.state.step(edits, out);
    }

    /// `(B, S)` the state the next step starts from (the last step's output): steering moves its root.
    pub fn state_mut(&mut self) -> &mut [f32] {
        self.state.state_mut()
    }

    /// `(B, 2P)` the phase the last step produced (the context's last phase before the first step).
    pub fn phase(&self) -> &[f32] {
        self.state.phase()
    }
}

#[cfg(test)]
mod tests {
    //! The engine at the API's seam against the oracle: `SamplerState` through [`MoeDecoderStep`] on the same
    //! model, with edits and a steered root (what `WorldBatch` does), and a fork that continues as the original.

    use super::*;
    use crate::api::testing;
    use crate::models::sampler::SamplerState;
    use crate::rng::Rng;

    /// Relative to the largest entry; the bound of `tests/runtime_equivalence.rs` (measured ~1e-6 there).
    const TOL: f32 = 1e-5;
    const STEPS: usize = 6;

    fn rel_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max) / scale
    }

    fn model() -> Model {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips/dataset-2_walk_normal_013.bvh");
        let walk = crate::motion::bvh::load(&path).expect("the walk clip loads");
        Model::from_bundle(testing::tiny_bundle("bandai", &walk, 2, 7).expect("tiny bundle")).expect("tiny model")
    }

    /// Per character, part 0's amplitude and part 1's frequency edited from step 2 on.
    fn edits(step: usize, batch: usize, parts: usize) -> PartEdits {
        let mut e = PartEdits {
            amp_scale: vec![1.0; batch * parts],
            freq_scale: vec![1.0; batch * parts],
            ..PartEdits::none()
        };
        if step >= 2 {
            for b in 0..batch {
                e.amp_scale[b * parts] = 1.5 + 0.1 * b as f32;
                e.freq_scale[b * parts + parts - 1] = 0.8;
            }
        }
        e
    }

    #[test]
    fn the_engine_runs_what_sampler_state_runs_and_its_fork_continues_exactly() {
        let m = model();
        let cfg = &m.sampler.config;
        let (s, ctx, p2, parts) = (cfg.state_dim, cfg.context, 2 * cfg.phase_channels(), m.part_names().len());
        let hip = m.pose_layout().hip_pos().start;
        for batch in [1, 3] {
            let mut rng = Rng::new(11 + batch as u64);
            let mut normal = |n: usize, scale: f32| (0..n).map(|_| scale * rng.normal()).collect::<Vec<f32>>();
            let (context, phases, target) =
                (normal(ctx * batch * s, 0.3), normal(ctx * batch * p2, 0.5), normal(batch * s, 0.3));
            let style_frames = m.style_frames() - 1;
            let style = normal(batch * cfg.style_channels * style_frames, 1.0);
            let noise = m.sampler.draw_noise(batch, &mut Rng::new(5));
            let x = EngineInputs {
                batch,
                len: STEPS + 4,
                context: &context,
                context_phases: &phases,
                target: &target,
                style: &style,
                style_frames,
                noise: &noise,
            };
            let mut engine = Engine::start(&m, &x);
            let mut oracle = SamplerState::start(
                &m.sampler,
                &m.runtime.params,
                &m.decoder,
                &m.runtime.moe_params,
                x.context,
                x.context_phases,
                x.target,
                x.len,
                x.style,
                x.style_frames,
                x.noise,
                batch,
            );
            let (mut got, mut want) = (vec![0.0; batch * s], vec![0.0; batch * s]);
            let mut worst = 0.0f32;
            for j in 0..STEPS {
                let e = edits(j, batch, parts);
                engine.step(&e, &mut got);
                oracle.step(&e, &mut want);
                worst = worst.max(rel_diff(&got, &want));
                assert!(rel_diff(engine.phase(), &oracle.phase) <= 1e-3, "B={batch} step {j}: phase");
                // Steering: the root of the next step's input state moves (by 7 cm on the ground).
                for b in 0..batch {
                    engine.state_mut()[b * s + hip] += 7.0;
                    oracle.state[b * s + hip] += 7.0;
                }
            }
            println!("B={batch}: worst pose difference from SamplerState {worst:.2e}");
            assert!(worst <= TOL, "B={batch}: the engine differs from SamplerState by {worst:.2e} > {TOL}");
            // A fork continues bit for bit as the original (the unedited chain of isolated edits).
            let mut fork = engine.clone();
            let mut forked = vec![0.0; batch * s];
            for j in STEPS..STEPS + 4 {
                let e = edits(j, batch, parts);
                engine.step(&e, &mut got);
                fork.step(&e, &mut forked);
                assert_eq!(got, forked, "B={batch} step {j}: the fork departs from its original");
            }
        }
    }
}
