//! The internal seam between the world-space API and the state-space sampler: [`Engine::start`] takes
//! time-major state-space inputs, [`Engine::step`] writes the next `(B, S)` states. It runs
//! `models::sampler::SamplerState` through the frozen BPMoE decoder today; the no-allocation runtime
//! (`src/runtime/`) has the same start/step shape and replaces the body of these two functions, nothing else.

use crate::models::moe::{MoeDecoder, MoeStepCache, PoseLayout};
use crate::models::sampler::decoder::{StateLayout, StepDecoder};
use crate::models::sampler::moe_step::state_layout;
use crate::models::sampler::{PartEdits, SamplerState};
use crate::params::{Grads, Params};

use super::bundle::Model;

/// The frozen BPMoE decoder as a [`StepDecoder`] that owns its layout (`moe_step::MoeStep` borrows them),
/// so a [`Model`] can hold it and a transition can borrow the model.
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

#[derive(Clone)]
pub(crate) struct Engine<'m> {
    state: SamplerState<'m, MoeDecoderStep>,
}

impl<'m> Engine<'m> {
    /// Runs the style encoder, the target encoder and the LSTM warm-up over the context.
    pub fn start(model: &'m Model, x: &EngineInputs) -> Self {
        let state = SamplerState::start(
            &model.sampler,
            &model.sampler_params,
            &model.decoder,
            &model.moe_params,
            x.context,
            x.context_phases,
            x.target,
            x.len,
            x.style,
            x.style_frames,
            x.noise,
            x.batch,
        );
        Engine { state }
    }

    /// The next `(B, S)` states into `out`, with this step's edits.
    pub fn step(&mut self, edits: &PartEdits, out: &mut [f32]) {
        self.state.step(edits, out);
    }

    /// `(B, S)` the state the next step starts from (the last step's output): steering moves its root.
    pub fn state_mut(&mut self) -> &mut [f32] {
        &mut self.state.state
    }

    /// `(B, 2P)` the phase the last step produced (the context's last phase before the first step).
    pub fn phase(&self) -> &[f32] {
        &self.state.phase
    }
}
