//! The next-pose decoder the sampler drives, as a trait: the frozen BPMoE decoder in use, and a tiny residual
//! stand-in for tests that must not depend on a trained (or even a built) MoE.
//!
//! The sampler needs from the decoder exactly the contract of `models::moe` (one step forward, one step
//! backward that accumulates into the inputs' gradients) plus where things sit in the state vector
//! ([`StateLayout`]), which it uses for the hip-rotation update and for the losses.

use std::ops::Range;

use crate::params::{Grads, Init, ParamId, Params};
use crate::rng::Rng;

/// Where the sampler's losses and the hip update look in a state vector `(state_dim)`.
#[derive(Clone, Debug, PartialEq)]
pub struct StateLayout {
    pub state_dim: usize,
    /// Entries that are positions (cm): the L1 position losses divide them by 21 (RSMT's scale).
    pub pos: Vec<Range<usize>>,
    /// Entries that are 6D rotations: the rotation L1 losses.
    pub rot: Vec<Range<usize>>,
    /// The hip's 6D rotation (6 entries): `hip_next[3..9] = state_t[hip_rot] + predicted delta`.
    pub hip_rot: Range<usize>,
    /// The hip's position (3 entries, cm, in the window frame): the root-path loss.
    pub hip_pos: Range<usize>,
    /// Start of each foot joint's velocity triple (cm per frame): the foot-contact loss.
    pub foot_vel: Vec<usize>,
}

/// Hip inputs of one step: velocity (3) then 6D rotation (6).
pub const HIP_DIM: usize = 9;

/// One autoregressive step of a next-pose model: `state_{t+1} = f(state_t, hip_{t+1}, z, phase_{t+1})`.
pub trait StepDecoder {
    /// Per-step cache (one per rollout step for BPTT).
    type Cache: Default + Clone;
    fn layout(&self) -> &StateLayout;
    fn phase_dim(&self) -> usize;
    fn z_dim(&self) -> usize;
    /// `state_t (B, S)`, `hip_next (B, 9)`, `z (B, Z)`, `phase_next (B, 2P)` -> `state_next (B, S)`.
    #[allow(clippy::too_many_arguments)]
    fn forward_step(
        &self, p: &Params, state_t: &[f32], hip_next: &[f32], z: &[f32], phase_next: &[f32], batch: usize,
        cache: &mut Self::Cache, state_next: &mut [f32],
    );
    /// Accumulates (`+=`) into the four input gradients; parameter gradients into `g` only if `!frozen`.
    #[allow(clippy::too_many_arguments)]
    fn backward_step(
        &self, p: &Params, g: &mut Grads, cache: &mut Self::Cache, d_state_next: &[f32], d_state_t: &mut [f32],
        d_hip_next: &mut [f32], d_z: &mut [f32], d_phase_next: &mut [f32], frozen: bool,
    );
}

/// A tiny residual decoder for tests: `u = tanh(W_a [state, hip, z, phase] + b)`, `state' = state + W_b u`,
/// then the hip rotation entries are overwritten with `hip_next[3..9]` (as the MoE overwrites the hip).
/// Backward: `du = W_bᵀ g'` where `g'` is `d_state_next` with the overwritten entries routed to `d_hip[3..9]`;
/// `da = du (1 - u²)`; `d[state, hip, z, phase] += W_aᵀ da`; `d_state += g'` (residual).
#[derive(Clone, Debug)]
pub struct StandInDecoder {
    pub layout: StateLayout,
    pub phase_dim: usize,
    pub z_dim: usize,
    pub hidden: usize,
    pub w_a: ParamId,
    pub b_a: ParamId,
    pub w_b: ParamId,
}

#[derive(Clone, Debug, Default)]
pub struct StandInCache {
    batch: usize,
    /// `(B, in)` the concatenated input and `(B, hidden)` the tanh output.
    x: Vec<f32>,
    u: Vec<f32>,
}

impl StandInDecoder {
    /// Slots `"{name}.{w_a,b_a,w_b}"` (the caller freezes them; they stand for the trained, frozen MoE).
    pub fn new(
        p: &mut Params, name: &str, layout: StateLayout, phase_dim: usize, z_dim: usize, hidden: usize, rng: &mut Rng,
    ) -> Self {
        let n_in = layout.state_dim + HIP_DIM + z_dim + phase_dim;
        let w_a = p.add(&format!("{name}.w_a"), &[hidden, n_in], Init::KaimingUniform { fan_in: n_in }, rng);
        let b_a = p.add(&format!("{name}.b_a"), &[hidden], Init::bias_for(n_in), rng);
        let w_b =
            p.add(&format!("{name}.w_b"), &[layout.state_dim, hidden], Init::KaimingUniform { fan_in: hidden }, rng);
        StandInDecoder { layout, phase_dim, z_dim, hidden, w_a, b_a, w_b }
    }

    fn n_in(&self) -> usize {
        self.layout.state_dim + HIP_DIM + self.z_dim + self.phase_dim
    }
}

impl StepDecoder for StandInDecoder {
    type Cache = StandInCache;
    fn layout(&self) -> &StateLayout {
        &self.layout
    }
    fn phase_dim(&self) -> usize {
        self.phase_dim
    }
    fn z_dim(&self) -> usize {
        self.z_dim
    }

    fn forward_step(
        &self, p: &Params, state_t: &[f32], hip_next: &[f32], z: &[f32], phase_next: &[f32], batch: usize,
        cache: &mut StandInCache, state_next: &mut [f32],
    ) {
        let (s, n_in, hd) = (self.layout.state_dim, self.n_in(), self.hidden);
        cache.batch = batch;
        cache.x.clear();
        for b in 0..batch {
            cache.x.extend_from_slice(&state_t[b * s..(b + 1) * s]);
            cache.x.extend_from_slice(&hip_next[b * HIP_DIM..(b + 1) * HIP_DIM]);
            cache.x.extend_from_slice(&z[b * self.z_dim..(b + 1) * self.z_dim]);
            cache.x.extend_from_slice(&phase_next[b * self.phase_dim..(b + 1) * self.phase_dim]);
        }
        cache.u.resize(batch * hd, 0.0);
        let (wa, ba, wb) = (p.value(self.w_a), p.value(self.b_a), p.value(self.w_b));
        for b in 0..batch {
            let x = &cache.x[b * n_in..(b + 1) * n_in];
            for h in 0..hd {
                let a: f32 = ba[h] + wa[h * n_in..(h + 1) * n_in].iter().zip(x).map(|(w, v)| w * v).sum::<f32>();
                cache.u[b * hd + h] = a.tanh();
            }
            let u = &cache.u[b * hd..(b + 1) * hd];
            for i in 0..s {
                state_next[b * s + i] =
                    state_t[b * s + i] + wb[i * hd..(i + 1) * hd].iter().zip(u).map(|(w, v)| w * v).sum::<f32>();
            }
            for (k, i) in self.layout.hip_rot.clone().enumerate() {
                state_next[b * s + i] = hip_next[b * HIP_DIM + 3 + k];
            }
        }
    }

    fn backward_step(
        &self, p: &Params, g: &mut Grads, cache: &mut StandInCache, d_state_next: &[f32], d_state_t: &mut [f32],
        d_hip_next: &mut [f32], d_z: &mut [f32], d_phase_next: &mut [f32], frozen: bool,
    ) {
        let (s, n_in, hd, zd, pd) = (self.layout.state_dim, self.n_in(), self.hidden, self.z_dim, self.phase_dim);
        let (wa, wb) = (p.value(self.w_a), p.value(self.w_b));
        let mut gs = vec![0.0f32; s];
        let mut da = vec![0.0f32; hd];
        let mut dx = vec![0.0f32; n_in];
        for b in 0..cache.batch {
            gs.copy_from_slice(&d_state_next[b * s..(b + 1) * s]);
            for (k, i) in self.layout.hip_rot.clone().enumerate() {
                d_hip_next[b * HIP_DIM + 3 + k] += gs[i];
                gs[i] = 0.0;
            }
            let u = &cache.u[b * hd..(b + 1) * hd];
            for h in 0..hd {
                let du: f32 = (0..s).map(|i| wb[i * hd + h] * gs[i]).sum();
                da[h] = du * (1.0 - u[h] * u[h]);
            }
            dx.fill(0.0);
            for h in 0..hd {
                for (d, w) in dx.iter_mut().zip(&wa[h * n_in..(h + 1) * n_in]) {
                    *d += da[h] * w;
                }
            }
            for i in 0..s {
                d_state_t[b * s + i] += gs[i] + dx[i];
            }
            for k in 0..HIP_DIM {
                d_hip_next[b * HIP_DIM + k] += dx[s + k];
            }
            for k in 0..zd {
                d_z[b * zd + k] += dx[s + HIP_DIM + k];
            }
            for k in 0..pd {
                d_phase_next[b * pd + k] += dx[s + HIP_DIM + zd + k];
            }
            if !frozen {
                let x = &cache.x[b * n_in..(b + 1) * n_in];
                let gwa = g.get_mut(self.w_a);
                for h in 0..hd {
                    for (gw, v) in gwa[h * n_in..(h + 1) * n_in].iter_mut().zip(x) {
                        *gw += da[h] * v;
                    }
                }
                let gba = g.get_mut(self.b_a);
                for h in 0..hd {
                    gba[h] += da[h];
                }
                let gwb = g.get_mut(self.w_b);
                for i in 0..s {
                    for h in 0..hd {
                        gwb[i * hd + h] += gs[i] * u[h];
                    }
                }
            }
        }
    }
}
