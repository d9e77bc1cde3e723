//! BPMoE: the mixture-of-experts next-pose model (RSMT's manifold `StyleVAENet`, the paper's BPMoE;
//! METHOD §4.2 and §6). Stage 1 trains it with its two-frame encoder; stage 2 (the sampler) freezes the decoder.
//!
//! ## One step, `x_{t+1} = x_t + f(z, cond(x_t, hip_{t+1}), phase_{t+1})`
//! Shapes per sample: state `S` ([`PoseLayout`]), hip input 9, `z (Z)`, phase `(P)`.
//! 1. **Gate**: `ω = softmax(MLP([phase_{t+1}, z]))`, MLP `P+Z -> G -> G -> K` with ELU (the gate never sees
//!    the pose).
//! 2. **Condition**: `c = [rel_pos_t, vel_t, hip_vel_{t+1}, rot_t, hip_rot_{t+1}]`, each entry z-scored with the
//!    train statistics held in the buffers `moe.norm.mean/std` (state-shaped; the hip input uses the state's
//!    hip_vel / hip_rot entries). Constant affine maps: `dc/dx = 1/std`.
//! 3. **Experts** (output-blended `nn::expert_linear`, K experts):
//!    `h1 = ELU(E1([c, z]; ω))`, `h2 = ELU(E2([h1, z]; ω))`, `o = E3(h2; ω)`, `o (3 J_p + 6 J)`;
//!    the output is de-scaled by the buffer `moe.norm.out_std`: `v = o_v ⊙ s_v`, `Δr = o_r ⊙ s_r`.
//! 4. **Residual update** with `hv, hr` = the hip input:
//!    `hip_pos' = hip_pos + hv`, `hip_vel' = hv`, `hip_rot' = hr`;
//!    for J_p joint k ≠ root: `vel'_k = v_k`, `rel'_k = rel_k + v_k - hv` (world displacement `v_k`, re-expressed
//!    relative to the moved hip); the root's `rel' = 0`, `vel' = hv`;
//!    for joint j ≠ root: `rot'_j = rot_j + Δr_j`; the root's `rot' = hr`.
//! 5. **FK** ([`crate::nn::fk`]): all joints' positions relative to the hip, `pos (J, 3)`: J_p from `rel'`, J_r
//!    from the parent's position and the parent's predicted global rotation (Gram-Schmidt inside).
//!
//! Backward is the reverse of each line (derivations in the files of the layers used; the residual lines are
//! sums, so their gradients are copies: `d rel_k += d rel'_k`, `d v_k += d rel'_k + d vel'_k`,
//! `d hv += d hip_pos' + d hip_vel' - Σ_k d rel'_k + d vel'_root`, ...), written out in
//! [`MoeDecoder::backward_step`].
//!
//! ## Encoder (training only)
//! `[core_t, core_{t+1}]` (z-scored `[rel_pos, vel, rot]` of two GT frames) `-> H -> H -> H -> 2Z` (ELU), split
//! into `μ, log σ²`; `z = μ + exp(½ log σ²) ⊙ ε` with `ε` supplied by the caller (seeded). Backward:
//! `dμ += dz`, `d logσ² += dz ⊙ ½ exp(½ log σ²) ε`, plus the KL gradients the caller adds.

pub mod cases;
pub mod layout;
pub mod rollout;

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use layout::{position_represented, LayoutError, PoseLayout, HIP_NEXT_DIM};

use crate::kernels::{vec as kv, Par};
use crate::nn::activation::{Act, ActCache};
use crate::nn::expert_linear::{ExpertLinear, ExpertLinearCache};
use crate::nn::fk::{Fk, FkCache};
use crate::nn::linear::{Linear, LinearCache};
use crate::nn::softmax::{softmax_backward, softmax_forward, SoftmaxCache};
use crate::nn::{reuse, Mode};
use crate::params::{Grads, Init, ParamId, Params};
use crate::rng::Rng;

/// Gradient-check cases of this model, included in `models::gradcheck::all_cases()` (and so in `phasewise gradcheck`).
pub fn gradcheck_cases() -> Vec<crate::check::Case> {
    cases::cases()
}

/// Sizes and loss weights. `paper` = RSMT's sizes; `small` trains on a 2-core machine.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MoeConfig {
    pub experts: usize,
    /// Expert layers' width.
    pub hidden: usize,
    pub gate_hidden: usize,
    /// Encoder width.
    pub encoder_hidden: usize,
    pub z_dim: usize,
    /// `2 ×` total phase channels of all parts.
    pub phase_dim: usize,
    pub beta_kl: f32,
    /// Weight of the foot-contact term (after the first epoch).
    pub contact_weight: f32,
}

impl MoeConfig {
    /// METHOD §4.2: 8 experts of width 512, gate 128, encoder 512, z 32, β = 0.001, contact 0.1.
    pub fn paper(phase_dim: usize) -> Self {
        MoeConfig {
            experts: 8,
            hidden: 512,
            gate_hidden: 128,
            encoder_hidden: 512,
            z_dim: 32,
            phase_dim,
            beta_kl: 1e-3,
            contact_weight: 0.1,
        }
    }

    /// Half width for the 2-core machine; everything else as `paper`.
    pub fn small(phase_dim: usize) -> Self {
        MoeConfig { hidden: 256, encoder_hidden: 256, ..Self::paper(phase_dim) }
    }

    /// Tiny sizes for gradient checks and unit tests.
    pub fn tiny(phase_dim: usize) -> Self {
        MoeConfig {
            experts: 3,
            hidden: 6,
            gate_hidden: 5,
            encoder_hidden: 6,
            z_dim: 3,
            phase_dim,
            beta_kl: 1e-3,
            contact_weight: 0.1,
        }
    }

    pub fn by_name(name: &str, phase_dim: usize) -> Option<Self> {
        match name {
            "paper" => Some(Self::paper(phase_dim)),
            "small" => Some(Self::small(phase_dim)),
            "tiny" => Some(Self::tiny(phase_dim)),
            _ => None,
        }
    }
}

// ------------------------------------------------------------------ a Linear-ELU stack

/// `Linear -> ELU -> ... -> Linear` (no activation after the last layer).
#[derive(Clone, Debug)]
pub struct Mlp {
    pub layers: Vec<Linear>,
}

#[derive(Clone, Debug, Default)]
pub struct MlpCache {
    lin: Vec<LinearCache>,
    act: Vec<ActCache>,
    /// Layer outputs (post-activation for hidden layers).
    outs: Vec<Vec<f32>>,
    d_a: Vec<f32>,
    d_b: Vec<f32>,
}

impl Mlp {
    pub fn new(p: &mut Params, name: &str, dims: &[usize], rng: &mut Rng) -> Self {
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, d)| Linear::new(p, &format!("{name}.l{i}"), d[0], d[1], rng))
            .collect();
        Mlp { layers }
    }

    pub fn out_dim(&self) -> usize {
        self.layers.last().map_or(0, |l| l.out_dim)
    }

    /// `y (B, out)` from `x (B, in)`.
    pub fn forward(&self, p: &Params, x: &[f32], batch: usize, y: &mut [f32], cache: &mut MlpCache) {
        let n = self.layers.len();
        cache.lin.resize_with(n, Default::default);
        cache.act.resize_with(n, Default::default);
        cache.outs.resize_with(n, Default::default);
        for (l, layer) in self.layers.iter().enumerate() {
            let (prev, cur) = cache.outs.split_at_mut(l);
            let input = if l == 0 { x } else { &prev[l - 1] };
            let out = &mut cur[0];
            reuse(out, batch * layer.out_dim);
            if l + 1 < n {
                reuse(&mut cache.d_a, batch * layer.out_dim);
                layer.forward(p, input, batch, &mut cache.d_a, &mut cache.lin[l], Mode::Train);
                Act::Elu.forward_cached(&cache.d_a, out, &mut cache.act[l]);
            } else {
                layer.forward(p, input, batch, out, &mut cache.lin[l], Mode::Train);
            }
        }
        y.copy_from_slice(&cache.outs[n - 1]);
    }

    /// Accumulates parameter grads and `dx (B, in)` (empty to skip) from `dy (B, out)`.
    pub fn backward(&self, p: &Params, g: &mut Grads, cache: &mut MlpCache, dy: &[f32], dx: &mut [f32]) {
        self.backward_impl(p, Some(g), cache, dy, dx)
    }

    /// Only `dx (B, in)`, for a frozen stack (no parameter gradients, none of their products).
    pub fn backward_input(&self, p: &Params, cache: &mut MlpCache, dy: &[f32], dx: &mut [f32]) {
        self.backward_impl(p, None, cache, dy, dx)
    }

    fn backward_impl(&self, p: &Params, mut g: Option<&mut Grads>, cache: &mut MlpCache, dy: &[f32], dx: &mut [f32]) {
        let n = self.layers.len();
        let batch = cache.lin[0].batch;
        reuse(&mut cache.d_a, dy.len());
        cache.d_a.copy_from_slice(dy);
        for l in (0..n).rev() {
            if l == 0 {
                match g.as_deref_mut() {
                    Some(g) => self.layers[0].backward(p, g, &cache.lin[0], &cache.d_a, dx),
                    None if !dx.is_empty() => self.layers[0].backward_input(p, &cache.lin[0], &cache.d_a, dx),
                    None => {}
                }
                break;
            }
            // d of layer l's input = d of layer l-1's post-activation output.
            let d_in = batch * self.layers[l].in_dim;
            reuse(&mut cache.d_b, d_in);
            cache.d_b.fill(0.0);
            match g.as_deref_mut() {
                Some(g) => self.layers[l].backward(p, g, &cache.lin[l], &cache.d_a, &mut cache.d_b),
                None => self.layers[l].backward_input(p, &cache.lin[l], &cache.d_a, &mut cache.d_b),
            }
            reuse(&mut cache.d_a, d_in);
            cache.d_a.fill(0.0);
            Act::Elu.backward_cached(&cache.act[l - 1], &cache.d_b, &mut cache.d_a);
        }
    }
}

// ------------------------------------------------------------------ encoder

/// Two-frame encoder to `(μ, log σ²)` and the reparameterised `z`.
#[derive(Clone, Debug)]
pub struct TwoFrameEncoder {
    pub mlp: Mlp,
    pub z_dim: usize,
}

#[derive(Clone, Debug, Default)]
pub struct EncoderCache {
    pub batch: usize,
    x: Vec<f32>,
    mlp: MlpCache,
    /// `(B, 2Z)`: μ then log σ² per row.
    pub stats: Vec<f32>,
    eps: Vec<f32>,
    dstats: Vec<f32>,
    dx: Vec<f32>,
}

impl EncoderCache {
    /// μ `(B, Z)` and log σ² `(B, Z)` copied out (for the KL term).
    pub fn mu_logvar(&self, z: usize) -> (Vec<f32>, Vec<f32>) {
        let mut mu = Vec::with_capacity(self.batch * z);
        let mut lv = Vec::with_capacity(self.batch * z);
        for r in self.stats.chunks_exact(2 * z) {
            mu.extend_from_slice(&r[..z]);
            lv.extend_from_slice(&r[z..]);
        }
        (mu, lv)
    }
}

/// The z-scoring buffers shared by encoder and decoder.
#[derive(Clone, Copy, Debug)]
pub struct MoeNorm {
    /// `(S)` state mean and std.
    pub mean: ParamId,
    pub std: ParamId,
    /// `(3 J_p + 6 J)` scale of the experts' output.
    pub out_std: ParamId,
}

fn normalize_core(layout: &PoseLayout, p: &Params, norm: &MoeNorm, state: &[f32], out: &mut [f32]) {
    let (mean, std) = (p.value(norm.mean), p.value(norm.std));
    let core = layout.core_dim();
    for i in 0..core {
        out[i] = (state[i] - mean[i]) / std[i];
    }
}

impl TwoFrameEncoder {
    pub fn new(p: &mut Params, name: &str, layout: &PoseLayout, cfg: &MoeConfig, rng: &mut Rng) -> Self {
        let h = cfg.encoder_hidden;
        let mlp = Mlp::new(p, name, &[2 * layout.core_dim(), h, h, h, 2 * cfg.z_dim], rng);
        TwoFrameEncoder { mlp, z_dim: cfg.z_dim }
    }

    /// `z (B, Z)` from GT states `state_t`, `state_t1 (B, S)` and noise `eps (B, Z)`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self, p: &Params, layout: &PoseLayout, norm: &MoeNorm, state_t: &[f32], state_t1: &[f32], eps: &[f32],
        batch: usize, cache: &mut EncoderCache, z: &mut [f32],
    ) {
        let (s, c, zd) = (layout.state_dim(), layout.core_dim(), self.z_dim);
        assert!(
            state_t.len() == batch * s && state_t1.len() == batch * s,
            "encoder: states are not (B={batch}, S={s})"
        );
        assert!(eps.len() == batch * zd && z.len() == batch * zd, "encoder: eps/z are not (B={batch}, Z={zd})");
        cache.batch = batch;
        reuse(&mut cache.x, batch * 2 * c);
        for b in 0..batch {
            let row = &mut cache.x[b * 2 * c..(b + 1) * 2 * c];
            normalize_core(layout, p, norm, &state_t[b * s..(b + 1) * s], &mut row[..c]);
            normalize_core(layout, p, norm, &state_t1[b * s..(b + 1) * s], &mut row[c..]);
        }
        reuse(&mut cache.stats, batch * 2 * zd);
        let x = std::mem::take(&mut cache.x);
        let mut stats = std::mem::take(&mut cache.stats);
        self.mlp.forward(p, &x, batch, &mut stats, &mut cache.mlp);
        cache.x = x;
        cache.stats = stats;
        reuse(&mut cache.eps, eps.len());
        cache.eps.copy_from_slice(eps);
        for b in 0..batch {
            let st = &cache.stats[b * 2 * zd..(b + 1) * 2 * zd];
            for i in 0..zd {
                z[b * zd + i] = st[i] + (0.5 * st[zd + i]).exp() * eps[b * zd + i];
            }
        }
    }

    /// Accumulates from `dz (B, Z)` and the extra `dmu`, `dlogvar (B, Z)` (the KL term's; empty for none).
    /// `d_state_t`, `d_state_t1 (B, S)`: input gradients (empty to skip, the training case: inputs are data).
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self, p: &Params, g: &mut Grads, layout: &PoseLayout, norm: &MoeNorm, cache: &mut EncoderCache, dz: &[f32],
        dmu: &[f32], dlogvar: &[f32], d_state_t: &mut [f32], d_state_t1: &mut [f32],
    ) {
        let (batch, zd) = (cache.batch, self.z_dim);
        reuse(&mut cache.dstats, batch * 2 * zd);
        for b in 0..batch {
            for i in 0..zd {
                let k = b * zd + i;
                let lv = cache.stats[b * 2 * zd + zd + i];
                let mut dm = dz[k];
                let mut dl = dz[k] * 0.5 * (0.5 * lv).exp() * cache.eps[k];
                if !dmu.is_empty() {
                    dm += dmu[k];
                    dl += dlogvar[k];
                }
                cache.dstats[b * 2 * zd + i] = dm;
                cache.dstats[b * 2 * zd + zd + i] = dl;
            }
        }
        let want_dx = !d_state_t.is_empty();
        let c = layout.core_dim();
        let s = layout.state_dim();
        let mut dx = std::mem::take(&mut cache.dx);
        reuse(&mut dx, if want_dx { batch * 2 * c } else { 0 });
        dx.fill(0.0);
        let dstats = std::mem::take(&mut cache.dstats);
        self.mlp.backward(p, g, &mut cache.mlp, &dstats, &mut dx);
        cache.dstats = dstats;
        if want_dx {
            let std = p.value(norm.std);
            for b in 0..batch {
                for i in 0..c {
                    d_state_t[b * s + i] += dx[b * 2 * c + i] / std[i];
                    d_state_t1[b * s + i] += dx[b * 2 * c + c + i] / std[i];
                }
            }
        }
        cache.dx = dx;
    }
}

// ------------------------------------------------------------------ decoder

/// Gating network + three blended expert layers + residual update + FK.
#[derive(Clone, Debug)]
pub struct MoeDecoder {
    pub gate: Mlp,
    pub e1: ExpertLinear,
    pub e2: ExpertLinear,
    pub e3: ExpertLinear,
    pub norm: MoeNorm,
    pub fk: Fk,
    pub z_dim: usize,
    pub phase_dim: usize,
    pub experts: usize,
    pub hidden: usize,
}

/// Everything one step keeps for its backward (one per step of a rollout). Starts empty, grows once.
#[derive(Clone, Debug, Default)]
pub struct MoeStepCache {
    pub batch: usize,
    gate_in: Vec<f32>,
    gate: MlpCache,
    logits: Vec<f32>,
    /// `(B, K)` gating coefficients.
    pub omega: Vec<f32>,
    sm: SoftmaxCache,
    x1: Vec<f32>,
    e1c: ExpertLinearCache,
    a1: ActCache,
    x2: Vec<f32>,
    e2c: ExpertLinearCache,
    a2: ActCache,
    h2: Vec<f32>,
    e3c: ExpertLinearCache,
    base: Vec<f32>,
    rot: Vec<f32>,
    /// `(B, J, 3)` every joint's position relative to the hip after the step (FK for J_r).
    pub pos: Vec<f32>,
    fkc: FkCache,
    /// Forward scratch: `(B, H)` expert pre-activations and first hidden layer, `(B, O)` expert output.
    pre: Vec<f32>,
    h1: Vec<f32>,
    out: Vec<f32>,
    // backward scratch
    d: StepGrads,
}

#[derive(Clone, Debug, Default)]
struct StepGrads {
    base: Vec<f32>,
    rot: Vec<f32>,
    out: Vec<f32>,
    h2: Vec<f32>,
    h2pre: Vec<f32>,
    x2: Vec<f32>,
    h1pre: Vec<f32>,
    x1: Vec<f32>,
    omega: Vec<f32>,
    logits: Vec<f32>,
    gate_in: Vec<f32>,
}

fn zeroed(v: &mut Vec<f32>, n: usize) {
    reuse(v, n);
    v.fill(0.0);
}

/// One sample's decoder condition (step item 2), shared by [`MoeDecoder::forward_step`] and the inference
/// runtime: `x (C + Z)` is `[rel_pos, vel, hip_vel_next, rot, hip_rot_next]` z-scored by the state statistics
/// `(mean, std)` (indexed like the state), then `z (Z)`; from the state `st (S)` and the hip input `hn (9)`.
pub(crate) fn condition_row(
    layout: &PoseLayout, (mean, std): (&[f32], &[f32]), st: &[f32], hn: &[f32], z: &[f32], x: &mut [f32],
) {
    let (rp, rr, hv, hr) = (layout.rel_pos(), layout.rot(), layout.hip_vel(), layout.hip_rot());
    let mut w = 0;
    for i in rp.start..layout.vel().end {
        x[w] = (st[i] - mean[i]) / std[i];
        w += 1;
    }
    for (k, i) in hv.enumerate() {
        x[w] = (hn[k] - mean[i]) / std[i];
        w += 1;
    }
    for i in rr {
        x[w] = (st[i] - mean[i]) / std[i];
        w += 1;
    }
    for (k, i) in hr.enumerate() {
        x[w] = (hn[3 + k] - mean[i]) / std[i];
        w += 1;
    }
    x[layout.cond_dim()..].copy_from_slice(z);
}

/// One sample's residual update (step item 4), shared by [`MoeDecoder::forward_step`] and the inference
/// runtime: the next state `nx (S)` from the state `st (S)`, the hip input `hn (9)` and the experts' output
/// `ob (O)` scaled by `out_std (O)`. The root's relative position is 0 and its velocity and rotation are the hip
/// input's.
pub(crate) fn residual_update_row(
    layout: &PoseLayout, out_std: &[f32], st: &[f32], hn: &[f32], ob: &[f32], nx: &mut [f32],
) {
    let (jp, jn, rr, hv, hr) = (layout.jp(), layout.joints, layout.rot(), layout.hip_vel(), layout.hip_rot());
    for i in 0..3 {
        nx[layout.hip_pos().start + i] = st[layout.hip_pos().start + i] + hn[i];
        nx[hv.start + i] = hn[i];
    }
    nx[hr].copy_from_slice(&hn[3..]);
    let vs = layout.vel().start;
    for (k, &j) in layout.pos_joints.iter().enumerate() {
        for i in 0..3 {
            let (rel, vel) = if j == layout.root {
                (0.0, hn[i])
            } else {
                let v = ob[3 * k + i] * out_std[3 * k + i];
                (st[3 * k + i] + v - hn[i], v)
            };
            nx[3 * k + i] = rel;
            nx[vs + 3 * k + i] = vel;
        }
    }
    for j in 0..jn {
        for i in 0..6 {
            let a = rr.start + 6 * j + i;
            nx[a] =
                if j == layout.root { hn[3 + i] } else { st[a] + ob[3 * jp + 6 * j + i] * out_std[3 * jp + 6 * j + i] };
        }
    }
}

impl MoeDecoder {
    /// Run every GEMM of the decoder (gate and experts) under `par`.
    pub fn set_par(&mut self, par: Par) {
        for l in self.gate.layers.iter_mut() {
            l.par = par;
        }
        for e in [&mut self.e1, &mut self.e2, &mut self.e3] {
            e.par = par;
        }
    }

    /// Packs the gate's and the experts' weights for their products until they next change
    /// (`Params::prepack_matrix`): once for a frozen decoder, after every update when training it.
    pub fn prepack(&self, p: &mut Params) {
        for l in &self.gate.layers {
            l.prepack(p);
        }
        for e in [&self.e1, &self.e2, &self.e3] {
            e.prepack(p);
        }
    }

    pub fn new(p: &mut Params, name: &str, layout: &PoseLayout, cfg: &MoeConfig, rng: &mut Rng) -> Self {
        let (k, h, z, gh) = (cfg.experts, cfg.hidden, cfg.z_dim, cfg.gate_hidden);
        let gate = Mlp::new(p, &format!("{name}.gate"), &[cfg.phase_dim + z, gh, gh, k], rng);
        let e1 = ExpertLinear::new(p, &format!("{name}.expert1"), k, layout.cond_dim() + z, h, rng);
        let e2 = ExpertLinear::new(p, &format!("{name}.expert2"), k, h + z, h, rng);
        let e3 = ExpertLinear::new(p, &format!("{name}.expert3"), k, h, layout.out_dim(), rng);
        let s = layout.state_dim();
        let norm = MoeNorm {
            mean: p.add_buffer(&format!("{name}.norm.mean"), &[s], Init::Zeros, rng),
            std: p.add_buffer(&format!("{name}.norm.std"), &[s], Init::Ones, rng),
            out_std: p.add_buffer(&format!("{name}.norm.out_std"), &[layout.out_dim()], Init::Ones, rng),
        };
        let by_fk = (0..layout.joints).map(|j| !layout.pos_joints.contains(&j)).collect();
        let fk = Fk::new(layout.parents.clone(), by_fk);
        MoeDecoder { gate, e1, e2, e3, norm, fk, z_dim: z, phase_dim: cfg.phase_dim, experts: k, hidden: h }
    }

    /// One step: `state_next (B, S)` from `state_t (B, S)`, `hip_next (B, 9)`, `z (B, Z)`, `phase_next (B, P)`
    /// and the bone `offsets` `(J, 3)` shared or `(B, J, 3)` per sample (cm). All joints' positions relative to
    /// the hip are left in `cache.pos (B, J, 3)`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_step(
        &self, p: &Params, layout: &PoseLayout, state_t: &[f32], hip_next: &[f32], z: &[f32], phase_next: &[f32],
        offsets: &[f32], batch: usize, cache: &mut MoeStepCache, state_next: &mut [f32],
    ) {
        let (s, zd, pd, kx, h) = (layout.state_dim(), self.z_dim, self.phase_dim, self.experts, self.hidden);
        let (jn, c, o, rr) = (layout.joints, layout.cond_dim(), layout.out_dim(), layout.rot());
        assert!(
            state_t.len() == batch * s && state_next.len() == batch * s,
            "moe step: states are not (B={batch}, S={s})"
        );
        assert_eq!(hip_next.len(), batch * HIP_NEXT_DIM, "moe step: hip_next is not (B={batch}, 9)");
        assert_eq!(z.len(), batch * zd, "moe step: z is not (B={batch}, Z={zd})");
        assert_eq!(phase_next.len(), batch * pd, "moe step: phase_next is not (B={batch}, P={pd})");
        cache.batch = batch;
        // 1. gate
        reuse(&mut cache.gate_in, batch * (pd + zd));
        for b in 0..batch {
            let r = &mut cache.gate_in[b * (pd + zd)..(b + 1) * (pd + zd)];
            r[..pd].copy_from_slice(&phase_next[b * pd..(b + 1) * pd]);
            r[pd..].copy_from_slice(&z[b * zd..(b + 1) * zd]);
        }
        reuse(&mut cache.logits, batch * kx);
        reuse(&mut cache.omega, batch * kx);
        self.gate.forward(p, &cache.gate_in, batch, &mut cache.logits, &mut cache.gate);
        softmax_forward(&cache.logits, kx, &mut cache.omega, &mut cache.sm);
        // 2. condition, and z appended
        let (mean, std) = (p.value(self.norm.mean), p.value(self.norm.std));
        reuse(&mut cache.x1, batch * (c + zd));
        for b in 0..batch {
            condition_row(
                layout,
                (mean, std),
                &state_t[b * s..(b + 1) * s],
                &hip_next[b * HIP_NEXT_DIM..(b + 1) * HIP_NEXT_DIM],
                &z[b * zd..(b + 1) * zd],
                &mut cache.x1[b * (c + zd)..(b + 1) * (c + zd)],
            );
        }
        // 3. experts
        let (mut pre, mut h1, mut out) =
            (std::mem::take(&mut cache.pre), std::mem::take(&mut cache.h1), std::mem::take(&mut cache.out));
        reuse(&mut pre, batch * h);
        reuse(&mut h1, batch * h);
        reuse(&mut out, batch * o);
        self.e1.forward(p, &cache.x1, &cache.omega, batch, &mut pre, &mut cache.e1c, Mode::Train);
        Act::Elu.forward_cached(&pre, &mut h1, &mut cache.a1);
        reuse(&mut cache.x2, batch * (h + zd));
        for b in 0..batch {
            cache.x2[b * (h + zd)..b * (h + zd) + h].copy_from_slice(&h1[b * h..(b + 1) * h]);
            cache.x2[b * (h + zd) + h..(b + 1) * (h + zd)].copy_from_slice(&z[b * zd..(b + 1) * zd]);
        }
        self.e2.forward(p, &cache.x2, &cache.omega, batch, &mut pre, &mut cache.e2c, Mode::Train);
        reuse(&mut cache.h2, batch * h);
        Act::Elu.forward_cached(&pre, &mut cache.h2, &mut cache.a2);
        self.e3.forward(p, &cache.h2, &cache.omega, batch, &mut out, &mut cache.e3c, Mode::Train);
        // 4. residual update
        let out_std = p.value(self.norm.out_std);
        reuse(&mut cache.base, batch * jn * 3);
        cache.base.fill(0.0);
        reuse(&mut cache.rot, batch * jn * 6);
        for b in 0..batch {
            let nx = &mut state_next[b * s..(b + 1) * s];
            residual_update_row(
                layout,
                out_std,
                &state_t[b * s..(b + 1) * s],
                &hip_next[b * HIP_NEXT_DIM..(b + 1) * HIP_NEXT_DIM],
                &out[b * o..(b + 1) * o],
                nx,
            );
            // FK's inputs: the hip-relative positions of J_p (zero elsewhere) and every joint's rotation.
            for (k, &j) in layout.pos_joints.iter().enumerate() {
                cache.base[(b * jn + j) * 3..(b * jn + j + 1) * 3].copy_from_slice(&nx[3 * k..3 * k + 3]);
            }
            for j in 0..jn {
                cache.rot[(b * jn + j) * 6..(b * jn + j + 1) * 6]
                    .copy_from_slice(&nx[rr.start + 6 * j..rr.start + 6 * (j + 1)]);
            }
        }
        // 5. FK
        reuse(&mut cache.pos, batch * jn * 3);
        let mut pos = std::mem::take(&mut cache.pos);
        self.fk.forward(&cache.base, &cache.rot, offsets, batch, &mut pos, &mut cache.fkc);
        cache.pos = pos;
        (cache.pre, cache.h1, cache.out) = (pre, h1, out);
    }

    /// Backward of [`MoeDecoder::forward_step`]: from `d_state_next (B, S)` and `d_pos (B, J, 3)` (the gradient on
    /// `cache.pos`; empty for none), accumulates into `g` (unless `params_frozen`: the sampler's stage, where
    /// only input gradients are computed and `g` is not touched) and `d_state_t (B, S)`, `d_hip_next (B, 9)`, `d_z (B, Z)`,
    /// `d_phase_next (B, P)` (all `+=`).
    #[allow(clippy::too_many_arguments)]
    pub fn backward_step(
        &self, p: &Params, g: &mut Grads, layout: &PoseLayout, cache: &mut MoeStepCache, d_state_next: &[f32],
        d_pos: &[f32], d_state_t: &mut [f32], d_hip_next: &mut [f32], d_z: &mut [f32], d_phase_next: &mut [f32],
        params_frozen: bool,
    ) {
        let batch = cache.batch;
        let (s, zd, pd, kx, h) = (layout.state_dim(), self.z_dim, self.phase_dim, self.experts, self.hidden);
        let (jp, jn, c, o) = (layout.jp(), layout.joints, layout.cond_dim(), layout.out_dim());
        assert!(
            d_state_next.len() == batch * s && d_state_t.len() == batch * s,
            "moe backward: state grads are not (B={batch}, S={s})"
        );
        assert!(
            d_pos.is_empty() || d_pos.len() == batch * jn * 3,
            "moe backward: d_pos is not (B={batch}, J={jn}, 3) or empty"
        );
        assert!(
            d_hip_next.len() == batch * HIP_NEXT_DIM && d_z.len() == batch * zd && d_phase_next.len() == batch * pd,
            "moe backward: input grads shapes"
        );
        // A frozen decoder computes input gradients only (its weight-gradient products are skipped).
        let mut g: Option<&mut Grads> = if params_frozen { None } else { Some(g) };
        let mut d = std::mem::take(&mut cache.d);
        // 5. FK
        zeroed(&mut d.base, batch * jn * 3);
        zeroed(&mut d.rot, batch * jn * 6);
        if !d_pos.is_empty() {
            self.fk.backward(&mut cache.fkc, d_pos, &mut d.base, &mut d.rot);
        }
        // 4. residual update
        let out_std = p.value(self.norm.out_std);
        zeroed(&mut d.out, batch * o);
        let (rr, hvr, hrr, hpr, vs) =
            (layout.rot(), layout.hip_vel(), layout.hip_rot(), layout.hip_pos(), layout.vel().start);
        for b in 0..batch {
            let dn = &d_state_next[b * s..(b + 1) * s];
            let dt = &mut d_state_t[b * s..(b + 1) * s];
            let dob = &mut d.out[b * o..(b + 1) * o];
            let mut d_hv = [0.0f32; 3];
            let mut d_hr = [0.0f32; 6];
            for i in 0..3 {
                d_hv[i] = dn[hvr.start + i] + dn[hpr.start + i];
                dt[hpr.start + i] += dn[hpr.start + i];
            }
            for i in 0..6 {
                d_hr[i] = dn[hrr.start + i];
            }
            for (k, &j) in layout.pos_joints.iter().enumerate() {
                for i in 0..3 {
                    let d_rel = dn[3 * k + i] + d.base[(b * jn + j) * 3 + i];
                    if j == layout.root {
                        d_hv[i] += dn[vs + 3 * k + i];
                    } else {
                        let dv = d_rel + dn[vs + 3 * k + i];
                        dob[3 * k + i] += dv * out_std[3 * k + i];
                        dt[3 * k + i] += d_rel;
                        d_hv[i] -= d_rel;
                    }
                }
            }
            for j in 0..jn {
                for i in 0..6 {
                    let a = rr.start + 6 * j + i;
                    let dr = dn[a] + d.rot[(b * jn + j) * 6 + i];
                    if j == layout.root {
                        d_hr[i] += dr;
                    } else {
                        dt[a] += dr;
                        dob[3 * jp + 6 * j + i] += dr * out_std[3 * jp + 6 * j + i];
                    }
                }
            }
            let dh = &mut d_hip_next[b * HIP_NEXT_DIM..(b + 1) * HIP_NEXT_DIM];
            for i in 0..3 {
                dh[i] += d_hv[i];
            }
            for i in 0..6 {
                dh[3 + i] += d_hr[i];
            }
        }
        // 3. experts
        zeroed(&mut d.omega, batch * kx);
        zeroed(&mut d.h2, batch * h);
        match g.as_deref_mut() {
            Some(g) => self.e3.backward(p, g, &mut cache.e3c, &d.out, &mut d.h2, &mut d.omega),
            None => self.e3.backward_input(p, &mut cache.e3c, &d.out, &mut d.h2, &mut d.omega),
        }
        zeroed(&mut d.h2pre, batch * h);
        Act::Elu.backward_cached(&cache.a2, &d.h2, &mut d.h2pre);
        zeroed(&mut d.x2, batch * (h + zd));
        match g.as_deref_mut() {
            Some(g) => self.e2.backward(p, g, &mut cache.e2c, &d.h2pre, &mut d.x2, &mut d.omega),
            None => self.e2.backward_input(p, &mut cache.e2c, &d.h2pre, &mut d.x2, &mut d.omega),
        }
        // d.h2 is reused as dh1.
        zeroed(&mut d.h2, batch * h);
        for b in 0..batch {
            let r = &d.x2[b * (h + zd)..(b + 1) * (h + zd)];
            d.h2[b * h..(b + 1) * h].copy_from_slice(&r[..h]);
            kv::axpy(1.0, &r[h..], &mut d_z[b * zd..(b + 1) * zd]);
        }
        zeroed(&mut d.h1pre, batch * h);
        Act::Elu.backward_cached(&cache.a1, &d.h2, &mut d.h1pre);
        zeroed(&mut d.x1, batch * (c + zd));
        match g.as_deref_mut() {
            Some(g) => self.e1.backward(p, g, &mut cache.e1c, &d.h1pre, &mut d.x1, &mut d.omega),
            None => self.e1.backward_input(p, &mut cache.e1c, &d.h1pre, &mut d.x1, &mut d.omega),
        }
        // 2. condition
        let std = p.value(self.norm.std);
        for b in 0..batch {
            let x = &d.x1[b * (c + zd)..(b + 1) * (c + zd)];
            let dt = &mut d_state_t[b * s..(b + 1) * s];
            let dh = &mut d_hip_next[b * HIP_NEXT_DIM..(b + 1) * HIP_NEXT_DIM];
            let mut w = 0;
            for i in 0..layout.vel().end {
                dt[i] += x[w] / std[i];
                w += 1;
            }
            for (k, i) in hvr.clone().enumerate() {
                dh[k] += x[w] / std[i];
                w += 1;
            }
            for i in rr.clone() {
                dt[i] += x[w] / std[i];
                w += 1;
            }
            for (k, i) in hrr.clone().enumerate() {
                dh[3 + k] += x[w] / std[i];
                w += 1;
            }
            kv::axpy(1.0, &x[c..], &mut d_z[b * zd..(b + 1) * zd]);
        }
        // 1. gate
        zeroed(&mut d.logits, batch * kx);
        softmax_backward(&cache.sm, &d.omega, &mut d.logits);
        zeroed(&mut d.gate_in, batch * (pd + zd));
        match g.as_deref_mut() {
            Some(g) => self.gate.backward(p, g, &mut cache.gate, &d.logits, &mut d.gate_in),
            None => self.gate.backward_input(p, &mut cache.gate, &d.logits, &mut d.gate_in),
        }
        for b in 0..batch {
            let r = &d.gate_in[b * (pd + zd)..(b + 1) * (pd + zd)];
            kv::axpy(1.0, &r[..pd], &mut d_phase_next[b * pd..(b + 1) * pd]);
            kv::axpy(1.0, &r[pd..], &mut d_z[b * zd..(b + 1) * zd]);
        }
        cache.d = d;
    }

    /// Slot-name prefix of the decoder (freeze it with `Params::set_trainable_prefix`).
    pub const PREFIX: &'static str = "moe.decoder.";
}

/// The whole stage-1 model.
#[derive(Clone, Debug)]
pub struct Moe {
    pub encoder: TwoFrameEncoder,
    pub decoder: MoeDecoder,
}

impl Moe {
    /// Registers `moe.encoder.*` and `moe.decoder.*` slots.
    pub fn new(p: &mut Params, layout: &PoseLayout, cfg: &MoeConfig, rng: &mut Rng) -> Self {
        let decoder = MoeDecoder::new(p, "moe.decoder", layout, cfg, rng);
        let encoder = TwoFrameEncoder::new(p, "moe.encoder", layout, cfg, rng);
        Moe { encoder, decoder }
    }
}

/// What a BPMoE checkpoint's config string holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MoeCheckpointConfig {
    pub kind: String,
    pub config: MoeConfig,
    pub layout: PoseLayout,
    /// Body-part scheme (1, 2 or 5) the phases came from.
    pub parts: usize,
}

pub const CHECKPOINT_KIND: &str = "bpmoe";

#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("{0}")]
    Checkpoint(#[from] crate::io::checkpoint::CheckpointError),
    #[error("{path}: the checkpoint's config is not a BPMoE config ({detail}); pass the directory written by `phasewise train moe`")]
    Config { path: String, detail: String },
    #[error(
        "{0}: no model.safetensors or checkpoint.safetensors there; pass the output directory of `phasewise train moe`"
    )]
    Missing(String),
}

/// The BPMoE config of a checkpoint's config string: the shared loop's `{"model": .., "train": ..}` or the
/// bare [`MoeCheckpointConfig`].
pub fn parse_checkpoint_config(path: &Path, json: &str) -> Result<MoeCheckpointConfig, LoadError> {
    let bad = |detail: String| LoadError::Config { path: path.display().to_string(), detail };
    let v: serde_json::Value = serde_json::from_str(json).map_err(|e| bad(e.to_string()))?;
    let v = v.get("model").cloned().unwrap_or(v);
    let cfg: MoeCheckpointConfig = serde_json::from_value(v).map_err(|e| bad(e.to_string()))?;
    if cfg.kind != CHECKPOINT_KIND {
        return Err(bad(format!("kind {:?}", cfg.kind)));
    }
    Ok(cfg)
}

/// The checkpoint file of a training directory: the final `model.safetensors`, else the latest
/// `checkpoint.safetensors` (a run still going); a file path is used as it is.
pub fn checkpoint_file(dir: &Path) -> Result<std::path::PathBuf, LoadError> {
    if !dir.is_dir() {
        return Ok(dir.to_path_buf());
    }
    for name in [crate::io::checkpoint::MODEL_FILE, crate::io::checkpoint::CHECKPOINT_FILE] {
        if dir.join(name).is_file() {
            return Ok(dir.join(name));
        }
    }
    Err(LoadError::Missing(dir.display().to_string()))
}

/// The model, its weights, config and layout from a `phasewise train moe` output directory (or file).
pub fn load_moe(dir: &Path) -> Result<(Moe, Params, MoeConfig, PoseLayout), LoadError> {
    let path = checkpoint_file(dir)?;
    let ck = crate::io::checkpoint::Checkpoint::open(&path)?;
    let ck_cfg = parse_checkpoint_config(&path, ck.config())?;
    let mut p = Params::new();
    let moe = Moe::new(&mut p, &ck_cfg.layout, &ck_cfg.config, &mut Rng::new(0));
    ck.load_into(&mut p, |_| Ok(()))?;
    Ok((moe, p, ck_cfg.config, ck_cfg.layout))
}
