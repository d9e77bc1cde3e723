//! Adam, AMSGrad and AdamW over the flat parameter arena, following PyTorch's `torch.optim.Adam` / `AdamW`.
//!
//! For each element, with gradient `g`, parameter `θ`, step `t` (1 on the first update), learning rate `lr`
//! and the slot's decay `λ` (`config.weight_decay` if the slot is flagged, else 0):
//!
//! ```text
//! coupled (L2, Adam/AMSGrad):  g ← g + λ θ
//! decoupled (AdamW):           θ ← θ (1 - lr λ)
//! m ← β1 m + (1 - β1) g                      first moment
//! v ← β2 v + (1 - β2) g²                     second moment
//! v̂ ← max(v̂, v)  (AMSGrad)  or  v̂ = v  (Adam)
//! θ ← θ - (lr / (1 - β1^t)) · m / (sqrt(v̂) / sqrt(1 - β2^t) + ε)
//! ```
//!
//! Slots with `trainable == false` (buffers, frozen layers) are skipped entirely: no decay, no moments.
//!
//! This is exactly PyTorch's update order (bias corrections applied to the step size and to the denominator,
//! ε added after the correction), so a run is comparable with the reference training code. The element loop is
//! sequential and in arena order: the result is bit-identical for a given state, gradient and lr.

use crate::params::{Grads, Params};

/// Where weight decay enters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum DecayMode {
    /// L2 added to the gradient before the moments (`torch.optim.Adam(weight_decay=λ)`), as the paper uses.
    Coupled,
    /// Applied to the weights directly, outside the moments (AdamW).
    Decoupled,
}

/// Why a saved optimizer state cannot continue with this model and configuration.
#[derive(Debug, thiserror::Error)]
pub enum OptimStateError {
    #[error("the saved optimizer state covers {saved} floats but the model has {model}; it belongs to another model")]
    Size { saved: usize, model: usize },
    #[error("the saved optimizer state was written {} AMSGrad's running maximum, the optimizer is configured {}; resume with the optimizer settings of the run that saved it", if *.saved_amsgrad { "with" } else { "without" }, if *.saved_amsgrad { "without it" } else { "with it" })]
    Variant { saved_amsgrad: bool },
}

/// Hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    /// `λ`, applied to slots with `Slot::weight_decay` set.
    pub weight_decay: f32,
    pub decay: DecayMode,
    /// Use the running maximum of the second moment (AMSGrad).
    pub amsgrad: bool,
}

impl AdamConfig {
    /// The paper's optimizer: AMSGrad, betas (0.5, 0.9), coupled decay 1e-4 (on flagged slots: the style encoder).
    pub fn paper() -> Self {
        AdamConfig { beta1: 0.5, beta2: 0.9, eps: 1e-8, weight_decay: 1e-4, decay: DecayMode::Coupled, amsgrad: true }
    }

    /// PyTorch's Adam defaults: betas (0.9, 0.999), eps 1e-8, no decay.
    pub fn adam() -> Self {
        AdamConfig { beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0, decay: DecayMode::Coupled, amsgrad: false }
    }

    /// AdamW with PyTorch's defaults (betas (0.9, 0.999), eps 1e-8) and decoupled decay `λ` on flagged slots.
    pub fn adamw(weight_decay: f32) -> Self {
        AdamConfig { weight_decay, decay: DecayMode::Decoupled, ..Self::adam() }
    }
}

/// Everything the optimizer carries between steps; arenas have the layout of the `Params` they were made for.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimState {
    /// Number of updates applied so far.
    pub step: u64,
    pub m: Vec<f32>,
    pub v: Vec<f32>,
    /// Running max of `v` (AMSGrad); empty when `amsgrad` is off.
    pub v_max: Vec<f32>,
}

impl OptimState {
    /// The state before the first step for an arena of `len` floats.
    pub fn zeros(len: usize, amsgrad: bool) -> Self {
        OptimState {
            step: 0,
            m: vec![0.0; len],
            v: vec![0.0; len],
            v_max: if amsgrad { vec![0.0; len] } else { Vec::new() },
        }
    }

    /// The moment arenas by name (`"m"`, `"v"`, `"vmax"`), for checkpoints (`"optim.<name>.<slot>"`).
    pub fn arenas(&self) -> Vec<(&'static str, &[f32])> {
        let mut v = vec![("m", &self.m[..]), ("v", &self.v[..])];
        if !self.v_max.is_empty() {
            v.push(("vmax", &self.v_max[..]));
        }
        v
    }
}

/// The optimizer: configuration plus state.
#[derive(Clone, Debug)]
pub struct Adam {
    pub config: AdamConfig,
    pub state: OptimState,
}

impl Adam {
    pub fn new(config: AdamConfig, params: &Params) -> Self {
        Adam { config, state: OptimState::zeros(params.len(), config.amsgrad) }
    }

    /// Resume from a saved state (e.g. from a checkpoint). The state comes from a file, so a mismatch is a typed
    /// error, not a panic.
    pub fn with_state(config: AdamConfig, params: &Params, state: OptimState) -> Result<Self, OptimStateError> {
        let n = params.len();
        if state.m.len() != n || state.v.len() != n {
            return Err(OptimStateError::Size { saved: state.m.len().max(state.v.len()), model: n });
        }
        match (config.amsgrad, state.v_max.len()) {
            (true, len) if len == n => {}
            (false, 0) => {}
            (true, 0) => return Err(OptimStateError::Variant { saved_amsgrad: false }),
            (false, _) => return Err(OptimStateError::Variant { saved_amsgrad: true }),
            (true, len) => return Err(OptimStateError::Size { saved: len, model: n }),
        }
        Ok(Adam { config, state })
    }

    /// One update of every slot with learning rate `lr`.
    pub fn step(&mut self, params: &mut Params, grads: &Grads, lr: f32) {
        let n = params.len();
        assert_eq!(grads.len(), n, "Adam::step: gradient arena has {} floats, parameters {n}", grads.len());
        assert_eq!(self.state.m.len(), n, "Adam::step: optimizer state was made for another arena");
        self.state.step += 1;
        let c = self.config;
        let t = self.state.step as i32;
        // Bias corrections in f64 (β^t underflows gracefully to 0 for large t, giving corrections of 1).
        let bc1 = 1.0 - (c.beta1 as f64).powi(t);
        let bc2_sqrt = (1.0 - (c.beta2 as f64).powi(t)).sqrt();
        let step_size = (lr as f64 / bc1) as f32;
        let inv_bc2_sqrt = (1.0 / bc2_sqrt) as f32;
        let ranges: Vec<(std::ops::Range<usize>, f32)> = params
            .slots()
            .iter()
            .filter(|s| s.trainable)
            .map(|s| (s.range(), if s.weight_decay { c.weight_decay } else { 0.0 }))
            .collect();
        let k = Coeffs { b1: c.beta1, b2: c.beta2, eps: c.eps, lr, step_size, inv_bc2_sqrt };
        let theta = params.as_mut_slice();
        let g = grads.as_slice();
        let st = &mut self.state;
        for (r, lambda) in ranges {
            let (th, g, m, v) = (&mut theta[r.clone()], &g[r.clone()], &mut st.m[r.clone()], &mut st.v[r.clone()]);
            // One monomorphised loop per variant keeps the branches out of the element loop so it vectorises.
            match (c.decay, c.amsgrad) {
                (DecayMode::Coupled, true) => update_best::<true, true>(&k, lambda, th, g, m, v, &mut st.v_max[r]),
                (DecayMode::Coupled, false) => update_best::<true, false>(&k, lambda, th, g, m, v, &mut []),
                (DecayMode::Decoupled, true) => update_best::<false, true>(&k, lambda, th, g, m, v, &mut st.v_max[r]),
                (DecayMode::Decoupled, false) => update_best::<false, false>(&k, lambda, th, g, m, v, &mut []),
            }
        }
    }
}

/// Per-step constants of the update.
struct Coeffs {
    b1: f32,
    b2: f32,
    eps: f32,
    lr: f32,
    step_size: f32,
    inv_bc2_sqrt: f32,
}

/// [`update`] compiled for AVX-512 when the CPU has it (the crate's baseline is SSE2, whose 4-wide square
/// roots and divisions made this loop 14 ms of a training step for 3 M parameters), else as built. The
/// same operations in the same order per element: the results do not depend on the path.
#[allow(clippy::too_many_arguments)]
fn update_best<const COUPLED: bool, const AMS: bool>(
    k: &Coeffs, lambda: f32, theta: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], v_max: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::isa() == crate::kernels::Isa::Avx512 {
        // SAFETY: the CPU has AVX-512F (the kernels' run-time detection).
        return unsafe { update_avx512::<COUPLED, AMS>(k, lambda, theta, g, m, v, v_max) };
    }
    update::<COUPLED, AMS>(k, lambda, theta, g, m, v, v_max)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn update_avx512<const COUPLED: bool, const AMS: bool>(
    k: &Coeffs, lambda: f32, theta: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], v_max: &mut [f32],
) {
    update::<COUPLED, AMS>(k, lambda, theta, g, m, v, v_max)
}

/// The element loop of one slot (see the module docs for the equations). `v_max` is empty unless `AMS`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn update<const COUPLED: bool, const AMS: bool>(
    k: &Coeffs, lambda: f32, theta: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], v_max: &mut [f32],
) {
    let n = theta.len();
    let (g, m, v) = (&g[..n], &mut m[..n], &mut v[..n]);
    let v_max = if AMS { &mut v_max[..n] } else { v_max };
    for i in 0..n {
        let mut gi = g[i];
        if COUPLED {
            gi += lambda * theta[i];
        } else {
            theta[i] *= 1.0 - k.lr * lambda;
        }
        m[i] = k.b1 * m[i] + (1.0 - k.b1) * gi;
        v[i] = k.b2 * v[i] + (1.0 - k.b2) * gi * gi;
        let v_hat = if AMS {
            v_max[i] = v_max[i].max(v[i]);
            v_max[i]
        } else {
            v[i]
        };
        theta[i] -= k.step_size * m[i] / (v_hat.sqrt() * k.inv_bc2_sqrt + k.eps);
    }
}
