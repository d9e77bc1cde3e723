//! Gradient-check cases of the sampler at tiny width: style CNN, encoder, style embedding (AdaIN + ATN over
//! two frames, so the sequence accumulators are exercised), phase decoder (both kinds), the phase update, and
//! several-step rollouts through the LSTM, the phase update and a frozen next-pose decoder, with and without
//! the loss. Harness defaults unless a case says why (PLU kinks inside chains: `kink_tol`, as in
//! `check::cases_core`).

use super::blocks::{Encoder, EncoderCache, StyleBlock, StyleFrameCache, StyleSeqCache};
use super::decoder::{StandInCache, StandInDecoder, StateLayout};
use super::phase_update::{phase_update_backward, phase_update_forward};
use super::*;
use crate::check::gradcheck::{gradcheck_fns, FnBackward, FnForward, Report, Spec};
use crate::check::Case;
use crate::models::style::{StyleCache, StyleEncoder, StyleInput};

/// Runs the harness on the shared state-and-functions problem (`check::gradcheck::gradcheck_fns`).
#[allow(clippy::too_many_arguments)]
fn check<S>(
    name: &str, names: &[&str], state: S, params: &mut Params, inputs: Vec<Vec<f32>>, spec: &Spec, fwd: FnForward<S>,
    bwd: FnBackward<S>,
) -> Report {
    gradcheck_fns(name, names, state, params, inputs, spec, fwd, bwd)
}

fn randn(rng: &mut Rng, n: usize, scale: f32) -> Vec<f32> {
    (0..n).map(|_| scale * rng.normal()).collect()
}

/// Inside chains with PLU (or ReLU) a step can straddle a kink; the one-sided slopes then differ by far more
/// than 5% (PLU: 10x), while at smooth points they differ by O(h).
fn chain_spec() -> Spec {
    Spec { kink_tol: Some(0.05), ..Spec::default() }
}

// ---------------------------------------------------------------- style CNN

struct StyleState {
    enc: StyleEncoder,
    cache: StyleCache,
    batch: usize,
    t: usize,
}

fn style_fwd(s: &mut StyleState, p: &Params, x: &[Vec<f32>]) -> Vec<f32> {
    let n = s.enc.tokens(s.t);
    let mut y = vec![0.0; s.batch * n * s.enc.width];
    s.enc.forward(p, &x[0], s.batch, s.t, &mut y, &mut s.cache, Mode::Train);
    y
}

fn style_bwd(s: &mut StyleState, p: &Params, g: &mut Grads, _x: &[Vec<f32>], dy: &[f32], dx: &mut [Vec<f32>]) {
    s.enc.backward(p, g, &mut s.cache, dy, &mut dx[0]);
}

fn case_style_encoder() -> Report {
    let (b, c, w, t) = (2, 3, 4, 11);
    let mut rng = Rng::new(501);
    let mut p = Params::new();
    let enc = StyleEncoder::new(&mut p, "style", StyleInput::Phase, c, w, &mut rng);
    let x = randn(&mut rng, b * c * t, 1.0);
    let st = StyleState { enc, cache: StyleCache::default(), batch: b, t };
    // The CNN is piecewise linear (conv + ReLU): central differences are exact away from kinks, and a bias
    // moves all B x T positions of its channel at once, so a 1e-3 step straddles a kink often enough to bend
    // the slope by ~1% without the 5% kink test seeing it. A 1e-4 step (roundoff here ~1e-6 relative: a small
    // output) makes straddling 10x rarer.
    let spec = Spec { eps: 1e-4, ..chain_spec() };
    check("sampler_style_encoder", &["x"], st, &mut p, vec![x], &spec, style_fwd, style_bwd)
}

// ---------------------------------------------------------------- encoder

struct EncState {
    enc: Encoder,
    cache: EncoderCache,
    batch: usize,
}

fn enc_fwd(s: &mut EncState, p: &Params, x: &[Vec<f32>]) -> Vec<f32> {
    let mut y = vec![0.0; s.batch * s.enc.out_dim()];
    s.enc.forward(p, &x[0], s.batch, &mut y, &mut s.cache);
    y
}

fn enc_bwd(s: &mut EncState, p: &Params, g: &mut Grads, _x: &[Vec<f32>], dy: &[f32], dx: &mut [Vec<f32>]) {
    s.enc.backward(p, g, &mut s.cache, dy, &mut dx[0]);
}

/// Inputs of scale 2 put the pre-activations on all three PLU pieces.
fn case_encoder() -> Report {
    let (b, i, h, o) = (3, 5, 6, 4);
    let mut rng = Rng::new(502);
    let mut p = Params::new();
    let enc = Encoder::new(&mut p, "enc", i, h, o, &mut rng);
    let x = randn(&mut rng, b * i, 2.0);
    let st = EncState { enc, cache: EncoderCache::default(), batch: b };
    check("sampler_encoder_plu", &["x"], st, &mut p, vec![x], &chain_spec(), enc_fwd, enc_bwd)
}

// ---------------------------------------------------------------- style embedding (Linear -> AdaIN -> ELU -> ATN -> ELU)

struct EmbedState {
    lin: Linear,
    block: StyleBlock,
    seq: StyleSeqCache,
    lc: [LinearCache; 2],
    fc: [StyleFrameCache; 2],
    pre: [Vec<f32>; 2],
    batch: usize,
    n: usize,
}

fn mean_tokens(t: &[f32], b: usize, n: usize, d: usize) -> Vec<f32> {
    let mut m = vec![0.0; b * d];
    for r in 0..b {
        for k in 0..n {
            for j in 0..d {
                m[r * d + j] += t[(r * n + k) * d + j] / n as f32;
            }
        }
    }
    m
}

/// Inputs: tokens `(B, N, D)` and two frames `x (2, B, E)`; output both frames' embeddings.
fn embed_fwd(s: &mut EmbedState, p: &Params, x: &[Vec<f32>]) -> Vec<f32> {
    let (b, d, n) = (s.batch, s.block.d, s.n);
    let e = s.lin.in_dim;
    let mean = mean_tokens(&x[0], b, n, d);
    s.block.prepare(p, &x[0], &mean, b, n, &mut s.seq);
    let mut out = Vec::new();
    for f in 0..2 {
        s.pre[f] = vec![0.0; b * d];
        s.lin.forward(p, &x[1][f * b * e..(f + 1) * b * e], b, &mut s.pre[f], &mut s.lc[f], Mode::Train);
        let mut y = vec![0.0; b * d];
        s.block.frame_forward(p, &s.seq, &s.pre[f], b, &mut y, &mut s.fc[f]);
        out.extend_from_slice(&y);
    }
    out
}

fn embed_bwd(s: &mut EmbedState, p: &Params, g: &mut Grads, _x: &[Vec<f32>], dy: &[f32], dx: &mut [Vec<f32>]) {
    let (b, d) = (s.batch, s.block.d);
    let e = s.lin.in_dim;
    for f in (0..2).rev() {
        let mut dpre = vec![0.0; b * d];
        s.block.frame_backward(p, g, &mut s.seq, &mut s.fc[f], &dy[f * b * d..(f + 1) * b * d], &mut dpre);
        s.lin.backward(p, g, &s.lc[f], &dpre, &mut dx[1][f * b * e..(f + 1) * b * e]);
    }
    s.block.seq_backward(p, g, &mut s.seq, &mut dx[0]);
}

fn case_style_embed() -> Report {
    let (b, n, d, e) = (2, 3, 4, 3);
    let mut rng = Rng::new(503);
    let mut p = Params::new();
    let lin = Linear::new(&mut p, "embed.lin", e, d, &mut rng);
    let block = StyleBlock::new(&mut p, "embed.style", d, &mut rng);
    let inputs = vec![randn(&mut rng, b * n * d, 1.0), randn(&mut rng, 2 * b * e, 1.0)];
    let st = EmbedState {
        lin,
        block,
        seq: StyleSeqCache::default(),
        lc: Default::default(),
        fc: Default::default(),
        pre: Default::default(),
        batch: b,
        n,
    };
    check("sampler_style_embed_adain_atn", &["tokens", "x"], st, &mut p, inputs, &Spec::default(), embed_fwd, embed_bwd)
}

// ---------------------------------------------------------------- phase update

fn update_fwd(s: &mut (usize, f32), _p: &Params, x: &[Vec<f32>]) -> Vec<f32> {
    let (rows, dt) = *s;
    let ch = x[2].len() / rows;
    let mut out = vec![0.0; rows * 2 * ch];
    for r in 0..rows {
        let (a, b2) = (r * ch..(r + 1) * ch, r * 2 * ch..(r + 1) * 2 * ch);
        phase_update_forward(&x[0][b2.clone()], &x[1][b2.clone()], &x[2][a.clone()], &x[3][a], dt, &mut out[b2]);
    }
    out
}

fn update_bwd(s: &mut (usize, f32), _p: &Params, _g: &mut Grads, x: &[Vec<f32>], dy: &[f32], dx: &mut [Vec<f32>]) {
    let (rows, dt) = *s;
    let ch = x[2].len() / rows;
    let [d0, d1, d2, d3] = dx else { panic!("four inputs") };
    for r in 0..rows {
        let (a, b2) = (r * ch..(r + 1) * ch, r * 2 * ch..(r + 1) * 2 * ch);
        phase_update_backward(
            &x[0][b2.clone()],
            &x[1][b2.clone()],
            &x[2][a.clone()],
            &x[3][a.clone()],
            dt,
            &dy[b2.clone()],
            &mut d0[b2.clone()],
            &mut d1[b2],
            &mut d2[a.clone()],
            &mut d3[a],
        );
    }
}

/// Amplitudes drawn away from 0 (|Â| has a kink at 0: the rotated phase passes through the origin).
fn case_phase_update() -> Report {
    let (rows, ch) = (3, 4);
    let mut rng = Rng::new(504);
    let amp: Vec<f32> =
        (0..rows * ch).map(|_| rng.range(0.3, 2.0) * if rng.uniform() < 0.3 { -1.0 } else { 1.0 }).collect();
    let inputs = vec![
        randn(&mut rng, rows * 2 * ch, 1.0),
        randn(&mut rng, rows * 2 * ch, 1.0),
        amp,
        randn(&mut rng, rows * ch, 2.0),
    ];
    let mut p = Params::new();
    check(
        "sampler_phase_update",
        &["theta", "phat", "amp", "freq"],
        (rows, 1.0 / 30.0),
        &mut p,
        inputs,
        &Spec::default(),
        update_fwd,
        update_bwd,
    )
}

// ---------------------------------------------------------------- phase decoder and rollouts (a tiny sampler)

/// A tiny state layout: positions 0..6, a foot velocity triple at 6..9, the hip 6D rotation 9..15 (also
/// the only rotation block).
pub fn tiny_layout() -> StateLayout {
    StateLayout { state_dim: 15, pos: vec![0..6], rot: vec![9..15], hip_rot: 9..15, hip_pos: 3..6, foot_vel: vec![6] }
}

/// A tiny sampler with a frozen stand-in decoder, and a random transition (batch 2, L frames).
pub struct TinyWorld {
    pub sampler: Sampler,
    pub p: Params,
    pub dec: StandInDecoder,
    pub pd: Params,
    pub batch: usize,
    pub len: usize,
    pub states: Vec<f32>,
    pub phases: Vec<f32>,
    pub amps: Vec<f32>,
    pub freqs: Vec<f32>,
    pub style: Vec<f32>,
    pub style_frames: usize,
    pub noise: Vec<f32>,
}

impl TinyWorld {
    pub fn new(kind: PhaseDecoderKind, len: usize, seed: u64) -> Self {
        Self::with_pace(kind, len, seed, Vec::new())
    }

    /// [`TinyWorld::new`] with the offset encoder's pace input on the given state entries.
    pub fn with_pace(kind: PhaseDecoderKind, len: usize, seed: u64, pace_from: Vec<usize>) -> Self {
        let layout = tiny_layout();
        let parts = [1usize, 2];
        let mut cfg = SamplerConfig::tiny(layout.state_dim, &parts, 2, 1.0 / 30.0);
        cfg.decoder = kind;
        cfg.pace_from = pace_from;
        let mut rng = Rng::new(seed);
        let mut p = Params::new();
        let sampler = Sampler::new(&mut p, cfg.clone(), &mut rng);
        let mut pd = Params::new();
        let dec =
            StandInDecoder::new(&mut pd, "standin", layout.clone(), 2 * cfg.phase_channels(), cfg.z_dim, 5, &mut rng);
        pd.set_trainable_prefix("standin.", false);
        let batch = 2;
        let t = cfg.context + len;
        let pch = cfg.phase_channels();
        let states = randn(&mut rng, t * batch * layout.state_dim, 0.5);
        let phases = randn(&mut rng, t * batch * 2 * pch, 1.0);
        let amps = randn(&mut rng, t * batch * pch, 1.0);
        let freqs = randn(&mut rng, t * batch * pch, 1.0);
        let style_frames = 12;
        let style = randn(&mut rng, batch * cfg.style_channels * style_frames, 1.0);
        let noise = sampler.draw_noise(batch, &mut rng);
        TinyWorld { sampler, p, dec, pd, batch, len, states, phases, amps, freqs, style, style_frames, noise }
    }

    pub fn transition(&self) -> Transition<'_> {
        Transition {
            batch: self.batch,
            len: self.len,
            states: &self.states,
            phases: &self.phases,
            style: &self.style,
            style_frames: self.style_frames,
            noise: &self.noise,
        }
    }
}

struct RolloutState {
    world: TinyWorld,
    seq: SeqCache<StandInCache>,
    with_loss: bool,
    dout: Vec<StepGrads>,
}

fn rollout_fwd(s: &mut RolloutState, p: &Params, _x: &[Vec<f32>]) -> Vec<f32> {
    let w = &s.world;
    let tr = w.transition();
    w.sampler.rollout_forward(p, &w.dec, &w.pd, &tr, &mut s.seq);
    if s.with_loss {
        let gt = PhaseTargets { amps: &w.amps, freqs: &w.freqs };
        // The extra hip-rotation, root-path, hip-turn, first-frame and last-frame root L1s on (off by
        // default) so the check covers them too.
        let weights = LossWeights {
            hip_rot: 0.5,
            root_pos: 0.7,
            hip_turn: 0.6,
            first_frame: 0.8,
            last_root: 0.9,
            ..LossWeights::default()
        };
        let lp = rollout_loss(&w.sampler.config, &w.dec.layout, &weights, &tr, &gt, &s.seq, &mut s.dout);
        return vec![lp.total() as f32];
    }
    let wu = w.sampler.config.warmup();
    let mut out = Vec::new();
    for j in 0..w.len {
        let st = &s.seq.steps[wu + j];
        out.extend_from_slice(&st.state_next);
        out.extend_from_slice(&st.phase_next);
        out.extend_from_slice(&st.head);
    }
    out
}

fn rollout_bwd(s: &mut RolloutState, p: &Params, g: &mut Grads, _x: &[Vec<f32>], dy: &[f32], _dx: &mut [Vec<f32>]) {
    let w = &s.world;
    let cfg = &w.sampler.config;
    let (b, sd, p2, od) = (w.batch, cfg.state_dim, 2 * cfg.phase_channels(), cfg.head_dim());
    if s.with_loss {
        for gs in s.dout.iter_mut() {
            for v in [&mut gs.state_next, &mut gs.phase_next, &mut gs.head] {
                v.iter_mut().for_each(|x| *x *= dy[0]);
            }
        }
    } else {
        s.dout.clear();
        let mut o = 0;
        for _ in 0..w.len {
            let mut gs = StepGrads::default();
            gs.state_next.extend_from_slice(&dy[o..o + b * sd]);
            o += b * sd;
            gs.phase_next.extend_from_slice(&dy[o..o + b * p2]);
            o += b * p2;
            gs.head.extend_from_slice(&dy[o..o + b * od]);
            o += b * od;
            s.dout.push(gs);
        }
    }
    let mut gd = w.pd.new_grads();
    w.sampler.rollout_backward(p, g, &w.dec, &w.pd, &mut gd, &mut s.seq, &s.dout);
}

/// The style CNN's biases are skipped here: each moves every token of its channel through a ReLU at once, so a
/// step straddling one of the 2 x 4 kinks bends the slope by up to 1/8 -- under the 5% kink test on a slope that
/// sums many paths. They are checked on their own, at a smaller step, by `sampler_style_encoder`; their weights
/// (one kink per element path) are checked here.
fn skip_style_bias(slot: &str, _i: usize, _v: f32) -> bool {
    slot.starts_with("sampler.style_encoder.") && slot.ends_with(".b")
}

/// Tolerances of the rollouts: the projected output sums ~350 values produced through 9-12 recurrent steps in
/// f32, and the measured noise of the central difference is ~1e-3 absolute (not 1e-4 as for one layer), so
/// `atol = 3e-3`; every relative error of a real bug is still O(1). The loss case is a scalar of L1 terms (the
/// sign kinks) on top of the ReLU ones, so it also drops straddling elements (`kink_tol`, 5%).
fn rollout_case(name: &str, kind: PhaseDecoderKind, len: usize, with_loss: bool) -> Report {
    let base = if with_loss { chain_spec() } else { Spec::default() };
    let spec = Spec { skip: Some(skip_style_bias), atol: 3e-3, ..base };
    let mut world = TinyWorld::new(kind, len, 505);
    let mut p = std::mem::take(&mut world.p);
    let st = RolloutState { world, seq: SeqCache::default(), with_loss, dout: Vec::new() };
    check(name, &[], st, &mut p, Vec::new(), &spec, rollout_fwd, rollout_bwd)
}

/// The RSMT phase decoder alone is covered by the rollout (its only caller); this case isolates it: one
/// generation step (L = 1) with no warm-up influence on the checked output other than through h.
fn case_phase_decoder_rsmt() -> Report {
    rollout_case("sampler_phase_decoder_step_rsmt", PhaseDecoderKind::Rsmt, 1, false)
}

fn case_rollout_rsmt() -> Report {
    rollout_case("sampler_rollout_rsmt", PhaseDecoderKind::Rsmt, 4, false)
}

fn case_rollout_paper() -> Report {
    rollout_case("sampler_rollout_paper_decoder", PhaseDecoderKind::Paper, 3, false)
}

/// The pace input (the hip's ground-plane offset over the frames left) on the tiny layout's hip position
/// x and z: the generated states reach the offset encoder through it too, divided by tta = 4, 3, 2, 1.
/// The style CNN is left out: the pace input changes every activation downstream of it, and on this world a
/// step of conv2's central difference straddles one of its ReLU kinks (slope 0.12 analytic against 0.06
/// numeric on 2 of 48 elements); it is checked by `sampler_rollout_rsmt` and `sampler_style_encoder`, and
/// does not touch the offset path.
fn case_rollout_pace() -> Report {
    let hip = tiny_layout().hip_pos;
    let mut world = TinyWorld::with_pace(PhaseDecoderKind::Rsmt, 4, 505, vec![hip.start, hip.start + 2]);
    let mut p = std::mem::take(&mut world.p);
    let spec = Spec { skip: Some(skip_style_encoder), atol: 3e-3, ..Spec::default() };
    let st = RolloutState { world, seq: SeqCache::default(), with_loss: false, dout: Vec::new() };
    check("sampler_rollout_pace", &[], st, &mut p, Vec::new(), &spec, rollout_fwd, rollout_bwd)
}

fn skip_style_encoder(slot: &str, _i: usize, _v: f32) -> bool {
    slot.starts_with("sampler.style_encoder.")
}

/// The loss's gradient (L1 signs, MSE, foot contact) through the whole rollout; the output is the scalar loss.
fn case_rollout_loss() -> Report {
    rollout_case("sampler_rollout_loss", PhaseDecoderKind::Rsmt, 3, true)
}

// ---------------------------------------------------------------- rollout through the real (frozen) BPMoE decoder

struct MoeRolloutState {
    sampler: Sampler,
    moe: crate::models::moe::Moe,
    pd: Params,
    pose: crate::models::moe::PoseLayout,
    states: Vec<f32>,
    phases: Vec<f32>,
    style: Vec<f32>,
    noise: Vec<f32>,
    batch: usize,
    len: usize,
    seq: SeqCache<crate::models::moe::MoeStepCache>,
}

impl MoeRolloutState {
    fn tr(&self) -> Transition<'_> {
        Transition {
            batch: self.batch,
            len: self.len,
            states: &self.states,
            phases: &self.phases,
            style: &self.style,
            style_frames: 12,
            noise: &self.noise,
        }
    }
}

fn moe_fwd(s: &mut MoeRolloutState, p: &Params, _x: &[Vec<f32>]) -> Vec<f32> {
    let dec = super::moe_step::MoeStep::new(&s.moe.decoder, &s.pose);
    let mut seq = std::mem::take(&mut s.seq);
    s.sampler.rollout_forward(p, &dec, &s.pd, &s.tr(), &mut seq);
    let wu = s.sampler.config.warmup();
    let mut out = Vec::new();
    for j in 0..s.len {
        out.extend_from_slice(&seq.steps[wu + j].state_next);
        out.extend_from_slice(&seq.steps[wu + j].phase_next);
    }
    s.seq = seq;
    out
}

fn moe_bwd(s: &mut MoeRolloutState, p: &Params, g: &mut Grads, _x: &[Vec<f32>], dy: &[f32], _dx: &mut [Vec<f32>]) {
    let dec = super::moe_step::MoeStep::new(&s.moe.decoder, &s.pose);
    let (b, sd, p2, od) =
        (s.batch, s.sampler.config.state_dim, 2 * s.sampler.config.phase_channels(), s.sampler.config.head_dim());
    let mut dout = Vec::new();
    let mut o = 0;
    for _ in 0..s.len {
        let gs = StepGrads {
            state_next: dy[o..o + b * sd].to_vec(),
            phase_next: dy[o + b * sd..o + b * (sd + p2)].to_vec(),
            head: vec![0.0; b * od],
        };
        o += b * (sd + p2);
        dout.push(gs);
    }
    let mut gd = s.pd.new_grads();
    let mut seq = std::mem::take(&mut s.seq);
    s.sampler.rollout_backward(p, g, &dec, &s.pd, &mut gd, &mut seq, &dout);
    s.seq = seq;
}

/// Three generated frames through the tiny BPMoE of `models::moe::cases` (frozen: its slots are not
/// trainable, so only the sampler's are checked; the MoE's input gradients carry the chain). The MoE's state
/// is ~5x wider than the stand-in's, and with a 1e-3 step the f32 noise of the projected output measured
/// ~5e-3 absolute on every slot alike (no slot stood out, as a wrong term would); a 3e-3 step cuts it 3x while
/// the truncation error (~h² times the curvature) stays under 1% (at 1e-2 it reached 2% on the largest
/// gradient). `atol = 3e-3` as the other rollouts, and `kink_tol` for the ReLU/PLU kinks a wider step meets.
fn case_rollout_moe() -> Report {
    let mut rng = Rng::new(506);
    let pose = crate::models::moe::cases::tiny_layout(&mut rng);
    let parts = [1usize, 1];
    let pch: usize = parts.iter().sum();
    let mcfg = crate::models::moe::MoeConfig::tiny(2 * pch);
    let mut pd = Params::new();
    let moe = crate::models::moe::Moe::new(&mut pd, &pose, &mcfg, &mut rng);
    for i in 0..pd.slots().len() {
        pd.set_trainable(crate::params::ParamId(i), false);
    }
    let cfg = SamplerConfig::tiny(pose.state_dim(), &parts, mcfg.z_dim, 1.0 / 30.0);
    let mut p = Params::new();
    let sampler = Sampler::new(&mut p, cfg.clone(), &mut rng);
    let (batch, len) = (2, 3);
    let t = cfg.context + len;
    let states = crate::models::moe::cases::random_states(&pose, t * batch, &mut rng);
    let phases = randn(&mut rng, t * batch * 2 * pch, 1.0);
    let style = randn(&mut rng, batch * cfg.style_channels * 12, 1.0);
    let noise = sampler.draw_noise(batch, &mut rng);
    let st =
        MoeRolloutState { sampler, moe, pd, pose, states, phases, style, noise, batch, len, seq: SeqCache::default() };
    let spec = Spec { eps: 3e-3, skip: Some(skip_style_bias), atol: 3e-3, ..chain_spec() };
    check("sampler_rollout_moe", &[], st, &mut p, Vec::new(), &spec, moe_fwd, moe_bwd)
}

pub fn cases() -> Vec<Case> {
    vec![
        Case {
            name: "sampler_style_encoder",
            what: "style CNN k1-k3-k3-k5 valid + ReLU, tokens transposed",
            run: case_style_encoder,
        },
        Case {
            name: "sampler_encoder_plu",
            what: "state/offset/target encoder Linear-PLU-Linear-PLU",
            run: case_encoder,
        },
        Case {
            name: "sampler_style_embed_adain_atn",
            what: "Linear -> AdaIN(mean-token MLP) -> ELU -> ATN -> ELU, two frames",
            run: case_style_embed,
        },
        Case {
            name: "sampler_phase_update",
            what: "rotation by 2pi F dt, slerp/lerp blend with the predicted phase",
            run: case_phase_update,
        },
        Case {
            name: "sampler_phase_decoder_step_rsmt",
            what: "one generation step: LSTM, RSMT phase decoder, update, frozen decoder",
            run: case_phase_decoder_rsmt,
        },
        Case {
            name: "sampler_rollout_rsmt",
            what: "8 warm-up + 4 generated steps through LSTM, phase update, frozen decoder",
            run: case_rollout_rsmt,
        },
        Case {
            name: "sampler_rollout_pace",
            what: "rollout with the offset encoder's pace input (hip offset / frames left)",
            run: case_rollout_pace,
        },
        Case {
            name: "sampler_rollout_paper_decoder",
            what: "rollout with the paper's 2-layer ELU phase decoder",
            run: case_rollout_paper,
        },
        Case {
            name: "sampler_rollout_moe",
            what: "rollout through the frozen BPMoE decoder (gate, experts, FK)",
            run: case_rollout_moe,
        },
        Case {
            name: "sampler_rollout_loss",
            what: "the sampler loss (L1, MSE, foot) through the rollout",
            run: case_rollout_loss,
        },
    ]
}
