//! The stage-1 objective: an autoregressive rollout of the BPMoE over a window, its losses and their exact
//! backward through time (METHOD §4.2, "Rollout in training" and "Loss").
//!
//! For steps `t = 0 .. T-2` (predicting frame `t+1`):
//!   `z_t = Enc(gt_t, gt_{t+1}; ε_t)` (teacher-forced), `x_{t+1} = Dec(x_t, hip_{t+1}, z_t, phase_{t+1})` with
//!   `x_0 = state0` and the pose input the model's own previous prediction; hip and phase from the data.
//! Loss, with `N = total_batch` (the full batch, so that batch halves on two threads sum to the batch mean),
//! `T' = T - 1` steps, `L` = the mean bone length:
//!   `pos     = Σ_t Σ_b Σ_{j,i} ((pos_pred - pos_gt) / L)² / (T' N J 3)`   (all joints, FK included)
//!   `rot     = Σ_t Σ_b Σ_{j,i} (rot_pred - rot_gt)² / (T' N J 6)`
//!   `kl      = β Σ_t KL_mean(μ_t, log σ²_t) · (B_local / N) / T'`         (nn::loss::kl_normal is a mean)
//!   `contact = w_c Σ_{t,b,f: c ≥ 0.01} c (|v_f / L|² + 1e-6) / contact_count`, `v_f` the predicted
//!     displacement of foot f (a J_p joint), `c` its GT smooth contact weight at frame `t+1`, and
//!     `contact_count` the number of such entries in the FULL batch (passed in for the same reason as `N`).
//! Gradients: `d pos_pred = 2 (pos_pred - pos_gt) / (L² T' N J 3)`, `d rot_pred = 2 Δ / (T' N J 6)`,
//! `d v_f = w_c 2 c v_f / (L² count)`; the KL's come from `kl_normal` scaled the same way.
//!
//! "Regularise pose" (`regularize = true`): the state fed to the next step is projected
//! ([`PoseLayout::regularize`]); its backward is taken as the identity (straight-through), so it is used on a
//! fraction of training steps and at evaluation only, never in the gradient checks.

use super::{EncoderCache, Moe, MoeConfig, MoeStepCache, PoseLayout, HIP_NEXT_DIM};
use crate::nn::loss::kl_normal;
use crate::params::{Grads, Params};

/// One batch of windows laid out step-major. `T` frames, `B` local samples.
#[derive(Clone, Debug, Default)]
pub struct RolloutData {
    pub frames: usize,
    pub batch: usize,
    /// `(T, B, S)` GT states (encoder input; frame 0 is `state0` unless `state0` is set).
    pub gt_states: Vec<f32>,
    /// `(T, B, J, 3)` GT positions of all joints relative to the hip (the position target).
    pub gt_pos: Vec<f32>,
    /// `(T, B, P)` phases.
    pub phases: Vec<f32>,
    /// `(T, B, F)` GT contact weights of the layout's feet.
    pub contacts: Vec<f32>,
    /// `(B, J, 3)` bone offsets, cm.
    pub offsets: Vec<f32>,
    /// `(T-1, B, Z)` reparameterisation noise.
    pub eps: Vec<f32>,
    /// `(T, B, 9)` hip inputs (`[hip_vel, hip_rot]` of each GT frame).
    pub hip: Vec<f32>,
    /// `(B, S)` the first pose input; `gt_states[0]` when empty.
    pub state0: Vec<f32>,
    /// `(T, B, S)` rotation targets; `gt_states` when empty (gradient checks keep targets apart from the
    /// encoder input they differentiate).
    pub targets: Vec<f32>,
}

/// The loss terms (already weighted) and their sum.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RolloutLoss {
    pub total: f32,
    /// `total` accumulated in f64 (gradient checks difference it).
    pub exact: f64,
    pub pos: f32,
    pub rot: f32,
    pub kl: f32,
    pub contact: f32,
}

impl RolloutLoss {
    pub fn add(&mut self, o: &RolloutLoss) {
        self.total += o.total;
        self.exact += o.exact;
        self.pos += o.pos;
        self.rot += o.rot;
        self.kl += o.kl;
        self.contact += o.contact;
    }
}

/// Settings of one rollout's loss.
#[derive(Clone, Copy, Debug)]
pub struct LossSettings {
    /// The full batch size the means divide by.
    pub total_batch: usize,
    /// Contact weight (0 in the first epoch).
    pub contact_weight: f32,
    /// Entries with contact weight >= 0.01 in the full batch.
    pub contact_count: usize,
    pub regularize: bool,
}

/// Contact weights below this are left out of the contact term (METHOD §4.2).
pub const CONTACT_MIN: f32 = 0.01;

/// Count the contact entries a batch's contact weights `(T, B, F)` put into the contact term (frames 1..T).
pub fn contact_count(contacts: &[f32], frames: usize, batch: usize, feet: usize) -> usize {
    contacts[batch * feet..frames * batch * feet].iter().filter(|&&c| c >= CONTACT_MIN).count()
}

/// Caches and predictions of one rollout (reused between batches).
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    enc: Vec<EncoderCache>,
    steps: Vec<MoeStepCache>,
    /// `(T, B, S)` the predicted states (`[0]` is the input).
    pub states: Vec<Vec<f32>>,
    z: Vec<Vec<f32>>,
    d_pos: Vec<f32>,
    d_state: Vec<f32>,
    d_state_prev: Vec<f32>,
    d_z: Vec<f32>,
    d_hip: Vec<f32>,
    d_phase: Vec<f32>,
    dmu: Vec<f32>,
    dlv: Vec<f32>,
}

/// Input gradients of a rollout (all `+=`; for gradient checks). Empty vectors skip.
#[derive(Clone, Debug, Default)]
pub struct RolloutInputGrads {
    pub gt_states: Vec<f32>,
    pub state0: Vec<f32>,
    pub hip: Vec<f32>,
    pub phases: Vec<f32>,
}

impl Rollout {
    /// Run the rollout and return the loss (no gradients).
    pub fn forward(
        &mut self, moe: &Moe, p: &Params, layout: &PoseLayout, cfg: &MoeConfig, data: &RolloutData, ls: &LossSettings,
    ) -> RolloutLoss {
        let (tn, b, s, zd, pd) = (data.frames, data.batch, layout.state_dim(), cfg.z_dim, cfg.phase_dim);
        assert!(tn >= 2, "rollout: needs at least 2 frames");
        assert_eq!(data.gt_states.len(), tn * b * s, "rollout: gt_states is not (T={tn}, B={b}, S={s})");
        let steps = tn - 1;
        self.enc.resize_with(steps, Default::default);
        self.steps.resize_with(steps, Default::default);
        self.states.resize_with(tn, Default::default);
        self.z.resize_with(steps, Default::default);
        self.states[0] = if data.state0.is_empty() { data.gt_states[..b * s].to_vec() } else { data.state0.clone() };
        let gt = |t: usize| &data.gt_states[t * b * s..(t + 1) * b * s];
        let mut loss = RolloutLoss::default();
        for t in 0..steps {
            self.z[t].resize(b * zd, 0.0);
            let eps = &data.eps[t * b * zd..(t + 1) * b * zd];
            moe.encoder.forward(
                p,
                layout,
                &moe.decoder.norm,
                gt(t),
                gt(t + 1),
                eps,
                b,
                &mut self.enc[t],
                &mut self.z[t],
            );
            let mut next = std::mem::take(&mut self.states[t + 1]);
            next.resize(b * s, 0.0);
            let hip = &data.hip[(t + 1) * b * HIP_NEXT_DIM..(t + 2) * b * HIP_NEXT_DIM];
            let ph = &data.phases[(t + 1) * b * pd..(t + 2) * b * pd];
            moe.decoder.forward_step(
                p,
                layout,
                &self.states[t],
                hip,
                &self.z[t],
                ph,
                &data.offsets,
                b,
                &mut self.steps[t],
                &mut next,
            );
            let l = self.step_loss(layout, cfg, data, ls, t, &next, None);
            loss.add(&l);
            if ls.regularize {
                let jn3 = layout.joints * 3;
                for (bi, st) in next.chunks_exact_mut(s).enumerate() {
                    let off = if data.offsets.len() == jn3 {
                        &data.offsets[..]
                    } else {
                        &data.offsets[bi * jn3..(bi + 1) * jn3]
                    };
                    layout.regularize(st, off);
                }
            }
            self.states[t + 1] = next;
        }
        loss
    }

    /// The loss of step `t` (prediction `next` of frame t+1); with `grads`, also writes `d_pos` and adds the
    /// state-loss gradient into `d_state` (both sized by the caller).
    fn step_loss(
        &mut self, layout: &PoseLayout, cfg: &MoeConfig, data: &RolloutData, ls: &LossSettings, t: usize, next: &[f32],
        grads: Option<()>,
    ) -> RolloutLoss {
        let (b, s, jn, zd) = (data.batch, layout.state_dim(), layout.joints, cfg.z_dim);
        let steps = (data.frames - 1) as f64;
        let n = ls.total_batch as f64;
        let bone2 = (layout.mean_bone_cm as f64).powi(2);
        let want = grads.is_some();
        let cache = &self.steps[t];
        let gt_pos = &data.gt_pos[(t + 1) * b * jn * 3..(t + 2) * b * jn * 3];
        let pos_den = steps * n * (jn * 3) as f64 * bone2;
        let mut pos = 0.0f64;
        for (i, (&a, &g)) in cache.pos.iter().zip(gt_pos).enumerate() {
            let d = (a - g) as f64;
            pos += d * d;
            if want {
                self.d_pos[i] = (2.0 * d / pos_den) as f32;
            }
        }
        let rot_den = steps * n * (jn * 6) as f64;
        let tgt = if data.targets.is_empty() { &data.gt_states } else { &data.targets };
        let gt_next = &tgt[(t + 1) * b * s..(t + 2) * b * s];
        let mut rot = 0.0f64;
        for bi in 0..b {
            for i in layout.rot() {
                let k = bi * s + i;
                let d = (next[k] - gt_next[k]) as f64;
                rot += d * d;
                if want {
                    self.d_state[k] += (2.0 * d / rot_den) as f32;
                }
            }
        }
        // Contact: feet that are J_p joints (every built-in profile's feet are).
        let mut contact = 0.0f64;
        if ls.contact_weight > 0.0 && ls.contact_count > 0 {
            let f_n = layout.feet.len();
            let cw = &data.contacts[(t + 1) * b * f_n..(t + 2) * b * f_n];
            let den = ls.contact_count as f64;
            let wc = ls.contact_weight as f64;
            for bi in 0..b {
                for (f, &j) in layout.feet.iter().enumerate() {
                    let c = cw[bi * f_n + f];
                    let Some(k) = layout.pos_joints.iter().position(|&q| q == j) else {
                        continue;
                    };
                    if c < CONTACT_MIN {
                        continue;
                    }
                    let v0 = bi * s + layout.vel().start + 3 * k;
                    let v2: f64 = (0..3).map(|i| (next[v0 + i] as f64).powi(2)).sum::<f64>() / bone2;
                    contact += wc * c as f64 * (v2 + 1e-6) / den;
                    if want {
                        for i in 0..3 {
                            self.d_state[v0 + i] += (wc * c as f64 * 2.0 * next[v0 + i] as f64 / (bone2 * den)) as f32;
                        }
                    }
                }
            }
        }
        // KL of this step's posterior: kl_normal is a mean over (B_local, Z); rescale to the full batch.
        let (mu, lv) = self.enc[t].mu_logvar(zd);
        let kl_scale = cfg.beta_kl * (b as f32 / ls.total_batch as f32) / steps as f32;
        let kl = if want {
            self.dmu.clear();
            self.dmu.resize(b * zd, 0.0);
            self.dlv.clear();
            self.dlv.resize(b * zd, 0.0);
            kl_normal(&mu, &lv, kl_scale, &mut self.dmu, &mut self.dlv)
        } else {
            kl_normal(&mu, &lv, kl_scale, &mut [], &mut [])
        };
        let exact = pos / pos_den + rot / rot_den + contact + kl as f64;
        let (pos, rot, contact) = ((pos / pos_den) as f32, (rot / rot_den) as f32, contact as f32);
        RolloutLoss { total: pos + rot + kl + contact, exact, pos, rot, kl, contact }
    }

    /// Forward and backward: returns the loss and accumulates parameter gradients into `g` (and input
    /// gradients into `dinputs` when given).
    #[allow(clippy::too_many_arguments)]
    pub fn forward_backward(
        &mut self, moe: &Moe, p: &Params, g: &mut Grads, layout: &PoseLayout, cfg: &MoeConfig, data: &RolloutData,
        ls: &LossSettings, mut dinputs: Option<&mut RolloutInputGrads>,
    ) -> RolloutLoss {
        let loss = self.forward(moe, p, layout, cfg, data, ls);
        let (tn, b, s, jn, zd, pd) =
            (data.frames, data.batch, layout.state_dim(), layout.joints, cfg.z_dim, cfg.phase_dim);
        let steps = tn - 1;
        self.d_state.clear();
        self.d_state.resize(b * s, 0.0);
        self.d_pos.resize(b * jn * 3, 0.0);
        let mut d_gt_t = Vec::new();
        let mut d_gt_t1 = Vec::new();
        // Every frame's weight-gradient products are stacked and added in one GEMM per weight after the loop
        // (`Grads::defer_outer_products`): per frame their depth is only the batch.
        let started_deferring = g.defer_outer_products();
        for t in (0..steps).rev() {
            // d_state holds the gradient on x_{t+1} from step t+1's input; add this step's loss gradients.
            let next = std::mem::take(&mut self.states[t + 1]);
            self.step_loss(layout, cfg, data, ls, t, &next, Some(()));
            self.states[t + 1] = next;
            self.d_state_prev.clear();
            self.d_state_prev.resize(b * s, 0.0);
            self.d_z.clear();
            self.d_z.resize(b * zd, 0.0);
            self.d_hip.clear();
            self.d_hip.resize(b * HIP_NEXT_DIM, 0.0);
            self.d_phase.clear();
            self.d_phase.resize(b * pd, 0.0);
            moe.decoder.backward_step(
                p,
                g,
                layout,
                &mut self.steps[t],
                &self.d_state,
                &self.d_pos,
                &mut self.d_state_prev,
                &mut self.d_hip,
                &mut self.d_z,
                &mut self.d_phase,
                false,
            );
            let want_gt = dinputs.as_ref().is_some_and(|d| !d.gt_states.is_empty());
            if want_gt {
                d_gt_t.clear();
                d_gt_t.resize(b * s, 0.0);
                d_gt_t1.clear();
                d_gt_t1.resize(b * s, 0.0);
            } else {
                d_gt_t.clear();
                d_gt_t1.clear();
            }
            moe.encoder.backward(
                p,
                g,
                layout,
                &moe.decoder.norm,
                &mut self.enc[t],
                &self.d_z,
                &self.dmu,
                &self.dlv,
                &mut d_gt_t,
                &mut d_gt_t1,
            );
            if let Some(d) = dinputs.as_deref_mut() {
                if want_gt {
                    crate::kernels::vec::axpy(1.0, &d_gt_t, &mut d.gt_states[t * b * s..(t + 1) * b * s]);
                    crate::kernels::vec::axpy(1.0, &d_gt_t1, &mut d.gt_states[(t + 1) * b * s..(t + 2) * b * s]);
                }
                if !d.hip.is_empty() {
                    crate::kernels::vec::axpy(
                        1.0,
                        &self.d_hip,
                        &mut d.hip[(t + 1) * b * HIP_NEXT_DIM..(t + 2) * b * HIP_NEXT_DIM],
                    );
                }
                if !d.phases.is_empty() {
                    crate::kernels::vec::axpy(1.0, &self.d_phase, &mut d.phases[(t + 1) * b * pd..(t + 2) * b * pd]);
                }
            }
            std::mem::swap(&mut self.d_state, &mut self.d_state_prev);
        }
        if started_deferring {
            g.flush_outer_products(moe.decoder.e1.par);
        }
        if let Some(d) = dinputs {
            if !d.state0.is_empty() {
                crate::kernels::vec::axpy(1.0, &self.d_state, &mut d.state0);
            }
        }
        loss
    }
}
