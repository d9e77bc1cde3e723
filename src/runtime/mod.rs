//! The inference runtime: the motion sampler driving the frozen BPMoE decoder, one frame per call, for a batch
//! of characters, with the same state-space interface as [`SamplerState`](crate::models::sampler::SamplerState)
//! (`start(context, context_phases, target, len, style, style_frames, noise, batch)`, then
//! `step(&PartEdits, out_pose)`), so callers can switch between the two behind one seam.
//!
//! It computes the same function as `SamplerState::step` with `MoeStep` (test `tests/runtime_equivalence.rs`),
//! organised for speed rather than for backward:
//! * **No heap allocation per frame.** Every buffer is sized by [`Runtime::start`] (or
//!   [`InferState::restart`]) for the batch; a step only writes into them (test `tests/runtime_alloc.rs`, a
//!   counting global allocator). Nothing is cached for a backward pass; the BPMoE's FK positions (not part of
//!   the state) are not computed.
//! * **State in place.** The LSTM's `h, c`, the pose state and the phase live in the [`InferState`]; the cell
//!   update writes `h, c` in place, the decoder writes the next pose into a second buffer that is swapped in.
//! * **Fused epilogues** ([`crate::kernels::fused`]): bias + activation in one pass over each layer's output;
//!   the 8-expert blend, its biases and the ELU in one pass; both LSTM biases, the gates and the cell update in
//!   one pass.
//! * **Two cores, one level.** [`RuntimeOptions::par`] gives the threads (1 or 2). Each layer is one parallel
//!   section split over the caller and a helper thread ([`pair`]): at batch 1 by output features (each thread
//!   streams half the weights), at batch B by output columns too, over weights packed once at build into the
//!   GEMM's panel layout (`kernels::gemm::PackedB`: no per-frame re-packing, each thread streams half the
//!   panels); the kernels inside run `Par::Seq`. The per-sample style attention at batch B is split by
//!   samples (two matrix-vector products per sample).
//! * **bf16 weights** ([`Precision::Bf16`]): the per-frame weight matrices are also stored as bf16 and the
//!   batch-1 products read those (half the bytes), with activations narrowed to bf16 per layer and f32
//!   accumulation (`vdpbf16ps` where the CPU has AVX512_BF16). At batch B the f32 GEMMs run (compute-bound,
//!   bf16 storage would not help them). The difference from f32 is bounded in `tests/runtime_equivalence.rs`.
//!
//! Per transition ([`Runtime::start`]) the style CNN, the AdaIN MLPs, the attention keys/values and the target
//! latent run through the models' own layers (`Sampler`'s modules), then the LSTM warm-up over the context.

mod dense;
mod pair;
mod state;

pub use dense::{ExpertBlend, PAR_MIN_BYTES, PAR_MIN_FLOPS};
pub use pair::Pair;
pub use state::InferState;

use dense::{Dense, Experts, LstmLayer};

use crate::kernels::Par;
use crate::models::moe::{MoeDecoder, PoseLayout};
use crate::models::sampler::{PhaseDecoderKind, Sampler};
use crate::nn::embedding::{NoiseRamp, TtaEmbedding};
use crate::params::{ParamId, Params};
use std::ops::{Deref, Range};
use std::sync::Arc;

/// A network (or its weight arena) as a [`Runtime`] holds it: borrowed from a caller that owns it (the
/// benchmarks, the tests), or shared through an `Arc`, so that one value can own both the networks and the
/// runtime built from them (`api::Model`; a runtime borrowing its owner's fields would be self-referential).
#[derive(Debug)]
pub enum Held<'a, T: ?Sized> {
    Borrowed(&'a T),
    Shared(Arc<T>),
}

impl<T: ?Sized> Clone for Held<'_, T> {
    fn clone(&self) -> Self {
        match self {
            Held::Borrowed(r) => Held::Borrowed(r),
            Held::Shared(a) => Held::Shared(Arc::clone(a)),
        }
    }
}

impl<T: ?Sized> Deref for Held<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        match self {
            Held::Borrowed(r) => r,
            Held::Shared(a) => a,
        }
    }
}

/// One slot's floats in a held arena (a view, never a copy: the batch-1 products stream the arena itself).
#[derive(Clone, Debug)]
struct Weights<'a> {
    arena: Held<'a, Params>,
    range: Range<usize>,
}

impl<'a> Weights<'a> {
    fn of(p: &Held<'a, Params>, id: ParamId) -> Self {
        Weights { arena: p.clone(), range: p.slot(id).range() }
    }
}

impl Deref for Weights<'_> {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.arena.as_slice()[self.range.clone()]
    }
}

/// How the weights of the per-frame products are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Precision {
    F32,
    /// bf16 copies of the weights for batch-1 products (f32 accumulation).
    Bf16,
}

impl Precision {
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
        }
    }
}

/// Options of a [`Runtime`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RuntimeOptions {
    /// Threads per frame: `Par::Seq` (1) or `Par::Rayon(2)` (the caller plus the runtime's own helper thread;
    /// more than 2 is treated as 2).
    pub par: Par,
    pub precision: Precision,
    /// The batch-1 expert product's form (measured: `phasewise bench infer`; see docs/BENCHMARKS.md).
    pub blend: ExpertBlend,
}

impl Default for RuntimeOptions {
    fn default() -> Self {
        RuntimeOptions { par: Par::Seq, precision: Precision::F32, blend: ExpertBlend::Outputs }
    }
}

/// The PLU coefficients of an encoder and its two layers.
#[derive(Clone, Debug)]
struct EncoderW<'a> {
    l1: Dense<'a>,
    a1: (f32, f32),
    l2: Dense<'a>,
    a2: (f32, f32),
}

impl<'a> EncoderW<'a> {
    fn new(e: &crate::models::sampler::blocks::Encoder, p: &Held<'a, Params>, bf16: bool) -> Self {
        let plu = |pl: &crate::nn::activation::Plu| (p.value(pl.alpha)[0], p.value(pl.c)[0]);
        EncoderW { l1: Dense::new(&e.l1, p, bf16), a1: plu(&e.a1), l2: Dense::new(&e.l2, p, bf16), a2: plu(&e.a2) }
    }
}

/// The per-frame layers of a style block: the attention's query and output projections.
#[derive(Clone, Debug)]
struct StyleW<'a> {
    f: Dense<'a>,
    k: Dense<'a>,
}

impl<'a> StyleW<'a> {
    fn new(s: &crate::models::sampler::blocks::StyleBlock, p: &Held<'a, Params>, bf16: bool) -> Self {
        StyleW { f: Dense::new(&s.atn.f, p, bf16), k: Dense::new(&s.atn.k, p, bf16) }
    }
}

/// The sampler and the frozen BPMoE decoder, prepared for inference (weights viewed in place; bf16 copies
/// and the batch-B GEMM's packed copies made once: the packed copy is as large as the f32 weights). Start
/// transitions with [`Runtime::start`]. [`Runtime::new`] borrows the networks, [`Runtime::shared`] shares
/// them (a `Runtime<'static>` that can live beside them).
pub struct Runtime<'a> {
    pub sampler: Held<'a, Sampler>,
    pub params: Held<'a, Params>,
    pub moe: Held<'a, MoeDecoder>,
    pub moe_params: Held<'a, Params>,
    pub pose: Held<'a, PoseLayout>,
    pub options: RuntimeOptions,
    state_enc: EncoderW<'a>,
    offset_enc: EncoderW<'a>,
    embed_lin: Dense<'a>,
    embed_style: StyleW<'a>,
    lstm: LstmLayer<'a>,
    dec_l1: Dense<'a>,
    dec_l2: Dense<'a>,
    dec_style: Option<StyleW<'a>>,
    dec_l3: Option<Dense<'a>>,
    dec_head: Dense<'a>,
    gate: Vec<Dense<'a>>,
    e1: Experts<'a>,
    e2: Experts<'a>,
    e3: Experts<'a>,
    pe_style: TtaEmbedding,
    pe_enc: TtaEmbedding,
    ramp: NoiseRamp,
    /// `(P)` the part of each phase channel.
    channel_part: Vec<usize>,
}

impl<'a> Runtime<'a> {
    /// Prepares the runtime. `moe` is the BPMoE decoder the sampler was trained with (its slots in
    /// `moe_params`), `pose` its layout. Panics if the sampler and the decoder do not fit together (z width,
    /// phase width, state width): a programming error, as for `SamplerState`.
    pub fn new(
        sampler: &'a Sampler, params: &'a Params, moe: &'a MoeDecoder, moe_params: &'a Params, pose: &'a PoseLayout,
        options: RuntimeOptions,
    ) -> Self {
        use Held::Borrowed as B;
        Runtime::build(B(sampler), B(params), B(moe), B(moe_params), B(pose), options)
    }

    /// [`Runtime::new`] over shared networks: the runtime keeps them alive, so it borrows nothing.
    pub fn shared(
        sampler: Arc<Sampler>, params: Arc<Params>, moe: Arc<MoeDecoder>, moe_params: Arc<Params>,
        pose: Arc<PoseLayout>, options: RuntimeOptions,
    ) -> Runtime<'static> {
        use Held::Shared as S;
        Runtime::build(S(sampler), S(params), S(moe), S(moe_params), S(pose), options)
    }

    fn build(
        sampler: Held<'a, Sampler>, params: Held<'a, Params>, moe: Held<'a, MoeDecoder>, moe_params: Held<'a, Params>,
        pose: Held<'a, PoseLayout>, options: RuntimeOptions,
    ) -> Self {
        let cfg = &sampler.config;
        assert_eq!(cfg.state_dim, pose.state_dim(), "runtime: sampler state width vs BPMoE layout");
        assert_eq!(cfg.z_dim, moe.z_dim, "runtime: sampler z width vs BPMoE");
        assert_eq!(2 * cfg.phase_channels(), moe.phase_dim, "runtime: sampler phase width vs BPMoE");
        let bf = options.precision == Precision::Bf16;
        let dec = &sampler.decoder;
        let (dec_style, dec_l3) = match dec.kind {
            PhaseDecoderKind::Rsmt => (
                Some(StyleW::new(dec.style.as_ref().expect("RSMT decoder has a style block"), &params, bf)),
                Some(Dense::new(dec.l3.as_ref().expect("RSMT decoder has l3"), &params, bf)),
            ),
            PhaseDecoderKind::Paper => (None, None),
        };
        Runtime {
            state_enc: EncoderW::new(&sampler.state_enc, &params, bf),
            offset_enc: EncoderW::new(&sampler.offset_enc, &params, bf),
            embed_lin: Dense::new(&sampler.embed_lin, &params, bf),
            embed_style: StyleW::new(&sampler.embed_style, &params, bf),
            lstm: LstmLayer::new(&sampler.lstm, &params, bf),
            dec_l1: Dense::new(&dec.l1, &params, bf),
            dec_l2: Dense::new(&dec.l2, &params, bf),
            dec_style,
            dec_l3,
            dec_head: Dense::new(&dec.head, &params, bf),
            gate: moe.gate.layers.iter().map(|l| Dense::new(l, &moe_params, bf)).collect(),
            e1: Experts::new(&moe.e1, &moe_params, bf, options.blend),
            e2: Experts::new(&moe.e2, &moe_params, bf, options.blend),
            e3: Experts::new(&moe.e3, &moe_params, bf, options.blend),
            pe_style: TtaEmbedding::new(cfg.style_width, cfg.tta_cap),
            pe_enc: TtaEmbedding::new(cfg.enc_out, cfg.tta_cap),
            ramp: NoiseRamp { start: cfg.noise_ramp_start, end: cfg.noise_ramp_end },
            channel_part: cfg.channel_parts(),
            sampler,
            params,
            moe,
            moe_params,
            pose,
            options,
        }
    }

    fn style_blocks(&self) -> usize {
        1 + self.dec_style.is_some() as usize
    }

    /// Bytes of weights one generated frame reads (each per-frame matrix once, in its stored precision), plus
    /// the attention keys and values of `tokens` style tokens for `batch` characters (f32).
    pub fn frame_bytes(&self, batch: usize, tokens: usize) -> f64 {
        let mut w = self.state_enc.l1.weight_bytes()
            + self.state_enc.l2.weight_bytes()
            + self.offset_enc.l1.weight_bytes()
            + self.offset_enc.l2.weight_bytes()
            + self.embed_lin.weight_bytes()
            + self.embed_style.f.weight_bytes()
            + self.embed_style.k.weight_bytes()
            + self.lstm.weight_bytes()
            + self.dec_l1.weight_bytes()
            + self.dec_l2.weight_bytes()
            + self.dec_head.weight_bytes()
            + self.e1.weight_bytes()
            + self.e2.weight_bytes()
            + self.e3.weight_bytes();
        w += self.gate.iter().map(|g| g.weight_bytes()).sum::<usize>();
        if let (Some(s), Some(l3)) = (&self.dec_style, &self.dec_l3) {
            w += s.f.weight_bytes() + s.k.weight_bytes() + l3.weight_bytes();
        }
        let d = self.sampler.config.style_width;
        (w + self.style_blocks() * 2 * batch * tokens * d * 4) as f64
    }

    /// Floating-point operations of one generated frame for `batch` characters: 2 per multiply-add of every
    /// product (all K experts of each expert layer, as computed) and of the attention over `tokens` tokens.
    pub fn frame_flops(&self, batch: usize, tokens: usize) -> f64 {
        self.frame_flops_parts(batch, tokens).total()
    }

    /// [`frame_flops`](Self::frame_flops) by part: recurrent (encoders, style embedding, LSTM; what a warm-up
    /// step runs), phase decoder, BPMoE decoder.
    pub fn frame_flops_parts(&self, batch: usize, tokens: usize) -> FrameFlops {
        let dense = |l: &Dense| (l.out * l.inp) as f64;
        let d = self.sampler.config.style_width;
        let atn = (2 * tokens * d) as f64;
        let recurrent = dense(&self.state_enc.l1)
            + dense(&self.state_enc.l2)
            + dense(&self.offset_enc.l1)
            + dense(&self.offset_enc.l2)
            + dense(&self.embed_lin)
            + dense(&self.embed_style.f)
            + dense(&self.embed_style.k)
            + atn
            + (4 * self.lstm.hidden * (self.lstm.input + self.lstm.hidden)) as f64;
        let mut decoder = dense(&self.dec_l1) + dense(&self.dec_l2) + dense(&self.dec_head);
        if let (Some(s), Some(l3)) = (&self.dec_style, &self.dec_l3) {
            decoder += dense(&s.f) + dense(&s.k) + dense(l3) + atn;
        }
        let mut moe = self.gate.iter().map(dense).sum::<f64>();
        for e in [&self.e1, &self.e2, &self.e3] {
            moe += (e.k * e.out * e.inp) as f64;
        }
        let f = 2.0 * batch as f64;
        FrameFlops { recurrent: f * recurrent, decoder: f * decoder, moe: f * moe }
    }

    /// Starts a transition (see [`InferState::restart`] for the arguments).
    #[allow(clippy::too_many_arguments)]
    pub fn start(
        &'a self, context: &[f32], context_phases: &[f32], target: &[f32], len: usize, style: &[f32],
        style_frames: usize, noise: &[f32], batch: usize,
    ) -> InferState<'a> {
        let mut st = InferState::new(self);
        st.restart(context, context_phases, target, len, style, style_frames, noise, batch);
        st
    }
}

/// FLOPs of the per-frame parts: recurrent (encoders, style embedding, LSTM), phase decoder, BPMoE decoder.
#[derive(Clone, Copy, Debug)]
pub struct FrameFlops {
    pub recurrent: f64,
    pub decoder: f64,
    pub moe: f64,
}

impl FrameFlops {
    pub fn total(&self) -> f64 {
        self.recurrent + self.decoder + self.moe
    }
}
