//! One running transition of the runtime: its per-sequence tensors, the recurrent state, and every buffer a
//! frame writes, all sized by [`InferState::restart`] and reused by [`InferState::step`].

use super::dense::Scratch;
use super::pair::{Pair, SendPtr};
use super::{Runtime, StyleW};
use crate::kernels::fused::Act;
use crate::kernels::gemm::sgemm;
use crate::kernels::par::split_aligned;
use crate::kernels::vec as kv;
use crate::kernels::{Par, Trans};
use crate::models::moe::{condition_row, residual_update_row, HIP_NEXT_DIM};
use crate::models::sampler::blocks::{EncoderCache, StyleSeqCache};
use crate::models::sampler::phase_update::{advance_predicted_phase, phase_update_forward};
use crate::models::sampler::{offset_input, PartEdits, PhaseDecoderKind};
use crate::models::style::StyleCache;
use crate::nn::norm::{adain_forward, row_norm_forward, AdaInCache, RowNormCache};
use crate::nn::softmax::softmax_infer;
use crate::nn::{reuse, Mode};

/// Every per-frame buffer (shapes for batch B).
#[derive(Clone, Debug, Default)]
struct Bufs {
    /// `(B, S)` target - state.
    offset: Vec<f32>,
    /// `(B, E1)` encoder hidden, `(B, E)` state and offset latents.
    enc_h: Vec<f32>,
    s_lat: Vec<f32>,
    o_lat: Vec<f32>,
    /// `(B, D)` embedding before and after its style block; style block scratch; attention x̂, q, context.
    embed_pre: Vec<f32>,
    emb: Vec<f32>,
    sa: Vec<f32>,
    sb: Vec<f32>,
    sc: Vec<f32>,
    xhat: Vec<f32>,
    q: Vec<f32>,
    ctx: Vec<f32>,
    /// `(B, N)` attention weights.
    attn: Vec<f32>,
    /// `(D)`, `(E)` the tta embeddings.
    pe_d: Vec<f32>,
    pe_e: Vec<f32>,
    /// `(B, D + 2E)` LSTM input; `(B, 4H)` gates and scratch; `(H)` bf16 copy of h.
    lstm_in: Vec<f32>,
    gates: Vec<f32>,
    gtmp: Vec<f32>,
    h16: Vec<u16>,
    /// Phase decoder: `(B, H + 2P + 2E)` input, hidden layers, `(B, O)` head.
    dec_in: Vec<f32>,
    v1: Vec<f32>,
    u2: Vec<f32>,
    v2: Vec<f32>,
    v3: Vec<f32>,
    head: Vec<f32>,
    /// `(B, 2P)` next phase; `(B, 9)` hip input; `(B, Z)` z.
    phase_next: Vec<f32>,
    hip: Vec<f32>,
    z: Vec<f32>,
    /// BPMoE: gate input and hidden layers, logits, `(B, K)` ω; condition, expert layers, output, next state.
    gate_in: Vec<f32>,
    ga: Vec<f32>,
    gb: Vec<f32>,
    omega: Vec<f32>,
    x1: Vec<f32>,
    h1: Vec<f32>,
    x2: Vec<f32>,
    h2: Vec<f32>,
    out: Vec<f32>,
    state_next: Vec<f32>,
    norm: RowNormCache,
    adain: AdaInCache,
}

/// A transition in progress (see [`Runtime::start`]). Holds its own helper thread when the runtime runs on 2.
pub struct InferState<'a> {
    rt: &'a Runtime<'a>,
    pair: Pair,
    pub batch: usize,
    /// Frames generated so far, and the transition length L.
    pub frame: usize,
    pub len: usize,
    n_tokens: usize,
    style_cache: StyleCache,
    tokens: Vec<f32>,
    mean_token: Vec<f32>,
    embed_seq: StyleSeqCache,
    dec_seq: StyleSeqCache,
    target: Vec<f32>,
    noise: Vec<f32>,
    t_lat: Vec<f32>,
    tenc: EncoderCache,
    /// `(B, S)` current pose state, `(B, 2P)` current phase, `(B, H)` LSTM state.
    state: Vec<f32>,
    phase: Vec<f32>,
    h: Vec<f32>,
    c: Vec<f32>,
    b: Bufs,
    sc: Scratch,
}

/// A copy that continues exactly as the original would (the same buffers and recurrent state, its own
/// thread pair of the runtime's width): the API's unedited shadow chain of isolated edits. It allocates (a
/// copy of every buffer, and a helper thread on a 2-thread runtime), once, when the chain forks.
impl Clone for InferState<'_> {
    fn clone(&self) -> Self {
        InferState {
            rt: self.rt,
            pair: Pair::new(self.rt.options.par.threads().min(2)),
            batch: self.batch,
            frame: self.frame,
            len: self.len,
            n_tokens: self.n_tokens,
            style_cache: self.style_cache.clone(),
            tokens: self.tokens.clone(),
            mean_token: self.mean_token.clone(),
            embed_seq: self.embed_seq.clone(),
            dec_seq: self.dec_seq.clone(),
            target: self.target.clone(),
            noise: self.noise.clone(),
            t_lat: self.t_lat.clone(),
            tenc: self.tenc.clone(),
            state: self.state.clone(),
            phase: self.phase.clone(),
            h: self.h.clone(),
            c: self.c.clone(),
            b: self.b.clone(),
            sc: self.sc.clone(),
        }
    }
}

impl<'a> InferState<'a> {
    /// An idle state (call [`restart`](Self::restart) before stepping).
    pub fn new(rt: &'a Runtime<'a>) -> Self {
        InferState {
            rt,
            pair: Pair::new(rt.options.par.threads().min(2)),
            batch: 0,
            frame: 0,
            len: 0,
            n_tokens: 0,
            style_cache: StyleCache::default(),
            tokens: Vec::new(),
            mean_token: Vec::new(),
            embed_seq: StyleSeqCache::default(),
            dec_seq: StyleSeqCache::default(),
            target: Vec::new(),
            noise: Vec::new(),
            t_lat: Vec::new(),
            tenc: EncoderCache::default(),
            state: Vec::new(),
            phase: Vec::new(),
            h: Vec::new(),
            c: Vec::new(),
            b: Bufs::default(),
            sc: Scratch::default(),
        }
    }

    /// Starts (or restarts, reusing every buffer) a transition: `context (ctx, B, S)` and
    /// `context_phases (ctx, B, 2P)` time-major, `target (B, S)`, length L, the style input `(B, C, T)`, the
    /// noise `(B, 2E)` (zeros for the mean behaviour). Runs the style encoder and the LSTM warm-up, exactly as
    /// `SamplerState::start`. Panics on shapes that do not fit (as `SamplerState::start` does).
    #[allow(clippy::too_many_arguments)]
    pub fn restart(
        &mut self, context: &[f32], context_phases: &[f32], target: &[f32], len: usize, style: &[f32],
        style_frames: usize, noise: &[f32], batch: usize,
    ) {
        let rt = self.rt;
        let (sm, p) = (&*rt.sampler, &*rt.params);
        let cfg = &sm.config;
        let (s, ctx, e, d) = (cfg.state_dim, cfg.context, cfg.enc_out, cfg.style_width);
        let pch = cfg.phase_channels();
        let p2 = 2 * pch;
        assert!(len >= 1, "runtime: the transition needs at least one frame");
        assert!(batch >= 1, "runtime: the batch needs at least one character");
        assert_eq!(context.len(), ctx * batch * s, "runtime: context is not (ctx={ctx}, B={batch}, S={s})");
        assert_eq!(context_phases.len(), ctx * batch * p2, "runtime: context phases are not (ctx, B, 2P)");
        assert_eq!(target.len(), batch * s, "runtime: target is not (B, S)");
        assert_eq!(noise.len(), batch * 2 * e, "runtime: noise is not (B, 2E)");
        (self.batch, self.len, self.frame) = (batch, len, 0);
        self.size_buffers();
        // Once per sequence: style tokens, their mean, AdaIN γβ and attention keys/values per style block,
        // the target latent (what `Sampler::begin` computes).
        let n = sm.style_encoder.tokens(style_frames);
        self.n_tokens = n;
        reuse(&mut self.tokens, batch * n * d);
        sm.style_encoder.forward(p, style, batch, style_frames, &mut self.tokens, &mut self.style_cache, Mode::Train);
        reuse(&mut self.mean_token, batch * d);
        self.mean_token.fill(0.0);
        for bi in 0..batch {
            for t in 0..n {
                kv::axpy(
                    1.0 / n as f32,
                    &self.tokens[(bi * n + t) * d..(bi * n + t + 1) * d],
                    &mut self.mean_token[bi * d..(bi + 1) * d],
                );
            }
        }
        sm.embed_style.prepare(p, &self.tokens, &self.mean_token, batch, n, &mut self.embed_seq);
        if let Some(st) = &sm.decoder.style {
            st.prepare(p, &self.tokens, &self.mean_token, batch, n, &mut self.dec_seq);
        }
        reuse(&mut self.b.attn, batch * n);
        self.target.clear();
        self.target.extend_from_slice(target);
        self.noise.clear();
        self.noise.extend_from_slice(noise);
        reuse(&mut self.t_lat, batch * e);
        sm.target_enc.forward(p, target, batch, &mut self.t_lat, &mut self.tenc);
        // Warm-up on the GT context (frames 1..ctx-2), LSTM only.
        self.h.fill(0.0);
        self.c.fill(0.0);
        for k in 0..cfg.warmup() {
            let frame = 1 + k;
            self.state.copy_from_slice(&context[frame * batch * s..(frame + 1) * batch * s]);
            self.phase.copy_from_slice(&context_phases[frame * batch * p2..(frame + 1) * batch * p2]);
            self.recurrent(sm.tta(len, frame));
        }
        self.state.copy_from_slice(&context[(ctx - 1) * batch * s..ctx * batch * s]);
        self.phase.copy_from_slice(&context_phases[(ctx - 1) * batch * p2..ctx * batch * p2]);
    }

    fn size_buffers(&mut self) {
        let rt = self.rt;
        let cfg = &rt.sampler.config;
        let bsz = self.batch;
        let (s, e1, e, d, hd) = (cfg.state_dim, cfg.enc_hidden, cfg.enc_out, cfg.style_width, cfg.lstm_hidden);
        let pch = cfg.phase_channels();
        let od = cfg.head_dim();
        let di = hd + 2 * pch + 2 * e;
        let moe = &*rt.moe;
        let (kx, mh, zd) = (moe.experts, moe.hidden, moe.z_dim);
        let gmax = rt.gate.iter().map(|g| g.out).max().unwrap_or(0);
        let b = &mut self.b;
        for (v, n) in [
            (&mut self.state, s),
            (&mut self.phase, 2 * pch),
            (&mut self.h, hd),
            (&mut self.c, hd),
            (&mut b.offset, cfg.offset_dim()),
            (&mut b.enc_h, e1),
            (&mut b.s_lat, e),
            (&mut b.o_lat, e),
            (&mut b.embed_pre, d),
            (&mut b.emb, d),
            (&mut b.sa, d),
            (&mut b.sb, d),
            (&mut b.sc, d),
            (&mut b.xhat, d),
            (&mut b.q, d),
            (&mut b.ctx, d),
            (&mut b.lstm_in, d + 2 * e),
            (&mut b.gates, 4 * hd),
            (&mut b.gtmp, 4 * hd),
            (&mut b.dec_in, di),
            (&mut b.v1, rt.dec_l1.out),
            (&mut b.u2, rt.dec_l2.out),
            (&mut b.v2, rt.dec_l2.out),
            (&mut b.v3, rt.dec_l3.as_ref().map_or(0, |l| l.out)),
            (&mut b.head, od),
            (&mut b.phase_next, 2 * pch),
            (&mut b.hip, HIP_NEXT_DIM),
            (&mut b.z, cfg.z_dim),
            (&mut b.gate_in, moe.phase_dim + zd),
            (&mut b.ga, gmax),
            (&mut b.gb, gmax),
            (&mut b.omega, kx),
            (&mut b.x1, rt.pose.cond_dim() + zd),
            (&mut b.h1, mh),
            (&mut b.x2, mh + zd),
            (&mut b.h2, mh),
            (&mut b.out, rt.pose.out_dim()),
            (&mut b.state_next, s),
        ] {
            reuse(v, bsz * n);
        }
        reuse(&mut b.pe_d, d);
        reuse(&mut b.pe_e, e);
        b.h16.resize(hd, 0);
        // Scratch of the layers: the widest input (bf16 copy), the widest expert stack, the widest output.
        let widest_in = [
            rt.state_enc.l1.inp,
            rt.offset_enc.l1.inp,
            rt.lstm.input,
            rt.dec_l1.inp,
            rt.dec_head.inp,
            rt.e1.inp,
            rt.e2.inp,
            rt.e3.inp,
            d.max(e1),
        ]
        .into_iter()
        .max()
        .unwrap_or(0);
        self.sc.x16.resize(widest_in.max(gmax).max(rt.gate[0].inp), 0);
        let ko = [&rt.e1, &rt.e2, &rt.e3].iter().map(|x| x.k * x.out).max().unwrap_or(0);
        reuse(&mut self.sc.u, bsz * ko);
        reuse(&mut self.sc.bias, [rt.e1.out, rt.e2.out, rt.e3.out].into_iter().max().unwrap_or(0));
    }

    /// Whether the transition has produced all L frames.
    pub fn done(&self) -> bool {
        self.frame >= self.len
    }

    /// `(B, S)` the current pose state.
    pub fn state(&self) -> &[f32] {
        &self.state
    }

    /// `(B, S)` the current pose state, to change before the next step (the API's root steering moves it):
    /// the next step reads it as its input state, as it reads its own last output.
    pub fn state_mut(&mut self) -> &mut [f32] {
        &mut self.state
    }

    /// `(B, 2P)` the current phase.
    pub fn phase(&self) -> &[f32] {
        &self.phase
    }

    /// `(B, O)` the last step's head (after edits): p̂, Â, F̂, hip, z.
    pub fn last_head(&self) -> &[f32] {
        &self.b.head
    }

    /// Style tokens N of this transition.
    pub fn tokens(&self) -> usize {
        self.n_tokens
    }

    /// One frame: writes the next pose state `(B, S)` into `out_pose` and keeps it, and the new phase, as the
    /// current ones. Steps past L keep going with tta = 0 frames left. Allocates nothing.
    pub fn step(&mut self, edits: &PartEdits, out_pose: &mut [f32]) {
        let rt = self.rt;
        let cfg = &rt.sampler.config;
        assert_eq!(out_pose.len(), self.batch * cfg.state_dim, "runtime step: out_pose is not (B, S)");
        let frame = cfg.context - 1 + self.frame;
        let tta = rt.sampler.tta(self.len, frame).max(0.0);
        self.recurrent(tta);
        self.generate(edits);
        std::mem::swap(&mut self.state, &mut self.b.state_next);
        std::mem::swap(&mut self.phase, &mut self.b.phase_next);
        out_pose.copy_from_slice(&self.state);
        self.frame += 1;
    }

    /// Encoders, style embedding, tta embeddings and the LSTM step: `(h, c)` advance in place.
    fn recurrent(&mut self, tta: f32) {
        let rt = self.rt;
        let cfg = &rt.sampler.config;
        let (bsz, e, d) = (self.batch, cfg.enc_out, cfg.style_width);
        let Self { pair, b, sc, state, target, h, c, embed_seq, noise, t_lat, n_tokens, .. } = self;
        offset_input(&cfg.pace_from, cfg.state_dim, state, target, tta, &mut b.offset);
        let plu = |(alpha, c): (f32, f32)| Act::Plu { alpha, c };
        let se = &rt.state_enc;
        se.l1.run(pair, state, bsz, &mut b.enc_h, plu(se.a1), sc);
        se.l2.run(pair, &b.enc_h, bsz, &mut b.s_lat, plu(se.a2), sc);
        let oe = &rt.offset_enc;
        oe.l1.run(pair, &b.offset, bsz, &mut b.enc_h, plu(oe.a1), sc);
        oe.l2.run(pair, &b.enc_h, bsz, &mut b.o_lat, plu(oe.a2), sc);
        rt.embed_lin.run(pair, &b.s_lat, bsz, &mut b.embed_pre, Act::Identity, sc);
        let emb = std::mem::take(&mut b.emb);
        let mut emb = emb;
        style_frame(&rt.embed_style, embed_seq, pair, b, sc, bsz, d, *n_tokens, Which::Embed, &mut emb);
        b.emb = emb;
        rt.pe_style.embed(tta, &mut b.pe_d);
        rt.pe_enc.embed(tta, &mut b.pe_e);
        let lambda = rt.ramp.weight(tta);
        let li = d + 2 * e;
        for r in 0..bsz {
            let row = &mut b.lstm_in[r * li..(r + 1) * li];
            for j in 0..d {
                row[j] = b.emb[r * d + j] + b.pe_d[j];
            }
            for j in 0..e {
                row[d + j] = b.o_lat[r * e + j] + b.pe_e[j] + lambda * noise[r * 2 * e + j];
                row[d + e + j] = t_lat[r * e + j] + b.pe_e[j] + lambda * noise[r * 2 * e + e + j];
            }
        }
        rt.lstm.run(pair, &b.lstm_in, bsz, h, c, &mut b.gates, &mut b.gtmp, &mut b.h16, sc);
    }

    /// Phase decoder, edits, phase update, hip and z, then the BPMoE step into `b.state_next`.
    fn generate(&mut self, edits: &PartEdits) {
        let rt = self.rt;
        let cfg = &rt.sampler.config;
        let (bsz, s, e, d, hd) = (self.batch, cfg.state_dim, cfg.enc_out, cfg.style_width, cfg.lstm_hidden);
        let pch = cfg.phase_channels();
        let od = cfg.head_dim();
        let Self { pair, b, sc, state, phase, h, dec_seq, n_tokens, .. } = self;
        let di = hd + 2 * pch + 2 * e;
        let li = d + 2 * e;
        for r in 0..bsz {
            let row = &mut b.dec_in[r * di..(r + 1) * di];
            row[..hd].copy_from_slice(&h[r * hd..(r + 1) * hd]);
            row[hd..hd + 2 * pch].copy_from_slice(&phase[r * 2 * pch..(r + 1) * 2 * pch]);
            row[hd + 2 * pch..].copy_from_slice(&b.lstm_in[r * li + d..(r + 1) * li]);
        }
        rt.dec_l1.run(pair, &b.dec_in, bsz, &mut b.v1, Act::Elu, sc);
        let mut head = std::mem::take(&mut b.head);
        match (&rt.dec_style, &rt.dec_l3, rt.sampler.decoder.kind) {
            (Some(sw), Some(l3), PhaseDecoderKind::Rsmt) => {
                rt.dec_l2.run(pair, &b.v1, bsz, &mut b.u2, Act::Identity, sc);
                let mut v2 = std::mem::take(&mut b.v2);
                // The decoder's style block reads its input from `b.sc` (free between style blocks).
                b.sc.copy_from_slice(&b.u2);
                style_frame(sw, dec_seq, pair, b, sc, bsz, d, *n_tokens, Which::Decoder, &mut v2);
                l3.run(pair, &v2, bsz, &mut b.v3, Act::Elu, sc);
                b.v2 = v2;
                rt.dec_head.run(pair, &b.v3, bsz, &mut head, Act::Identity, sc);
            }
            _ => {
                rt.dec_l2.run(pair, &b.v1, bsz, &mut b.u2, Act::Elu, sc);
                rt.dec_head.run(pair, &b.u2, bsz, &mut head, Act::Identity, sc);
            }
        }
        // Edits (p̂ pairs and Â by the part's amplitude scale, F̂ by its frequency scale).
        let parts = cfg.part_channels.len();
        let scale = |v: &[f32], r: usize, part: usize| -> f32 {
            if v.is_empty() {
                1.0
            } else if v.len() == parts {
                v[part]
            } else {
                v[r * parts + part]
            }
        };
        for (name, v) in [("amp_scale", &edits.amp_scale), ("freq_scale", &edits.freq_scale)] {
            assert!(
                v.is_empty() || v.len() == parts || v.len() == bsz * parts,
                "PartEdits: {name} has {} entries, expected 0, parts={parts} or B*parts={}",
                v.len(),
                bsz * parts
            );
        }
        for r in 0..bsz {
            let row = &mut head[r * od..(r + 1) * od];
            for j in 0..pch {
                let part = rt.channel_part[j];
                let (a, f) = (scale(&edits.amp_scale, r, part), scale(&edits.freq_scale, r, part));
                row[2 * j] *= a;
                row[2 * j + 1] *= a;
                row[2 * pch + j] *= a;
                let raw = row[3 * pch + j];
                row[3 * pch + j] *= f;
                let edited = row[3 * pch + j];
                advance_predicted_phase(&mut row[2 * j..2 * j + 2], raw, edited, cfg.dt);
            }
        }
        for r in 0..bsz {
            let row = &head[r * od..(r + 1) * od];
            phase_update_forward(
                &phase[r * 2 * pch..(r + 1) * 2 * pch],
                &row[..2 * pch],
                &row[2 * pch..3 * pch],
                &row[3 * pch..4 * pch],
                cfg.dt,
                &mut b.phase_next[r * 2 * pch..(r + 1) * 2 * pch],
            );
        }
        let mut start = 0;
        for (part, &m) in cfg.part_channels.iter().enumerate() {
            if let Some(Some(ov)) = edits.phase_override.get(part) {
                assert_eq!(
                    ov.len(),
                    bsz * 2 * m,
                    "PartEdits: phase override of part {part} is not (B={bsz}, 2m={})",
                    2 * m
                );
                for r in 0..bsz {
                    b.phase_next[r * 2 * pch + 2 * start..r * 2 * pch + 2 * start + 2 * m]
                        .copy_from_slice(&ov[r * 2 * m..(r + 1) * 2 * m]);
                }
            }
            start += m;
        }
        let hip_rot = rt.pose.hip_rot();
        let (hip0, zd) = (4 * pch, cfg.z_dim);
        for r in 0..bsz {
            let row = &head[r * od..(r + 1) * od];
            let hip = &mut b.hip[r * HIP_NEXT_DIM..(r + 1) * HIP_NEXT_DIM];
            hip.copy_from_slice(&row[hip0..hip0 + HIP_NEXT_DIM]);
            for (q, i) in hip_rot.clone().enumerate() {
                hip[3 + q] += state[r * s + i];
            }
            b.z[r * zd..(r + 1) * zd].copy_from_slice(&row[hip0 + HIP_NEXT_DIM..hip0 + HIP_NEXT_DIM + zd]);
        }
        b.head = head;
        moe_step(rt, pair, b, sc, state, bsz);
    }
}

/// Which style block's input buffer `style_frame` reads.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Which {
    /// The embedding block reads `b.embed_pre`.
    Embed,
    /// The decoder block reads the copy of `u2` placed in `b.sc`.
    Decoder,
}

/// A style block on one frame: `y = ELU(ATN(ELU(AdaIN(x; γ, β))))` with `x` = `b.embed_pre` (embedding block)
/// or `b.sc` (decoder block), as `StyleBlock::frame_forward` computes it.
#[allow(clippy::too_many_arguments)]
fn style_frame(
    sw: &StyleW, seq: &StyleSeqCache, pair: &Pair, b: &mut Bufs, sc: &mut Scratch, bsz: usize, d: usize, n: usize,
    which: Which, y: &mut [f32],
) {
    {
        let x: &[f32] = if which == Which::Embed { &b.embed_pre } else { &b.sc };
        adain_forward(x, &seq.film, d, &mut b.sa, &mut b.adain);
    }
    kv::elu_fwd(&b.sa, &mut b.sb);
    // Attention over the tokens: x̂ = norm(x), q = f(x̂), a = softmax(G q / sqrt D), ctx = Hᵀ a, k(ctx) + x.
    row_norm_forward(&b.sb, d, &mut b.xhat, &mut b.norm);
    sw.f.run(pair, &b.xhat, bsz, &mut b.q, Act::Identity, sc);
    let scale = 1.0 / (d as f32).sqrt();
    let (keys, values) = (&seq.atn.keys, &seq.atn.values);
    let parts = if bsz >= 2 { pair.threads() } else { 1 };
    let (ap, cp) = (SendPtr::new(&mut b.attn), SendPtr::new(&mut b.ctx));
    let q = &b.q;
    pair.run(parts, &|t| {
        for bi in split_aligned(bsz, parts, 1, t) {
            // Sample bi's rows of attn and ctx belong to this part only.
            let (a, c) = unsafe { (ap.slice(bi * n, n), cp.slice(bi * d, d)) };
            let qb = &q[bi * d..(bi + 1) * d];
            // Two matrix-vector products over the sample's (N, D) keys and values (one pass over each, instead
            // of N dot and N axpy calls): a = scale K_b q_b, then ctx = a V_b.
            let (kb, vb) = (&keys[bi * n * d..(bi + 1) * n * d], &values[bi * n * d..(bi + 1) * n * d]);
            sgemm(Par::Seq, Trans::N, Trans::T, 1, n, d, scale, qb, d, kb, d, 0.0, a, n);
            kv::softmax_rows(a, n);
            sgemm(Par::Seq, Trans::N, Trans::N, 1, d, n, 1.0, a, n, vb, d, 0.0, c, d);
        }
    });
    // `b.sc` (the decoder block's input) was consumed by AdaIN above: it takes the output projection.
    let mut out = std::mem::take(&mut b.sc);
    sw.k.run(pair, &b.ctx, bsz, &mut out, Act::Identity, sc);
    kv::axpy(1.0, &b.sb, &mut out);
    kv::elu_fwd(&out, y);
    b.sc = out;
}

/// The BPMoE decoder's step (`MoeDecoder::forward_step` without the FK positions) into `b.state_next`.
fn moe_step(rt: &Runtime, pair: &Pair, b: &mut Bufs, sc: &mut Scratch, state: &[f32], bsz: usize) {
    let (moe, layout, mp) = (&*rt.moe, &*rt.pose, &*rt.moe_params);
    let (s, zd, pd, kx) = (layout.state_dim(), moe.z_dim, moe.phase_dim, moe.experts);
    let (c, o, h) = (layout.cond_dim(), layout.out_dim(), moe.hidden);
    // 1. gate
    for r in 0..bsz {
        let g = &mut b.gate_in[r * (pd + zd)..(r + 1) * (pd + zd)];
        g[..pd].copy_from_slice(&b.phase_next[r * pd..(r + 1) * pd]);
        g[pd..].copy_from_slice(&b.z[r * zd..(r + 1) * zd]);
    }
    let nl = rt.gate.len();
    let (mut ga, mut gb) = (std::mem::take(&mut b.ga), std::mem::take(&mut b.gb));
    for (l, layer) in rt.gate.iter().enumerate() {
        let last = l + 1 == nl;
        let act = if last { Act::Identity } else { Act::Elu };
        let input: &[f32] = if l == 0 { &b.gate_in } else { &ga[..bsz * rt.gate[l - 1].out] };
        layer.run(pair, input, bsz, &mut gb[..bsz * layer.out], act, sc);
        std::mem::swap(&mut ga, &mut gb);
    }
    softmax_infer(&ga[..bsz * kx], kx, &mut b.omega);
    (b.ga, b.gb) = (ga, gb);
    // 2. condition (z-scored), z appended
    let (mean, std) = (mp.value(moe.norm.mean), mp.value(moe.norm.std));
    for r in 0..bsz {
        condition_row(
            layout,
            (mean, std),
            &state[r * s..(r + 1) * s],
            &b.hip[r * HIP_NEXT_DIM..(r + 1) * HIP_NEXT_DIM],
            &b.z[r * zd..(r + 1) * zd],
            &mut b.x1[r * (c + zd)..(r + 1) * (c + zd)],
        );
    }
    // 3. experts
    rt.e1.run(pair, &b.x1, &b.omega, bsz, &mut b.h1, Act::Elu, sc);
    for r in 0..bsz {
        b.x2[r * (h + zd)..r * (h + zd) + h].copy_from_slice(&b.h1[r * h..(r + 1) * h]);
        b.x2[r * (h + zd) + h..(r + 1) * (h + zd)].copy_from_slice(&b.z[r * zd..(r + 1) * zd]);
    }
    rt.e2.run(pair, &b.x2, &b.omega, bsz, &mut b.h2, Act::Elu, sc);
    rt.e3.run(pair, &b.h2, &b.omega, bsz, &mut b.out, Act::Identity, sc);
    // 4. residual update
    let out_std = mp.value(moe.norm.out_std);
    for r in 0..bsz {
        residual_update_row(
            layout,
            out_std,
            &state[r * s..(r + 1) * s],
            &b.hip[r * HIP_NEXT_DIM..(r + 1) * HIP_NEXT_DIM],
            &b.out[r * o..(r + 1) * o],
            &mut b.state_next[r * s..(r + 1) * s],
        );
    }
}
