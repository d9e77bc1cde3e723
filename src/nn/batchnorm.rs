//! BatchNorm1d over `(B, C)` or `(B, C, T)`: statistics per channel over the `N = B*T` entries of that channel.
//!
//! Forward (Mode::Train), per channel c over its N entries x_n:
//!   `μ = (1/N) Σ x_n`, `σ² = (1/N) Σ (x_n - μ)²` (biased, as PyTorch normalises), `r = 1/sqrt(σ² + eps)`,
//!   `x̂_n = (x_n - μ) r`, `y_n = γ x̂_n + β`.
//! Mode::Eval uses the running mean and variance in place of μ, σ².
//! Running statistics (updated by [`BatchNorm1d::update_running_stats`] from a Train forward's cache):
//!   `m ← (1 - 0.1) m + 0.1 μ`, `v ← (1 - 0.1) v + 0.1 σ² N/(N-1)` (unbiased, as PyTorch).
//!
//! Backward (Train; g = dL/dy), two reductions, then the terms (llm.c's layernorm pattern):
//!   `dβ += Σ g_n`, `dγ += Σ g_n x̂_n`;
//!   with `d_n = γ g_n`: `dx_n += r (d_n - mean(d) - x̂_n mean(d x̂))`
//!   (term 1: direct path; term 2: through μ; term 3: through σ²).
//! Backward (Eval): the statistics are constants, so `dx_n += γ r g_n`; dγ, dβ as above.
//!
//! The running statistics live in the parameter arena as buffer slots (`Params::add_buffer`, so
//! `trainable == false`) named `"{name}.running_mean"` and `"{name}.running_var"`: checkpoints save them with
//! everything else, the optimizer never touches them, the gradient check skips them, and backward never
//! writes a gradient into them (it stays exactly zero).

use crate::nn::{reuse, Mode};
use crate::params::{Grads, Init, ParamId, Params};
use crate::rng::Rng;

/// PyTorch's defaults.
pub const BN_EPS: f32 = 1e-5;
pub const BN_MOMENTUM: f32 = 0.1;

#[derive(Clone, Debug)]
pub struct BatchNorm1d {
    /// Channels C.
    pub c: usize,
    /// `(C)` scale γ, init 1.
    pub gamma: ParamId,
    /// `(C)` shift β, init 0.
    pub beta: ParamId,
    /// `(C)` running mean (buffer, init 0).
    pub running_mean: ParamId,
    /// `(C)` running variance (buffer, init 1).
    pub running_var: ParamId,
}

/// Starts empty (`Default`), grows on the first forward of a batch shape, then is reused.
#[derive(Clone, Debug)]
pub struct BatchNormCache {
    pub batch: usize,
    /// Frames per channel and sample (1 for `(B, C)` input).
    pub t: usize,
    pub mode: Mode,
    /// `(B, C, T)` normalised input x̂.
    xhat: Vec<f32>,
    /// `(C)` mean used (batch mean in Train, running in Eval).
    mean: Vec<f32>,
    /// `(C)` biased batch variance (Train) or running variance (Eval).
    var: Vec<f32>,
    /// `(C)` 1/sqrt(var + eps).
    rstd: Vec<f32>,
}

impl Default for BatchNormCache {
    fn default() -> Self {
        BatchNormCache {
            batch: 0,
            t: 0,
            mode: Mode::Train,
            xhat: Vec::new(),
            mean: Vec::new(),
            var: Vec::new(),
            rstd: Vec::new(),
        }
    }
}

impl BatchNormCache {
    /// What [`BatchNorm1d::update_running_stats`] reads of a Train forward, as floats: `batch, t`, then the
    /// batch mean and variance (one per channel). A run over several processes sends it to the ranks that
    /// fold this forward's statistics without having run it.
    pub fn running_stats_input(&self, out: &mut Vec<f32>) {
        out.extend([self.batch as f32, self.t as f32]);
        out.extend_from_slice(&self.mean);
        out.extend_from_slice(&self.var);
    }

    /// The inverse of [`BatchNormCache::running_stats_input`] for `c` channels: this cache then folds into
    /// the running statistics as the sender's did (its other buffers are left as they are). Returns the rest
    /// of `input`.
    pub fn load_running_stats_input<'a>(&mut self, c: usize, input: &'a [f32]) -> &'a [f32] {
        assert!(input.len() >= 2 + 2 * c, "batchnorm: running-statistics input of {c} channels is too short");
        // Sizes travel as f32, exact for counts below 2^24 (a batch times a window is far below).
        (self.batch, self.t, self.mode) = (input[0] as usize, input[1] as usize, Mode::Train);
        self.mean = input[2..2 + c].to_vec();
        self.var = input[2 + c..2 + 2 * c].to_vec();
        &input[2 + 2 * c..]
    }
}

impl BatchNorm1d {
    /// Channels.
    pub fn channels(&self) -> usize {
        self.c
    }

    pub fn new(p: &mut Params, name: &str, c: usize, rng: &mut Rng) -> Self {
        let gamma = p.add(&format!("{name}.gamma"), &[c], Init::Ones, rng);
        let beta = p.add(&format!("{name}.beta"), &[c], Init::Zeros, rng);
        let running_mean = p.add_buffer(&format!("{name}.running_mean"), &[c], Init::Zeros, rng);
        let running_var = p.add_buffer(&format!("{name}.running_var"), &[c], Init::Ones, rng);
        BatchNorm1d { c, gamma, beta, running_mean, running_var }
    }

    /// `x (B, C, T)` -> `y (B, C, T)` (T = 1 for `(B, C)` input).
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self, p: &Params, x: &[f32], batch: usize, t: usize, y: &mut [f32], cache: &mut BatchNormCache, mode: Mode,
    ) {
        let (b, c) = (batch, self.c);
        (cache.batch, cache.t) = (b, t);
        reuse(&mut cache.xhat, b * c * t);
        reuse(&mut cache.mean, c);
        reuse(&mut cache.var, c);
        reuse(&mut cache.rstd, c);
        assert_eq!(x.len(), b * c * t, "batchnorm forward: x is not (B={b}, C={c}, T={t})");
        assert_eq!(y.len(), x.len(), "batchnorm forward: y shape");
        cache.mode = mode;
        let n = (b * t) as f64;
        for ch in 0..c {
            let (mean, var) = match mode {
                Mode::Train => {
                    // Two passes in f64: the mean, then the centred sum of squares (no cancellation).
                    let mut s = 0.0f64;
                    for bi in 0..b {
                        s += x[(bi * c + ch) * t..(bi * c + ch + 1) * t].iter().map(|&v| v as f64).sum::<f64>();
                    }
                    let mean = s / n;
                    let mut ss = 0.0f64;
                    for bi in 0..b {
                        ss += x[(bi * c + ch) * t..(bi * c + ch + 1) * t]
                            .iter()
                            .map(|&v| (v as f64 - mean).powi(2))
                            .sum::<f64>();
                    }
                    (mean as f32, (ss / n) as f32)
                }
                Mode::Eval => (p.value(self.running_mean)[ch], p.value(self.running_var)[ch]),
            };
            let rstd = 1.0 / (var + BN_EPS).sqrt();
            cache.mean[ch] = mean;
            cache.var[ch] = var;
            cache.rstd[ch] = rstd;
            let (gm, bt) = (p.value(self.gamma)[ch], p.value(self.beta)[ch]);
            for bi in 0..b {
                let r = (bi * c + ch) * t..(bi * c + ch + 1) * t;
                for i in r {
                    let xh = (x[i] - mean) * rstd;
                    cache.xhat[i] = xh;
                    y[i] = gm * xh + bt;
                }
            }
        }
    }

    /// Folds the batch statistics of a Train forward into the running statistics (PyTorch's update).
    pub fn update_running_stats(&self, p: &mut Params, cache: &BatchNormCache) {
        assert_eq!(cache.mode, Mode::Train, "batchnorm: running statistics come from a Train forward");
        let n = (cache.batch * cache.t) as f32;
        let unbias = if n > 1.0 { n / (n - 1.0) } else { 1.0 };
        for (m, &mu) in p.value_mut(self.running_mean).iter_mut().zip(&cache.mean) {
            *m = (1.0 - BN_MOMENTUM) * *m + BN_MOMENTUM * mu;
        }
        for (v, &var) in p.value_mut(self.running_var).iter_mut().zip(&cache.var) {
            *v = (1.0 - BN_MOMENTUM) * *v + BN_MOMENTUM * var * unbias;
        }
    }

    /// Accumulates dγ, dβ into `g` and `dx (B, C, T)`.
    pub fn backward(&self, p: &Params, g: &mut Grads, cache: &BatchNormCache, dy: &[f32], dx: &mut [f32]) {
        let (b, c, t) = (cache.batch, self.c, cache.t);
        assert_eq!(dy.len(), b * c * t, "batchnorm backward: dy shape");
        assert_eq!(dx.len(), dy.len(), "batchnorm backward: dx shape");
        let gamma = p.value(self.gamma);
        let n = (b * t) as f64;
        for ch in 0..c {
            // Two reductions: Σ g and Σ g x̂.
            let (mut sg, mut sgx) = (0.0f64, 0.0f64);
            for bi in 0..b {
                for i in (bi * c + ch) * t..(bi * c + ch + 1) * t {
                    sg += dy[i] as f64;
                    sgx += dy[i] as f64 * cache.xhat[i] as f64;
                }
            }
            g.get_mut(self.beta)[ch] += sg as f32;
            g.get_mut(self.gamma)[ch] += sgx as f32;
            let (gm, r) = (gamma[ch], cache.rstd[ch]);
            match cache.mode {
                Mode::Train => {
                    // mean(d) and mean(d x̂) with d = γ g.
                    let mean_d = (gm as f64 * sg / n) as f32;
                    let mean_dx = (gm as f64 * sgx / n) as f32;
                    for bi in 0..b {
                        for i in (bi * c + ch) * t..(bi * c + ch + 1) * t {
                            let d = gm * dy[i];
                            dx[i] += r * (d - mean_d - cache.xhat[i] * mean_dx);
                        }
                    }
                }
                Mode::Eval => {
                    for bi in 0..b {
                        for i in (bi * c + ch) * t..(bi * c + ch + 1) * t {
                            dx[i] += gm * r * dy[i];
                        }
                    }
                }
            }
        }
    }
}
