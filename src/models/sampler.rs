//! The Motion Sampler (paper §3.4-3.5, METHOD §4.3): style encoder, state/offset/target encoders, tta
//! embeddings with the noise ramp, style embedding (AdaIN + attention), LSTM, phase decoder, the phase update,
//! and the autoregressive rollout through the frozen next-pose decoder ([`decoder::StepDecoder`]).
//!
//! # One step (frame i -> i+1), batch-first `(B, ·)` buffers
//! ```text
//! tta = ctx + L - 1 - i   (frames left, including the target; capped at 45 in the embeddings)
//! s   = StateEnc(x_i)                    o = OffsetEnc(x_target - x_i)      g = TargetEnc(x_target) (once)
//! e   = StyleBlock_e(W_e s + b_e)        (AdaIN -> ELU -> ATN -> ELU)
//! h_state = e + PE_D(tta);   h_ctrl = [o + PE_E(tta), g + PE_E(tta)] + λ(tta) ε    (ε drawn once per sequence)
//! (h, c) = LSTM([h_state, h_ctrl], h, c)
//! out = PhaseDecoder([h, Θ_i, h_ctrl]) = [p̂ (2P), Â (P), F̂ (P), hip vel (3), hip 6D delta (6), z (Z)]
//! edits: p̂, Â *= amp scale of the channel's part; F̂ *= freq scale, p̂ advanced by 2π dt ΔF̂   (1 in training)
//! Θ_{i+1} = update(Θ_i, p̂, Â, F̂)        (phase_update.rs; then optional per-part override: style swap)
//! hip = [hip vel, x_i[hip_rot] + delta];  x_{i+1} = Decoder(x_i, hip, z, Θ_{i+1})
//! ```
//! The offset encoder reads the difference of the whole state vectors (the state holds the hip position in the
//! window frame, so this carries RSMT's `pos_target - pos_t` and `rot_target - rot_t` and also the velocity
//! difference; a documented simplification). With `pace_from` set it also reads those entries' offsets divided
//! by max(tta, 1) ([`offset_input`]): for the hip's ground-plane position, the velocity that arrives on time.
//!
//! # Rollout (METHOD §4.3 "Context")
//! Frames 0..ctx-1 are context (ctx = 10). Warm-up steps run frames 1..ctx-2 (GT state and phase, LSTM only,
//! no decoder); generation starts at frame ctx-1 with its GT state and phase and runs L steps; step j produces
//! frame ctx + j, the last one (j = L-1) should land on the target, frame ctx + L - 1.
//!
//! # Backward (BPTT)
//! Steps run in reverse. Each generation step receives `d x_{i+1}` (its loss plus the next step's use of
//! the state) and `d Θ_{i+1}` (loss plus next step), and sends back `d x_i`, `d Θ_i`, `dh, dc` through the
//! decoder (frozen: input gradients only), the phase update, the head, the decoder MLP, the LSTM, the style
//! block and the encoders. Sequence-level accumulators (target latent, AdaIN γβ, attention keys/values) are
//! sent once at the end, through the style encoder to its weights.

pub mod blocks;
pub mod decoder;
pub mod moe_step;
pub mod phase_update;

use blocks::{Encoder, EncoderCache, StyleBlock, StyleFrameCache, StyleSeqCache};
use decoder::{StepDecoder, HIP_DIM};
use phase_update::{advance_predicted_phase, phase_update_backward, phase_update_forward};

use crate::kernels::vec as kv;
use crate::models::style::{StyleCache, StyleEncoder, StyleInput};
use crate::nn::activation::{Act, ActCache};
use crate::nn::embedding::{NoiseRamp, TtaEmbedding};
use crate::nn::linear::{Linear, LinearCache};
use crate::nn::lstm::{LstmCell, LstmStepCache};
use crate::nn::{reuse, Mode};
use crate::params::{Grads, Params};
use crate::rng::Rng;
use phasewise_kernels::Par;

/// Which phase decoder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PhaseDecoderKind {
    /// RSMT's code: Linear -> d1, ELU -> Linear d1 -> D -> AdaIN -> ELU -> ATN -> ELU -> Linear D -> D, ELU -> head.
    Rsmt,
    /// The paper's text: Linear -> d1, ELU -> Linear d1 -> d2, ELU -> head (no style block in the decoder).
    Paper,
}

/// Sizes and switches. `paper()` and `small()` are the two configurations; `tiny()` is for gradient checks.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SamplerConfig {
    pub state_dim: usize,
    /// Phase channels m of each body part (Σm = P; the phase vector has 2P entries, part-major).
    pub part_channels: Vec<usize>,
    pub z_dim: usize,
    pub style_input: StyleInput,
    /// Channels the style CNN reads: 2P for phases, the motion-feature count for the ablation.
    pub style_channels: usize,
    /// Encoder hidden (512) and output (256) widths.
    pub enc_hidden: usize,
    pub enc_out: usize,
    /// Style width D: style tokens, state embedding, attention (512).
    pub style_width: usize,
    pub lstm_hidden: usize,
    pub decoder: PhaseDecoderKind,
    /// Decoder first width (RSMT 1024; paper text 512) and, for `Paper`, second width (256).
    pub dec_hidden: usize,
    pub dec_hidden2: usize,
    pub tta_cap: f32,
    pub noise_std: f32,
    pub noise_ramp_start: f32,
    pub noise_ramp_end: f32,
    /// Frame time in seconds (the phase update's dt; frequencies are in cycles per second).
    pub dt: f32,
    /// Context frames (10).
    pub context: usize,
    /// State entries whose offset to the keyframe the offset encoder also reads divided by the frames left
    /// ([`offset_input`]): for the hip's ground-plane position, the mean velocity that arrives on time. Empty
    /// (the paper's sampler): the encoder reads the offset alone, and must divide by the time embedded in
    /// PE(tta) itself.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pace_from: Vec<usize>,
}

impl SamplerConfig {
    fn base(state_dim: usize, part_channels: &[usize], z_dim: usize, dt: f32) -> Self {
        let p: usize = part_channels.iter().sum();
        SamplerConfig {
            state_dim,
            part_channels: part_channels.to_vec(),
            z_dim,
            style_input: StyleInput::Phase,
            style_channels: 2 * p,
            enc_hidden: 512,
            enc_out: 256,
            style_width: 512,
            lstm_hidden: 1024,
            decoder: PhaseDecoderKind::Rsmt,
            dec_hidden: 1024,
            dec_hidden2: 256,
            tta_cap: 45.0,
            noise_std: 0.5,
            noise_ramp_start: 5.0,
            noise_ramp_end: 30.0,
            dt,
            context: 10,
            pace_from: Vec::new(),
        }
    }

    /// RSMT's sizes (METHOD §4.3): encoders 512/256, D 512, LSTM 1024, decoder 1024.
    pub fn paper(state_dim: usize, part_channels: &[usize], z_dim: usize, dt: f32) -> Self {
        Self::base(state_dim, part_channels, z_dim, dt)
    }

    /// For this 2-core machine: encoders 256/128, D 256, LSTM 256, decoder 256.
    pub fn small(state_dim: usize, part_channels: &[usize], z_dim: usize, dt: f32) -> Self {
        SamplerConfig {
            enc_hidden: 256,
            enc_out: 128,
            style_width: 256,
            lstm_hidden: 256,
            dec_hidden: 256,
            dec_hidden2: 128,
            ..Self::base(state_dim, part_channels, z_dim, dt)
        }
    }

    /// Gradient-check size.
    pub fn tiny(state_dim: usize, part_channels: &[usize], z_dim: usize, dt: f32) -> Self {
        SamplerConfig {
            enc_hidden: 6,
            enc_out: 4,
            style_width: 4,
            lstm_hidden: 5,
            dec_hidden: 6,
            dec_hidden2: 5,
            ..Self::base(state_dim, part_channels, z_dim, dt)
        }
    }

    /// Σm.
    pub fn phase_channels(&self) -> usize {
        self.part_channels.iter().sum()
    }

    /// The offset encoder's input width: the state's offset, then one pace value per `pace_from` entry.
    pub fn offset_dim(&self) -> usize {
        self.state_dim + self.pace_from.len()
    }

    /// Head width: 2P + P + P + 9 + Z.
    pub fn head_dim(&self) -> usize {
        4 * self.phase_channels() + HIP_DIM + self.z_dim
    }

    /// Warm-up steps before generation (frames 1..ctx-2).
    pub fn warmup(&self) -> usize {
        self.context.saturating_sub(2)
    }

    /// The part of each phase channel.
    pub fn channel_parts(&self) -> Vec<usize> {
        self.part_channels.iter().enumerate().flat_map(|(i, &m)| std::iter::repeat_n(i, m)).collect()
    }
}

/// The offset encoder's input of a batch, `(B, S + K)` rows from `(B, S)` states and targets: `t - x`, then
/// `(t - x)[i] / max(tta, 1)` for each of the K entries `i` of `pace_from`. tta counts the frames left
/// including the keyframe, so at the last step the pace is the last frame's own displacement.
pub fn offset_input(pace_from: &[usize], state_dim: usize, state: &[f32], target: &[f32], tta: f32, out: &mut [f32]) {
    let od = state_dim + pace_from.len();
    assert!(
        state.len() == target.len() && state.len() % state_dim.max(1) == 0 && out.len() * state_dim == state.len() * od,
        "offset_input: state {} / target {} / out {} are not (B, {state_dim}) / (B, {state_dim}) / (B, {od})",
        state.len(),
        target.len(),
        out.len()
    );
    let inv = 1.0 / tta.max(1.0);
    for ((o, x), t) in out.chunks_exact_mut(od).zip(state.chunks_exact(state_dim)).zip(target.chunks_exact(state_dim)) {
        for ((o, x), t) in o[..state_dim].iter_mut().zip(x).zip(t) {
            *o = t - x;
        }
        for (j, &i) in pace_from.iter().enumerate() {
            o[state_dim + j] = (t[i] - x[i]) * inv;
        }
    }
}

/// The state's gradient from the offset input's: `dx -= d(t - x)`, and for each pace entry `dx[i] -=
/// dpace / max(tta, 1)` ([`offset_input`]; the target is data). `d_off` is `(B, S + K)`, `d_state` `(B, S)`.
pub fn offset_input_backward(pace_from: &[usize], state_dim: usize, tta: f32, d_off: &[f32], d_state: &mut [f32]) {
    let od = state_dim + pace_from.len();
    let inv = 1.0 / tta.max(1.0);
    for (dx, dof) in d_state.chunks_exact_mut(state_dim).zip(d_off.chunks_exact(od)) {
        for (dx, dof) in dx.iter_mut().zip(&dof[..state_dim]) {
            *dx -= dof;
        }
        for (j, &i) in pace_from.iter().enumerate() {
            dx[i] -= dof[state_dim + j] * inv;
        }
    }
}

/// Head offsets.
struct Head {
    p: usize,
}
impl Head {
    fn phat(&self) -> std::ops::Range<usize> {
        0..2 * self.p
    }
    fn amp(&self) -> std::ops::Range<usize> {
        2 * self.p..3 * self.p
    }
    fn freq(&self) -> std::ops::Range<usize> {
        3 * self.p..4 * self.p
    }
    fn hip(&self) -> std::ops::Range<usize> {
        4 * self.p..4 * self.p + HIP_DIM
    }
    fn z(&self, z: usize) -> std::ops::Range<usize> {
        4 * self.p + HIP_DIM..4 * self.p + HIP_DIM + z
    }
}

/// The phase decoder MLP.
#[derive(Clone, Debug)]
pub struct PhaseDecoder {
    pub kind: PhaseDecoderKind,
    pub l1: Linear,
    pub l2: Linear,
    /// RSMT only.
    pub style: Option<StyleBlock>,
    pub l3: Option<Linear>,
    pub head: Linear,
}

#[derive(Clone, Debug, Default)]
struct PhaseDecoderCache {
    c1: LinearCache,
    a1: ActCache,
    c2: LinearCache,
    a2: ActCache,
    style: StyleFrameCache,
    c3: LinearCache,
    a3: ActCache,
    ch: LinearCache,
    bufs: [Vec<f32>; 6],
    d: [Vec<f32>; 3],
}

/// Every module of the sampler (parameter ids only; the weights live in the arena).
#[derive(Clone, Debug)]
pub struct Sampler {
    pub config: SamplerConfig,
    pub style_encoder: StyleEncoder,
    pub state_enc: Encoder,
    pub offset_enc: Encoder,
    pub target_enc: Encoder,
    pub embed_lin: Linear,
    pub embed_style: StyleBlock,
    pub lstm: LstmCell,
    pub decoder: PhaseDecoder,
    pe_style: TtaEmbedding,
    pe_enc: TtaEmbedding,
    ramp: NoiseRamp,
    /// Whether [`Sampler::rollout_backward`] defers the weight gradients of its per-step layers to one GEMM
    /// each per rollout (`Grads::defer_outer_products`; default true). Off, each step adds its own: the
    /// same gradients up to summation order, kept so `bench train` can time both in one binary.
    pub defer_weight_grads: bool,
}

/// Per-step inputs and caches.
#[derive(Clone, Debug, Default)]
pub struct StepCache<C> {
    generate: bool,
    tta: f32,
    lambda: f32,
    /// `(B, S)` input state, `(B, 2P)` input phase.
    pub state: Vec<f32>,
    pub phase: Vec<f32>,
    offset: Vec<f32>,
    senc: EncoderCache,
    oenc: EncoderCache,
    s_lat: Vec<f32>,
    o_lat: Vec<f32>,
    embed_lin: LinearCache,
    embed_pre: Vec<f32>,
    embed_style: StyleFrameCache,
    /// `(B, D + 2E)` the LSTM input `[h_state, h_ctrl]`.
    lstm_in: Vec<f32>,
    lstm: LstmStepCache,
    /// `(B, H)` outputs of the LSTM.
    pub h: Vec<f32>,
    pub c: Vec<f32>,
    dec_in: Vec<f32>,
    dec: PhaseDecoderCache,
    /// `(B, O)` head after edits (what the update and the decoder use, and what the losses compare).
    pub head: Vec<f32>,
    /// `(B, P)` per-channel amplitude and frequency scales applied.
    amp_scale: Vec<f32>,
    freq_scale: Vec<f32>,
    /// `(B, 2P)` phase after the update (and overrides); `override_mask` 1 where overridden.
    pub phase_next: Vec<f32>,
    override_mask: Vec<f32>,
    hip: Vec<f32>,
    moe: C,
    /// `(B, S)` the decoder's output.
    pub state_next: Vec<f32>,
}

/// Per-part edits for one step (paper §4.3-4.4). Scales are `(parts)` (all characters) or `(B, parts)`.
#[derive(Clone, Debug, Default)]
pub struct PartEdits {
    /// Multiplies Â and p̂ of the part's channels, so the part's phase amplitude scales by it.
    pub amp_scale: Vec<f32>,
    /// Multiplies F̂ of the part's channels before the rotation.
    pub freq_scale: Vec<f32>,
    /// Per part, an optional `(B, 2 m_part)` phase that replaces the updated phase of that part (style swap).
    pub phase_override: Vec<Option<Vec<f32>>>,
}

impl PartEdits {
    /// No edits.
    pub fn none() -> Self {
        PartEdits::default()
    }

    fn scale(v: &[f32], b: usize, part: usize, parts: usize) -> f32 {
        if v.is_empty() {
            1.0
        } else if v.len() == parts {
            v[part]
        } else {
            v[b * parts + part]
        }
    }
}

/// Once-per-sequence state and its accumulators, plus the rollout's per-step caches.
#[derive(Clone, Debug, Default)]
pub struct SeqCache<C> {
    pub batch: usize,
    pub len: usize,
    style: StyleCache,
    pub tokens: Vec<f32>,
    n_tokens: usize,
    mean_token: Vec<f32>,
    embed_seq: StyleSeqCache,
    dec_seq: StyleSeqCache,
    pub target: Vec<f32>,
    tenc: EncoderCache,
    t_lat: Vec<f32>,
    d_t_lat: Vec<f32>,
    noise: Vec<f32>,
    pe: Vec<f32>,
    pub steps: Vec<StepCache<C>>,
    /// The backward's per-step gradient buffers, reused across steps and rollouts.
    bw: BackScratch,
}

/// Gradient buffers of [`Sampler::rollout_backward`] (sized on first use, then reused: no allocation per step).
#[derive(Clone, Debug, Default)]
struct BackScratch {
    dh: Vec<f32>,
    dc: Vec<f32>,
    dh_prev: Vec<f32>,
    dc_prev: Vec<f32>,
    d_state_carry: Vec<f32>,
    d_phase_carry: Vec<f32>,
    d_state: Vec<f32>,
    d_phase: Vec<f32>,
    d_dec_in: Vec<f32>,
    d_state_next: Vec<f32>,
    d_phase_next: Vec<f32>,
    d_head: Vec<f32>,
    d_hip: Vec<f32>,
    d_z: Vec<f32>,
    d_in: Vec<f32>,
    d_emb: Vec<f32>,
    d_olat: Vec<f32>,
    d_pre: Vec<f32>,
    d_slat: Vec<f32>,
    d_off: Vec<f32>,
}

/// Phase channels the backward's per-row stack scratch holds (the configs use 10).
const MAX_CH: usize = 64;

fn zeroed(v: &mut Vec<f32>, n: usize) {
    reuse(v, n);
    v.fill(0.0);
}

/// Upstream gradients of one generation step: `d state_next (B, S)`, `d phase_next (B, 2P)`, `d head (B, O)`.
#[derive(Clone, Debug, Default)]
pub struct StepGrads {
    pub state_next: Vec<f32>,
    pub phase_next: Vec<f32>,
    pub head: Vec<f32>,
}

/// One transition's data, time-major: frame t of sample b is at `(t * B + b) * dim`.
#[derive(Clone, Copy, Debug)]
pub struct Transition<'a> {
    pub batch: usize,
    /// Generated frames L (>= 1); the sequence has ctx + L frames.
    pub len: usize,
    /// `(T, B, S)` GT states (context; the target is frame ctx + L - 1; the rest are loss targets).
    pub states: &'a [f32],
    /// `(T, B, 2P)` GT phases.
    pub phases: &'a [f32],
    /// `(B, C_style, T_style)` style clip input.
    pub style: &'a [f32],
    pub style_frames: usize,
    /// `(B, 2E)` the noise ε (zeros at test).
    pub noise: &'a [f32],
}

impl Sampler {
    /// Registers every slot under `"sampler."` (style encoder under `"sampler.style_encoder."`, which gets the
    /// weight-decay flag on its ≥2-D weights).
    pub fn new(p: &mut Params, config: SamplerConfig, rng: &mut Rng) -> Self {
        let c = &config;
        let (s, e1, e, d) = (c.state_dim, c.enc_hidden, c.enc_out, c.style_width);
        let pch = c.phase_channels();
        let style_encoder = StyleEncoder::new(p, "sampler.style_encoder", c.style_input, c.style_channels, d, rng);
        for (_, slot) in p
            .iter()
            .filter(|(_, sl)| sl.name.starts_with("sampler.style_encoder."))
            .map(|(i, sl)| (i, sl.clone()))
            .collect::<Vec<_>>()
        {
            if slot.shape.len() >= 2 {
                let id = p.id(&slot.name).expect("slot just registered");
                p.set_weight_decay(id, true);
            }
        }
        let state_enc = Encoder::new(p, "sampler.state_enc", s, e1, e, rng);
        let offset_enc = Encoder::new(p, "sampler.offset_enc", c.offset_dim(), e1, e, rng);
        let target_enc = Encoder::new(p, "sampler.target_enc", s, e1, e, rng);
        let embed_lin = Linear::new(p, "sampler.embed.lin", e, d, rng);
        let embed_style = StyleBlock::new(p, "sampler.embed.style", d, rng);
        let lstm = LstmCell::new(p, "sampler.lstm", d + 2 * e, c.lstm_hidden, rng);
        let dec_in = c.lstm_hidden + 2 * pch + 2 * e;
        let decoder = match c.decoder {
            PhaseDecoderKind::Rsmt => PhaseDecoder {
                kind: c.decoder,
                l1: Linear::new(p, "sampler.dec.l1", dec_in, c.dec_hidden, rng),
                l2: Linear::new(p, "sampler.dec.l2", c.dec_hidden, d, rng),
                style: Some(StyleBlock::new(p, "sampler.dec.style", d, rng)),
                l3: Some(Linear::new(p, "sampler.dec.l3", d, d, rng)),
                head: Linear::new(p, "sampler.dec.head", d, c.head_dim(), rng),
            },
            PhaseDecoderKind::Paper => PhaseDecoder {
                kind: c.decoder,
                l1: Linear::new(p, "sampler.dec.l1", dec_in, c.dec_hidden, rng),
                l2: Linear::new(p, "sampler.dec.l2", c.dec_hidden, c.dec_hidden2, rng),
                style: None,
                l3: None,
                head: Linear::new(p, "sampler.dec.head", c.dec_hidden2, c.head_dim(), rng),
            },
        };
        let pe_style = TtaEmbedding::new(d, c.tta_cap);
        let pe_enc = TtaEmbedding::new(e, c.tta_cap);
        let ramp = NoiseRamp { start: c.noise_ramp_start, end: c.noise_ramp_end };
        Sampler {
            config,
            style_encoder,
            state_enc,
            offset_enc,
            target_enc,
            embed_lin,
            embed_style,
            lstm,
            decoder,
            pe_style,
            pe_enc,
            ramp,
            defer_weight_grads: true,
        }
    }

    /// Run every GEMM under `par`.
    pub fn set_par(&mut self, par: Par) {
        self.style_encoder = self.style_encoder.clone().with_par(par);
        for e in [&mut self.state_enc, &mut self.offset_enc, &mut self.target_enc] {
            e.set_par(par);
        }
        self.embed_lin.par = par;
        self.embed_style.set_par(par);
        self.lstm.par = par;
        self.decoder.l1.par = par;
        self.decoder.l2.par = par;
        self.decoder.head.par = par;
        if let Some(l) = self.decoder.l3.as_mut() {
            l.par = par;
        }
        if let Some(s) = self.decoder.style.as_mut() {
            s.set_par(par);
        }
    }

    /// Packs every weight of the per-frame products (encoders, embedding, LSTM, decoder, style blocks) for
    /// both of its products until the weights next change (`Params::prepack_matrix`; the training loop calls
    /// this after every update through `Model::prepare_params`). The style CNN runs once per transition on
    /// B * T rows and keeps packing on the call.
    pub fn prepack(&self, p: &mut Params) {
        for e in [&self.state_enc, &self.offset_enc, &self.target_enc] {
            e.prepack(p);
        }
        self.embed_lin.prepack(p);
        self.embed_style.prepack(p);
        self.lstm.prepack(p);
        self.decoder.l1.prepack(p);
        self.decoder.l2.prepack(p);
        self.decoder.head.prepack(p);
        if let Some(l) = self.decoder.l3.as_ref() {
            l.prepack(p);
        }
        if let Some(s) = self.decoder.style.as_ref() {
            s.prepack(p);
        }
    }

    /// Noise width 2E.
    pub fn noise_dim(&self) -> usize {
        2 * self.config.enc_out
    }

    /// `(B, 2E)` ε ~ N(0, std²), drawn once per sequence in training.
    pub fn draw_noise(&self, batch: usize, rng: &mut Rng) -> Vec<f32> {
        (0..batch * self.noise_dim()).map(|_| self.config.noise_std * rng.normal()).collect()
    }

    /// Once per sequence: style tokens, AdaIN parameters, attention keys/values, target latent.
    #[allow(clippy::too_many_arguments)]
    pub fn begin<C: Default + Clone>(
        &self, p: &Params, style: &[f32], style_frames: usize, target: &[f32], noise: &[f32], batch: usize, len: usize,
        sc: &mut SeqCache<C>,
    ) {
        let c = &self.config;
        let (d, e) = (c.style_width, c.enc_out);
        let n = self.style_encoder.tokens(style_frames);
        (sc.batch, sc.len, sc.n_tokens) = (batch, len, n);
        reuse(&mut sc.tokens, batch * n * d);
        self.style_encoder.forward(p, style, batch, style_frames, &mut sc.tokens, &mut sc.style, Mode::Train);
        reuse(&mut sc.mean_token, batch * d);
        sc.mean_token.fill(0.0);
        for b in 0..batch {
            for t in 0..n {
                kv::axpy(
                    1.0 / n as f32,
                    &sc.tokens[(b * n + t) * d..(b * n + t + 1) * d],
                    &mut sc.mean_token[b * d..(b + 1) * d],
                );
            }
        }
        self.embed_style.prepare(p, &sc.tokens, &sc.mean_token, batch, n, &mut sc.embed_seq);
        if let Some(s) = &self.decoder.style {
            s.prepare(p, &sc.tokens, &sc.mean_token, batch, n, &mut sc.dec_seq);
        }
        assert_eq!(target.len(), batch * c.state_dim, "sampler begin: target is not (B, S)");
        assert_eq!(noise.len(), batch * 2 * e, "sampler begin: noise is not (B, 2E)");
        sc.target.clear();
        sc.target.extend_from_slice(target);
        sc.noise.clear();
        sc.noise.extend_from_slice(noise);
        reuse(&mut sc.t_lat, batch * e);
        reuse(&mut sc.d_t_lat, batch * e);
        sc.d_t_lat.fill(0.0);
        self.target_enc.forward(p, target, batch, &mut sc.t_lat, &mut sc.tenc);
        reuse(&mut sc.pe, d.max(e));
    }

    /// tta of a step whose input is frame `i`.
    pub fn tta(&self, len: usize, frame: usize) -> f32 {
        (self.config.context + len - 1) as f32 - frame as f32
    }

    /// One step (warm-up if `!generate`): reads `st.state`, `st.phase` and `(h0, c0)`; fills the rest.
    #[allow(clippy::too_many_arguments)]
    pub fn step_forward<D: StepDecoder>(
        &self, p: &Params, dec: &D, pd: &Params, sc: &mut SeqCache<D::Cache>, k: usize, tta: f32, generate: bool,
        h0: &[f32], c0: &[f32], edits: &PartEdits,
    ) {
        let cfg = &self.config;
        let (b, s, e, d, hd) = (sc.batch, cfg.state_dim, cfg.enc_out, cfg.style_width, cfg.lstm_hidden);
        let pch = cfg.phase_channels();
        let head = Head { p: pch };
        let lambda = self.ramp.weight(tta);
        let seq_parts = std::mem::take(&mut sc.steps);
        let mut steps = seq_parts;
        if steps.len() <= k {
            steps.resize_with(k + 1, StepCache::default);
        }
        let st = &mut steps[k];
        (st.generate, st.tta, st.lambda) = (generate, tta, lambda);
        reuse(&mut st.offset, b * cfg.offset_dim());
        offset_input(&cfg.pace_from, s, &st.state, &sc.target, tta, &mut st.offset);
        reuse(&mut st.s_lat, b * e);
        reuse(&mut st.o_lat, b * e);
        self.state_enc.forward(p, &st.state, b, &mut st.s_lat, &mut st.senc);
        self.offset_enc.forward(p, &st.offset, b, &mut st.o_lat, &mut st.oenc);
        reuse(&mut st.embed_pre, b * d);
        self.embed_lin.forward(p, &st.s_lat, b, &mut st.embed_pre, &mut st.embed_lin, Mode::Train);
        let li = d + 2 * e;
        reuse(&mut st.lstm_in, b * li);
        let mut emb = vec![0.0f32; b * d];
        self.embed_style.frame_forward(p, &sc.embed_seq, &st.embed_pre, b, &mut emb, &mut st.embed_style);
        let mut pe_d = vec![0.0f32; d];
        let mut pe_e = vec![0.0f32; e];
        self.pe_style.embed(tta, &mut pe_d);
        self.pe_enc.embed(tta, &mut pe_e);
        for r in 0..b {
            let row = &mut st.lstm_in[r * li..(r + 1) * li];
            for j in 0..d {
                row[j] = emb[r * d + j] + pe_d[j];
            }
            for j in 0..e {
                row[d + j] = st.o_lat[r * e + j] + pe_e[j] + lambda * sc.noise[r * 2 * e + j];
                row[d + e + j] = sc.t_lat[r * e + j] + pe_e[j] + lambda * sc.noise[r * 2 * e + e + j];
            }
        }
        reuse(&mut st.h, b * hd);
        reuse(&mut st.c, b * hd);
        self.lstm.step_forward(p, &st.lstm_in, b, h0, c0, &mut st.h, &mut st.c, &mut st.lstm);
        if generate {
            let di = hd + 2 * pch + 2 * e;
            reuse(&mut st.dec_in, b * di);
            for r in 0..b {
                let row = &mut st.dec_in[r * di..(r + 1) * di];
                row[..hd].copy_from_slice(&st.h[r * hd..(r + 1) * hd]);
                row[hd..hd + 2 * pch].copy_from_slice(&st.phase[r * 2 * pch..(r + 1) * 2 * pch]);
                row[hd + 2 * pch..].copy_from_slice(&st.lstm_in[r * li + d..(r + 1) * li]);
            }
            let od = cfg.head_dim();
            reuse(&mut st.head, b * od);
            self.decoder_forward(p, sc, &st.dec_in, b, &mut st.head, &mut st.dec);
            // Edits.
            let parts = cfg.part_channels.len();
            let ch_part = cfg.channel_parts();
            reuse(&mut st.amp_scale, b * pch);
            reuse(&mut st.freq_scale, b * pch);
            for r in 0..b {
                for j in 0..pch {
                    let (a, f) = (
                        PartEdits::scale(&edits.amp_scale, r, ch_part[j], parts),
                        PartEdits::scale(&edits.freq_scale, r, ch_part[j], parts),
                    );
                    st.amp_scale[r * pch + j] = a;
                    st.freq_scale[r * pch + j] = f;
                    let row = &mut st.head[r * od..(r + 1) * od];
                    row[head.phat().start + 2 * j] *= a;
                    row[head.phat().start + 2 * j + 1] *= a;
                    row[head.amp().start + j] *= a;
                    let raw = row[head.freq().start + j];
                    row[head.freq().start + j] *= f;
                    let edited = row[head.freq().start + j];
                    let at = head.phat().start + 2 * j;
                    advance_predicted_phase(&mut row[at..at + 2], raw, edited, cfg.dt);
                }
            }
            reuse(&mut st.phase_next, b * 2 * pch);
            reuse(&mut st.override_mask, b * 2 * pch);
            st.override_mask.fill(0.0);
            for r in 0..b {
                let row = &st.head[r * od..(r + 1) * od];
                phase_update_forward(
                    &st.phase[r * 2 * pch..(r + 1) * 2 * pch],
                    &row[head.phat()],
                    &row[head.amp()],
                    &row[head.freq()],
                    cfg.dt,
                    &mut st.phase_next[r * 2 * pch..(r + 1) * 2 * pch],
                );
            }
            let mut start = 0;
            for (part, &m) in cfg.part_channels.iter().enumerate() {
                if let Some(Some(ov)) = edits.phase_override.get(part) {
                    assert_eq!(
                        ov.len(),
                        b * 2 * m,
                        "PartEdits: phase override of part {part} is not (B={b}, 2m={})",
                        2 * m
                    );
                    for r in 0..b {
                        for q in 0..2 * m {
                            st.phase_next[r * 2 * pch + 2 * start + q] = ov[r * 2 * m + q];
                            st.override_mask[r * 2 * pch + 2 * start + q] = 1.0;
                        }
                    }
                }
                start += m;
            }
            reuse(&mut st.hip, b * HIP_DIM);
            let hip_rot = dec.layout().hip_rot.clone();
            for r in 0..b {
                let row = &st.head[r * od..(r + 1) * od];
                let hip = &mut st.hip[r * HIP_DIM..(r + 1) * HIP_DIM];
                hip.copy_from_slice(&row[head.hip()]);
                for (q, i) in hip_rot.clone().enumerate() {
                    hip[3 + q] += st.state[r * s + i];
                }
            }
            let mut z = vec![0.0f32; b * cfg.z_dim];
            for r in 0..b {
                z[r * cfg.z_dim..(r + 1) * cfg.z_dim]
                    .copy_from_slice(&st.head[r * od..(r + 1) * od][head.z(cfg.z_dim)]);
            }
            reuse(&mut st.state_next, b * s);
            dec.forward_step(pd, &st.state, &st.hip, &z, &st.phase_next, b, &mut st.moe, &mut st.state_next);
        }
        sc.steps = steps;
    }

    fn decoder_forward<C>(
        &self, p: &Params, sc: &SeqCache<C>, x: &[f32], b: usize, y: &mut [f32], c: &mut PhaseDecoderCache,
    ) {
        let dc = &self.decoder;
        let [u1, v1, u2, v2, u3, v3] = &mut c.bufs;
        reuse(u1, b * dc.l1.out_dim);
        reuse(v1, b * dc.l1.out_dim);
        reuse(u2, b * dc.l2.out_dim);
        reuse(v2, b * dc.l2.out_dim);
        dc.l1.forward(p, x, b, u1, &mut c.c1, Mode::Train);
        Act::Elu.forward_cached(u1, v1, &mut c.a1);
        dc.l2.forward(p, v1, b, u2, &mut c.c2, Mode::Train);
        match (&dc.style, &dc.l3) {
            (Some(st), Some(l3)) => {
                st.frame_forward(p, &sc.dec_seq, u2, b, v2, &mut c.style);
                reuse(u3, b * l3.out_dim);
                reuse(v3, b * l3.out_dim);
                l3.forward(p, v2, b, u3, &mut c.c3, Mode::Train);
                Act::Elu.forward_cached(u3, v3, &mut c.a3);
                dc.head.forward(p, v3, b, y, &mut c.ch, Mode::Train);
            }
            _ => {
                Act::Elu.forward_cached(u2, v2, &mut c.a2);
                dc.head.forward(p, v2, b, y, &mut c.ch, Mode::Train);
            }
        }
    }

    fn decoder_backward<C>(
        &self, p: &Params, g: &mut Grads, sc: &mut SeqCache<C>, c: &mut PhaseDecoderCache, dy: &[f32], dx: &mut [f32],
    ) {
        let dc = &self.decoder;
        let [u1, _v1, u2, _v2, u3, _v3] = &c.bufs;
        let [d1, d2, d3] = &mut c.d;
        reuse(d2, u2.len());
        d2.fill(0.0);
        match (&dc.style, &dc.l3) {
            (Some(st), Some(l3)) => {
                reuse(d3, u3.len());
                d3.fill(0.0);
                dc.head.backward(p, g, &c.ch, dy, d3);
                reuse(d1, u3.len());
                d1.fill(0.0);
                Act::Elu.backward_cached(&c.a3, d3, d1);
                reuse(d3, u2.len());
                d3.fill(0.0);
                l3.backward(p, g, &c.c3, d1, d3);
                st.frame_backward(p, g, &mut sc.dec_seq, &mut c.style, d3, d2);
            }
            _ => {
                reuse(d3, u2.len());
                d3.fill(0.0);
                dc.head.backward(p, g, &c.ch, dy, d3);
                Act::Elu.backward_cached(&c.a2, d3, d2);
            }
        }
        reuse(d1, u1.len());
        d1.fill(0.0);
        dc.l2.backward(p, g, &c.c2, d2, d1);
        reuse(d3, u1.len());
        d3.fill(0.0);
        Act::Elu.backward_cached(&c.a1, d1, d3);
        dc.l1.backward(p, g, &c.c1, d3, dx);
    }

    /// The whole rollout of a transition: warm-up on GT context, then L generation steps.
    /// Outputs are in `sc.steps[warmup + j]` (`state_next`, `phase_next`, `head`).
    pub fn rollout_forward<D: StepDecoder>(
        &self, p: &Params, dec: &D, pd: &Params, tr: &Transition, sc: &mut SeqCache<D::Cache>,
    ) {
        let cfg = &self.config;
        let (b, s, hd, ctx, l) = (tr.batch, cfg.state_dim, cfg.lstm_hidden, cfg.context, tr.len);
        let pch = cfg.phase_channels();
        assert!(l >= 1, "sampler rollout: the transition needs at least one frame");
        assert!(tr.states.len() >= (ctx + l) * b * s, "sampler rollout: states hold fewer than ctx + L frames");
        let target = &tr.states[(ctx + l - 1) * b * s..(ctx + l) * b * s];
        self.begin(p, tr.style, tr.style_frames, target, tr.noise, b, l, sc);
        let wu = cfg.warmup();
        let (mut h, mut c) = (vec![0.0f32; b * hd], vec![0.0f32; b * hd]);
        let none = PartEdits::none();
        for k in 0..wu + l {
            let frame = if k < wu { 1 + k } else { ctx - 1 + (k - wu) };
            if sc.steps.len() <= k {
                sc.steps.resize_with(k + 1, StepCache::default);
            }
            let (prev_state, prev_phase) = if k <= wu {
                (
                    tr.states[frame * b * s..(frame + 1) * b * s].to_vec(),
                    tr.phases[frame * b * 2 * pch..(frame + 1) * b * 2 * pch].to_vec(),
                )
            } else {
                (sc.steps[k - 1].state_next.clone(), sc.steps[k - 1].phase_next.clone())
            };
            {
                let st = &mut sc.steps[k];
                st.state = prev_state;
                st.phase = prev_phase;
            }
            self.step_forward(p, dec, pd, sc, k, self.tta(l, frame), k >= wu, &h, &c, &none);
            h.copy_from_slice(&sc.steps[k].h);
            c.copy_from_slice(&sc.steps[k].c);
        }
    }

    /// BPTT of [`rollout_forward`](Self::rollout_forward) given the upstream gradients of each generation step
    /// (`dout[j]`, j = 0..L). Accumulates into `g` (the sampler's arena); the decoder is frozen.
    #[allow(clippy::too_many_arguments)]
    pub fn rollout_backward<D: StepDecoder>(
        &self, p: &Params, g: &mut Grads, dec: &D, pd: &Params, gd: &mut Grads, sc: &mut SeqCache<D::Cache>,
        dout: &[StepGrads],
    ) {
        let cfg = &self.config;
        let (b, s, e, d, hd) = (sc.batch, cfg.state_dim, cfg.enc_out, cfg.style_width, cfg.lstm_hidden);
        let pch = cfg.phase_channels();
        let l = sc.len;
        assert_eq!(dout.len(), l, "sampler rollout backward: one StepGrads per generated frame");
        let wu = cfg.warmup();
        let od = cfg.head_dim();
        let head = Head { p: pch };
        let li = d + 2 * e;
        let di = hd + 2 * pch + 2 * e;
        // The weight gradients of the layers run once per step (the LSTM's, the encoders', the decoder's):
        // one GEMM each over all steps at the end, not one per step with the batch's rows (`Grads`).
        let started_deferring = self.defer_weight_grads && g.defer_outer_products();
        // Every per-step gradient buffer lives in `sc.bw` and is reused from rollout to rollout.
        let mut w = std::mem::take(&mut sc.bw);
        zeroed(&mut w.dh, b * hd);
        zeroed(&mut w.dc, b * hd);
        // Gradient reaching the state / phase that step k produced (from step k+1's inputs).
        zeroed(&mut w.d_state_carry, b * s);
        zeroed(&mut w.d_phase_carry, b * 2 * pch);
        let mut steps = std::mem::take(&mut sc.steps);
        let hip_rot = dec.layout().hip_rot.clone();
        for k in (0..wu + l).rev() {
            let st = &mut steps[k];
            zeroed(&mut w.d_state, b * s);
            zeroed(&mut w.d_phase, b * 2 * pch);
            zeroed(&mut w.d_dec_in, b * di);
            if st.generate {
                let j = k - wu;
                let up = &dout[j];
                w.d_state_next.clone_from(&w.d_state_carry);
                kv::axpy(1.0, &up.state_next, &mut w.d_state_next);
                w.d_phase_next.clone_from(&w.d_phase_carry);
                kv::axpy(1.0, &up.phase_next, &mut w.d_phase_next);
                w.d_head.clone_from(&up.head);
                zeroed(&mut w.d_hip, b * HIP_DIM);
                zeroed(&mut w.d_z, b * cfg.z_dim);
                let BackScratch {
                    d_state_next, d_phase_next, d_head, d_hip, d_z, d_state, d_phase, d_dec_in, dh, ..
                } = &mut w;
                dec.backward_step(pd, gd, &mut st.moe, d_state_next, d_state, d_hip, d_z, d_phase_next, true);
                for r in 0..b {
                    let dh_row = &mut d_head[r * od..(r + 1) * od];
                    for q in 0..HIP_DIM {
                        dh_row[head.hip().start + q] += d_hip[r * HIP_DIM + q];
                    }
                    for (q, i) in hip_rot.clone().enumerate() {
                        d_state[r * s + i] += d_hip[r * HIP_DIM + 3 + q];
                    }
                    for q in 0..cfg.z_dim {
                        dh_row[head.z(cfg.z_dim).start + q] += d_z[r * cfg.z_dim + q];
                    }
                }
                for (dp, m) in d_phase_next.iter_mut().zip(&st.override_mask) {
                    *dp *= 1.0 - m;
                }
                for r in 0..b {
                    let row = &st.head[r * od..(r + 1) * od];
                    let (mut dphat, mut damp, mut dfreq) = ([0.0f32; 2 * MAX_CH], [0.0f32; MAX_CH], [0.0f32; MAX_CH]);
                    let (dphat, damp, dfreq) = (&mut dphat[..2 * pch], &mut damp[..pch], &mut dfreq[..pch]);
                    phase_update_backward(
                        &st.phase[r * 2 * pch..(r + 1) * 2 * pch],
                        &row[head.phat()],
                        &row[head.amp()],
                        &row[head.freq()],
                        cfg.dt,
                        &d_phase_next[r * 2 * pch..(r + 1) * 2 * pch],
                        &mut d_phase[r * 2 * pch..(r + 1) * 2 * pch],
                        dphat,
                        damp,
                        dfreq,
                    );
                    let dh_row = &mut d_head[r * od..(r + 1) * od];
                    kv::axpy(1.0, dphat, &mut dh_row[head.phat()]);
                    kv::axpy(1.0, damp, &mut dh_row[head.amp()]);
                    kv::axpy(1.0, dfreq, &mut dh_row[head.freq()]);
                    // The edits scaled the raw head: d raw = d edited * scale.
                    for jj in 0..pch {
                        let (a, f) = (st.amp_scale[r * pch + jj], st.freq_scale[r * pch + jj]);
                        // A frequency edit also advances p̂ (advance_predicted_phase), which has no term here:
                        // rollouts that are differentiated never edit (rollout_forward passes no edits).
                        debug_assert!(f == 1.0, "sampler backward through a frequency edit");
                        dh_row[head.phat().start + 2 * jj] *= a;
                        dh_row[head.phat().start + 2 * jj + 1] *= a;
                        dh_row[head.amp().start + jj] *= a;
                        dh_row[head.freq().start + jj] *= f;
                    }
                }
                let mut dec_cache = std::mem::take(&mut st.dec);
                self.decoder_backward(p, g, sc, &mut dec_cache, d_head, d_dec_in);
                st.dec = dec_cache;
                for r in 0..b {
                    let row = &d_dec_in[r * di..(r + 1) * di];
                    kv::axpy(1.0, &row[..hd], &mut dh[r * hd..(r + 1) * hd]);
                    kv::axpy(1.0, &row[hd..hd + 2 * pch], &mut d_phase[r * 2 * pch..(r + 1) * 2 * pch]);
                }
            }
            // LSTM.
            zeroed(&mut w.d_in, b * li);
            zeroed(&mut w.dh_prev, b * hd);
            zeroed(&mut w.dc_prev, b * hd);
            let BackScratch {
                dh,
                dc,
                dh_prev,
                dc_prev,
                d_in,
                d_dec_in,
                d_emb,
                d_olat,
                d_pre,
                d_slat,
                d_off,
                d_state,
                ..
            } = &mut w;
            self.lstm.step_backward(p, g, &mut st.lstm, dh, dc, d_in, dh_prev, dc_prev);
            if st.generate {
                for r in 0..b {
                    kv::axpy(1.0, &d_dec_in[r * di + hd + 2 * pch..(r + 1) * di], &mut d_in[r * li + d..(r + 1) * li]);
                }
            }
            // h_ctrl -> offset latent and target latent (the PE and the noise are constants).
            zeroed(d_emb, b * d);
            zeroed(d_olat, b * e);
            for r in 0..b {
                d_emb[r * d..(r + 1) * d].copy_from_slice(&d_in[r * li..r * li + d]);
                d_olat[r * e..(r + 1) * e].copy_from_slice(&d_in[r * li + d..r * li + d + e]);
                kv::axpy(1.0, &d_in[r * li + d + e..(r + 1) * li], &mut sc.d_t_lat[r * e..(r + 1) * e]);
            }
            zeroed(d_pre, b * d);
            self.embed_style.frame_backward(p, g, &mut sc.embed_seq, &mut st.embed_style, d_emb, d_pre);
            zeroed(d_slat, b * e);
            self.embed_lin.backward(p, g, &st.embed_lin, d_pre, d_slat);
            self.state_enc.backward(p, g, &mut st.senc, d_slat, d_state);
            zeroed(d_off, b * cfg.offset_dim());
            self.offset_enc.backward(p, g, &mut st.oenc, d_olat, d_off);
            offset_input_backward(&cfg.pace_from, s, st.tta, d_off, d_state);
            std::mem::swap(&mut w.dh, &mut w.dh_prev);
            std::mem::swap(&mut w.dc, &mut w.dc_prev);
            // Inputs of step k came from step k-1's outputs only during generation after its first step.
            std::mem::swap(&mut w.d_state_carry, &mut w.d_state);
            std::mem::swap(&mut w.d_phase_carry, &mut w.d_phase);
        }
        sc.bw = w;
        sc.steps = steps;
        // Sequence level.
        let d_t_lat = std::mem::take(&mut sc.d_t_lat);
        self.target_enc.backward(p, g, &mut sc.tenc, &d_t_lat, &mut []);
        sc.d_t_lat = d_t_lat;
        let mut d_tokens = vec![0.0f32; sc.tokens.len()];
        self.embed_style.seq_backward(p, g, &mut sc.embed_seq, &mut d_tokens);
        if let Some(st) = &self.decoder.style {
            st.seq_backward(p, g, &mut sc.dec_seq, &mut d_tokens);
        }
        self.style_encoder.backward(p, g, &mut sc.style, &d_tokens, &mut []);
        if started_deferring {
            g.flush_outer_products(self.lstm.par);
        }
    }
}

/// Weights of the sampler losses (METHOD §4.3).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossWeights {
    pub pos: f32,
    pub rot: f32,
    pub last_pos: f32,
    pub last_rot: f32,
    pub phase: f32,
    pub amp: f32,
    pub freq: f32,
    pub phase_blend: f32,
    pub foot: f32,
    /// RSMT divides positions by 21 before the L1.
    pub pos_scale: f32,
    /// An extra L1 on the hip's 6D rotation alone (a mean over its 6 entries, added to the `rot` term), on top
    /// of its 2 of the 138 entries `rot` averages over. Without it the sampler learns to use the hip rotation
    /// it hands the frozen BPMoE as one more control input and lets the hip itself go wrong (docs/API.md,
    /// "The pelvis"). 0 (the paper's losses) by default; absent in older run configs.
    #[serde(default)]
    pub hip_rot: f32,
    /// An extra L1 on the hip's position alone (a mean over its 3 entries, scaled as every position, added to
    /// the `pos` term), on top of its 3 entries among the positions `pos` averages over: the root's path,
    /// which decides the long transitions' global error. 0 (the paper's losses) by default.
    #[serde(default)]
    pub root_pos: f32,
    /// An L1 on the hip rotation's change from one frame to the next (6D entries, predicted change against
    /// the ground truth's, a mean over entries, windows and frames; added to the `rot` term). The `rot` and
    /// `hip_rot` terms weigh a frame's absolute hip rotation 1/L of the rollout, so a jump at the first
    /// generated frame that later frames turn back costs little there, and a sampler that gains by handing
    /// the BPMoE a turned hip keeps it. This term prices every frame's turn alike, the first one included
    /// (its previous frame is the last context frame). 0 (the paper's losses) by default.
    #[serde(default)]
    pub hip_turn: f32,
    /// Weight of the first generated frame's own L1s: its positions (scaled as every position, added to the
    /// `pos` term), its rotations and the hip rotation alone (added to `rot`), each a mean over that frame
    /// only, as `last_pos` and `last_rot` weigh the last frame. The per-frame terms weigh the first frame 1/L
    /// of the rollout, so a sampler that turns the hips at the first frame and takes the turn back later
    /// pays little for it; this term prices the continuity with the context directly and leaves the later
    /// frames' hip motion to the paper's losses. 0 (the paper's losses) by default.
    #[serde(default)]
    pub first_frame: f32,
    /// An extra L1 on the hip's position at the last frame alone (a mean over its 3 entries, scaled as every
    /// position, added to the `last_pos` term). The positions `last_pos` averages over are the hip's and the
    /// other joints' relative to it, so the hip's 3 entries are a small share of that mean, while a landing
    /// that misses the keyframe's root position misses it with every joint: the landing metric (mean joint
    /// distance in the world) counts the root error in full. 0 (the paper's losses) by default.
    #[serde(default)]
    pub last_root: f32,
}

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights {
            pos: 1.0,
            rot: 1.0,
            last_pos: 1.0,
            last_rot: 0.5,
            phase: 0.5,
            amp: 0.5,
            freq: 0.5,
            phase_blend: 0.5,
            foot: 0.01,
            pos_scale: 1.0 / 21.0,
            hip_rot: 0.0,
            root_pos: 0.0,
            hip_turn: 0.0,
            first_frame: 0.0,
            last_root: 0.0,
        }
    }
}

/// The loss terms of one rollout (already weighted), and their sum.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossParts {
    pub pos: f64,
    pub rot: f64,
    pub last_pos: f64,
    pub last_rot: f64,
    pub phase: f64,
    pub amp: f64,
    pub freq: f64,
    pub phase_blend: f64,
    pub foot: f64,
}

impl LossParts {
    pub fn total(&self) -> f64 {
        self.pos
            + self.rot
            + self.last_pos
            + self.last_rot
            + self.phase
            + self.amp
            + self.freq
            + self.phase_blend
            + self.foot
    }
}

/// GT phase labels of a transition, time-major like the states: `amps, freqs (T, B, P)`.
#[derive(Clone, Copy, Debug)]
pub struct PhaseTargets<'a> {
    pub amps: &'a [f32],
    pub freqs: &'a [f32],
}

/// RSMT's contact weight from a GT foot speed (cm per frame): 1 below 0.5, smoothstep down to 0 at 1.
pub fn contact_weight(speed: f32) -> f32 {
    if speed < 0.5 {
        1.0
    } else if speed < 1.0 {
        let x = (speed - 0.5) / 0.5;
        2.0 * x * x * x - 3.0 * x * x + 1.0
    } else {
        0.0
    }
}

/// Losses of a rollout against the transition's GT and their gradients (filled into `dout`).
/// L1 terms are means over their entries (`sign` gradients); MSE terms are means of squares.
pub fn rollout_loss<C>(
    cfg: &SamplerConfig, layout: &decoder::StateLayout, w: &LossWeights, tr: &Transition, gt: &PhaseTargets,
    sc: &SeqCache<C>, dout: &mut Vec<StepGrads>,
) -> LossParts {
    let (b, s, ctx, l) = (tr.batch, cfg.state_dim, cfg.context, tr.len);
    let pch = cfg.phase_channels();
    let od = cfg.head_dim();
    let head = Head { p: pch };
    let wu = cfg.warmup();
    dout.resize_with(l, StepGrads::default);
    let n_pos: usize = layout.pos.iter().map(|r| r.len()).sum();
    let n_rot: usize = layout.rot.iter().map(|r| r.len()).sum();
    let mut lp = LossParts::default();
    // Foot entries with weight >= 0.01 over the whole rollout (the contact loss is a mean over them).
    let mut foot_terms = Vec::new();
    for j in 0..l {
        let f = ctx + j;
        for bi in 0..b {
            for &fi in &layout.foot_vel {
                let v = &tr.states[(f * b + bi) * s + fi..(f * b + bi) * s + fi + 3];
                let wgt = contact_weight((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt());
                if wgt >= 0.01 {
                    foot_terms.push((j, bi, fi, wgt));
                }
            }
        }
    }
    for j in 0..l {
        let f = ctx + j;
        let st = &sc.steps[wu + j];
        let (done, rest) = dout.split_at_mut(j);
        let gd = &mut rest[0];
        gd.state_next.clear();
        gd.state_next.resize(b * s, 0.0);
        gd.phase_next.clear();
        gd.phase_next.resize(b * 2 * pch, 0.0);
        gd.head.clear();
        gd.head.resize(b * od, 0.0);
        let last = j == l - 1;
        let gt_s = &tr.states[f * b * s..(f + 1) * b * s];
        let l1 = |ranges: &[std::ops::Range<usize>],
                  n: usize,
                  scale: f32,
                  weight: f32,
                  acc: &mut f64,
                  gd: &mut Vec<f32>,
                  per_frames: usize| {
            if n == 0 || weight == 0.0 {
                return;
            }
            let denom = (n * b * per_frames) as f32;
            for bi in 0..b {
                for r in ranges {
                    for i in r.clone() {
                        let diff = scale * (st.state_next[bi * s + i] - gt_s[bi * s + i]);
                        *acc += (weight * diff.abs() / denom) as f64;
                        gd[bi * s + i] += weight * scale * diff.signum() / denom;
                    }
                }
            }
        };
        l1(&layout.pos, n_pos, w.pos_scale, w.pos, &mut lp.pos, &mut gd.state_next, l);
        l1(&layout.rot, n_rot, 1.0, w.rot, &mut lp.rot, &mut gd.state_next, l);
        l1(
            std::slice::from_ref(&layout.hip_rot),
            layout.hip_rot.len(),
            1.0,
            w.hip_rot,
            &mut lp.rot,
            &mut gd.state_next,
            l,
        );
        l1(
            std::slice::from_ref(&layout.hip_pos),
            layout.hip_pos.len(),
            w.pos_scale,
            w.root_pos,
            &mut lp.pos,
            &mut gd.state_next,
            l,
        );
        if w.hip_turn != 0.0 {
            // The previous frame: the step before's output, or the last context frame (data) at j = 0.
            let gt_prev = &tr.states[(f - 1) * b * s..f * b * s];
            let denom = (layout.hip_rot.len() * b * l) as f32;
            let prev = if j > 0 { &sc.steps[wu + j - 1].state_next[..] } else { gt_prev };
            for bi in 0..b {
                for i in layout.hip_rot.clone() {
                    let k = bi * s + i;
                    let diff = (st.state_next[k] - prev[k]) - (gt_s[k] - gt_prev[k]);
                    lp.rot += (w.hip_turn * diff.abs() / denom) as f64;
                    let gr = w.hip_turn * diff.signum() / denom;
                    gd.state_next[k] += gr;
                    if j > 0 {
                        done[j - 1].state_next[k] -= gr;
                    }
                }
            }
        }
        if j == 0 {
            l1(&layout.pos, n_pos, w.pos_scale, w.first_frame, &mut lp.pos, &mut gd.state_next, 1);
            l1(&layout.rot, n_rot, 1.0, w.first_frame, &mut lp.rot, &mut gd.state_next, 1);
            let hip = std::slice::from_ref(&layout.hip_rot);
            l1(hip, layout.hip_rot.len(), 1.0, w.first_frame, &mut lp.rot, &mut gd.state_next, 1);
        }
        if last {
            l1(&layout.pos, n_pos, w.pos_scale, w.last_pos, &mut lp.last_pos, &mut gd.state_next, 1);
            l1(&layout.rot, n_rot, 1.0, w.last_rot, &mut lp.last_rot, &mut gd.state_next, 1);
            let hip = std::slice::from_ref(&layout.hip_pos);
            l1(hip, layout.hip_pos.len(), w.pos_scale, w.last_root, &mut lp.last_pos, &mut gd.state_next, 1);
        }
        // Phase terms: the GT of frame f.
        let gt_p = &tr.phases[f * b * 2 * pch..(f + 1) * b * 2 * pch];
        let gt_a = &gt.amps[f * b * pch..(f + 1) * b * pch];
        let gt_f = &gt.freqs[f * b * pch..(f + 1) * b * pch];
        let (n2, n1) = ((b * 2 * pch * l) as f32, (b * pch * l) as f32);
        for bi in 0..b {
            let row = &st.head[bi * od..(bi + 1) * od];
            for q in 0..2 * pch {
                let dp = row[head.phat().start + q] - gt_p[bi * 2 * pch + q];
                lp.phase += (w.phase * dp * dp / n2) as f64;
                gd.head[bi * od + head.phat().start + q] += w.phase * 2.0 * dp / n2;
                let db = st.phase_next[bi * 2 * pch + q] - gt_p[bi * 2 * pch + q];
                lp.phase_blend += (w.phase_blend * db * db / n2) as f64;
                gd.phase_next[bi * 2 * pch + q] += w.phase_blend * 2.0 * db / n2;
            }
            for q in 0..pch {
                let da = row[head.amp().start + q] - gt_a[bi * pch + q];
                lp.amp += (w.amp * da * da / n1) as f64;
                gd.head[bi * od + head.amp().start + q] += w.amp * 2.0 * da / n1;
                let dfq = row[head.freq().start + q] - gt_f[bi * pch + q];
                lp.freq += (w.freq * dfq * dfq / n1) as f64;
                gd.head[bi * od + head.freq().start + q] += w.freq * 2.0 * dfq / n1;
            }
        }
    }
    if !foot_terms.is_empty() && w.foot != 0.0 {
        let n = foot_terms.len() as f32;
        for &(j, bi, fi, wgt) in &foot_terms {
            let st = &sc.steps[wu + j];
            let v = &st.state_next[bi * s + fi..bi * s + fi + 3];
            let sq = v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + 1e-6;
            lp.foot += (w.foot * wgt * sq / n) as f64;
            for q in 0..3 {
                dout[j].state_next[bi * s + fi + q] += w.foot * wgt * 2.0 * v[q] / n;
            }
        }
    }
    lp
}

/// The online sampler for the in-betweening API: one frame per [`step`](SamplerState::step), with
/// edits that may change between steps, for a batch of characters. A clone continues independently from the
/// same point (the API's part-isolated edits run an unedited copy beside the edited one).
#[derive(Clone)]
pub struct SamplerState<'a, D: StepDecoder> {
    pub sampler: &'a Sampler,
    pub params: &'a Params,
    pub decoder: &'a D,
    pub decoder_params: &'a Params,
    seq: SeqCache<D::Cache>,
    h: Vec<f32>,
    c: Vec<f32>,
    /// `(B, S)` current pose state and `(B, 2P)` current phase.
    pub state: Vec<f32>,
    pub phase: Vec<f32>,
    /// Frames generated so far, and the transition length L.
    pub frame: usize,
    pub len: usize,
}

impl<'a, D: StepDecoder> SamplerState<'a, D> {
    /// Starts a transition: `context (ctx, B, S)` and `context_phases (ctx, B, 2P)` (time-major), the
    /// `target (B, S)`, length L, the style input `(B, C, T)` and the noise `(B, 2E)` (zeros for the mean
    /// behaviour; [`Sampler::draw_noise`] with a seeded `Rng` for diverse results). Runs the LSTM warm-up.
    #[allow(clippy::too_many_arguments)]
    pub fn start(
        sampler: &'a Sampler, params: &'a Params, decoder: &'a D, decoder_params: &'a Params, context: &[f32],
        context_phases: &[f32], target: &[f32], len: usize, style: &[f32], style_frames: usize, noise: &[f32],
        batch: usize,
    ) -> Self {
        let cfg = &sampler.config;
        let (s, hd, ctx) = (cfg.state_dim, cfg.lstm_hidden, cfg.context);
        let p2 = 2 * cfg.phase_channels();
        assert!(len >= 1, "SamplerState: the transition needs at least one frame");
        assert_eq!(context.len(), ctx * batch * s, "SamplerState: context is not (ctx={ctx}, B={batch}, S={s})");
        assert_eq!(context_phases.len(), ctx * batch * p2, "SamplerState: context phases are not (ctx, B, 2P)");
        let mut seq = SeqCache::default();
        sampler.begin(params, style, style_frames, target, noise, batch, len, &mut seq);
        let (mut h, mut c) = (vec![0.0f32; batch * hd], vec![0.0f32; batch * hd]);
        let none = PartEdits::none();
        for k in 0..cfg.warmup() {
            let frame = 1 + k;
            seq.steps.resize_with(1, StepCache::default);
            seq.steps[0].state = context[frame * batch * s..(frame + 1) * batch * s].to_vec();
            seq.steps[0].phase = context_phases[frame * batch * p2..(frame + 1) * batch * p2].to_vec();
            sampler.step_forward(
                params,
                decoder,
                decoder_params,
                &mut seq,
                0,
                sampler.tta(len, frame),
                false,
                &h,
                &c,
                &none,
            );
            h.copy_from_slice(&seq.steps[0].h);
            c.copy_from_slice(&seq.steps[0].c);
        }
        let state = context[(ctx - 1) * batch * s..ctx * batch * s].to_vec();
        let phase = context_phases[(ctx - 1) * batch * p2..ctx * batch * p2].to_vec();
        SamplerState { sampler, params, decoder, decoder_params, seq, h, c, state, phase, frame: 0, len }
    }

    /// Whether the transition has produced all L frames.
    pub fn done(&self) -> bool {
        self.frame >= self.len
    }

    /// One frame: writes the next pose state `(B, S)` into `out_pose` (and keeps it, and the new phase, as the
    /// current ones). Steps past L keep going with tta = 0 frames left (clamped by the embeddings).
    pub fn step(&mut self, edits: &PartEdits, out_pose: &mut [f32]) {
        let frame = self.sampler.config.context - 1 + self.frame;
        self.seq.steps.resize_with(1, StepCache::default);
        self.seq.steps[0].state.clone_from(&self.state);
        self.seq.steps[0].phase.clone_from(&self.phase);
        let tta = self.sampler.tta(self.len, frame).max(0.0);
        self.sampler.step_forward(
            self.params,
            self.decoder,
            self.decoder_params,
            &mut self.seq,
            0,
            tta,
            true,
            &self.h,
            &self.c,
            edits,
        );
        let st = &self.seq.steps[0];
        self.h.copy_from_slice(&st.h);
        self.c.copy_from_slice(&st.c);
        self.state.copy_from_slice(&st.state_next);
        self.phase.copy_from_slice(&st.phase_next);
        out_pose.copy_from_slice(&st.state_next);
        self.frame += 1;
    }

    /// `(B, O)` the last step's head (after edits): p̂, Â, F̂, hip, z.
    pub fn last_head(&self) -> &[f32] {
        &self.seq.steps[0].head
    }
}

/// Parameter count of a slot-name prefix (`"sampler."` for the whole sampler).
pub fn param_count(p: &Params, prefix: &str) -> usize {
    p.slots().iter().filter(|s| s.name.starts_with(prefix)).map(|s| s.len).sum()
}

/// Multiply-accumulates per generated frame (batch 1, weights only; the attention over N tokens counted as
/// 2 N D), and once per transition (style CNN, AdaIN MLPs, attention keys/values, target encoder), for a
/// style clip of `style_frames` frames.
pub fn macs(cfg: &SamplerConfig, style_frames: usize) -> (u64, u64) {
    let (s, e1, e, d, hd) = (
        cfg.state_dim as u64,
        cfg.enc_hidden as u64,
        cfg.enc_out as u64,
        cfg.style_width as u64,
        cfg.lstm_hidden as u64,
    );
    let p = cfg.phase_channels() as u64;
    let n = (style_frames - crate::models::style::STYLE_FRAMES_LOST) as u64;
    let enc = |i: u64| i * e1 + e1 * e;
    let atn_frame = 2 * d * d + 2 * n * d;
    let block_once = d * d + d * 2 * d + 2 * n * d * d;
    let mut per = enc(s) + enc(cfg.offset_dim() as u64) + e * d + atn_frame + 4 * hd * (d + 2 * e + hd);
    let di = hd + 2 * p + 2 * e;
    let od = cfg.head_dim() as u64;
    let mut once = enc(s) + block_once;
    match cfg.decoder {
        PhaseDecoderKind::Rsmt => {
            per += di * cfg.dec_hidden as u64 + cfg.dec_hidden as u64 * d + atn_frame + d * d + d * od;
            once += block_once;
        }
        PhaseDecoderKind::Paper => {
            per += di * cfg.dec_hidden as u64
                + cfg.dec_hidden as u64 * cfg.dec_hidden2 as u64
                + cfg.dec_hidden2 as u64 * od
        }
    }
    let t = style_frames as u64;
    let c = cfg.style_channels as u64;
    once += c * d * t + 3 * d * d * (t - 2) + 3 * d * d * (t - 4) + 5 * d * d * (t - 8);
    (per, once)
}

pub mod cases;

/// Gradient-check cases of this model, included in `models::gradcheck::all_cases()` (and so in `phasewise gradcheck`).
pub fn gradcheck_cases() -> Vec<crate::check::Case> {
    cases::cases()
}
