//! LSTM cell (PyTorch `LSTMCell` layout) and backpropagation through time.
//!
//! Shapes: `x (B, I)`, `h, c (B, H)`, `W_ih (4H, I)`, `W_hh (4H, H)`, `b_ih, b_hh (4H)`; the 4H rows are the
//! gates in PyTorch's order i, f, g, o.
//!
//! Forward, one step:
//!   `a = x W_ihᵀ + b_ih + h W_hhᵀ + b_hh`  (B, 4H), split into `a_i, a_f, a_g, a_o`;
//!   `i = σ(a_i)`, `f = σ(a_f)`, `g = tanh(a_g)`, `o = σ(a_o)`;
//!   `c' = f ⊙ c + i ⊙ g`, `h' = o ⊙ tanh(c')`.
//!
//! Backward, one step, given the total gradients `dh'` and `dc'` reaching this step's outputs (dc' from
//! the next step's cell state; dh' from the next step's recurrence plus this step's own output use):
//!   `dc_tot = dc' + dh' ⊙ o ⊙ (1 - tanh²(c'))`;
//!   `do = dh' ⊙ tanh(c')`, `di = dc_tot ⊙ g`, `dg = dc_tot ⊙ i`, `df = dc_tot ⊙ c`, `dc += dc_tot ⊙ f`;
//!   pre-activations: `da_i = di i(1-i)`, `da_f = df f(1-f)`, `da_g = dg (1-g²)`, `da_o = do o(1-o)`;
//!   `dW_ih += daᵀ x`, `dW_hh += daᵀ h`, `db_ih += Σ_b da`, `db_hh += Σ_b da`, `dx += da W_ih`, `dh += da W_hh`.
//!   The two weight gradients need nothing from later steps, so a rollout defers them
//!   ([`Grads::defer_outer_products`]) and adds them for all its steps in one GEMM each.
//!
//! Sequences: [`LstmSeqCache`] holds one [`LstmStepCache`] per step, allocated once for the longest sequence
//! and reused. The step-at-a-time API ([`LstmCell::step_forward`] / [`LstmCell::step_backward`]) is the
//! primary one, because the sampler builds each step's input from the previous output; [`LstmCell::seq_forward`]
//! / [`LstmCell::seq_backward`] run a whole sequence whose inputs are known up front, with the
//! input-to-hidden products batched over all steps into one GEMM each way.

use crate::kernels::gemm::sgemm;
use crate::kernels::{Par, Trans};
use crate::nn::{matmul, reuse};
use crate::params::{Grads, Init, ParamId, Params};
use crate::rng::Rng;

#[derive(Clone, Debug)]
pub struct LstmCell {
    /// Input size I.
    pub input: usize,
    /// Hidden size H.
    pub hidden: usize,
    /// `(4H, I)`
    pub w_ih: ParamId,
    /// `(4H, H)`
    pub w_hh: ParamId,
    /// `(4H)`
    pub b_ih: ParamId,
    /// `(4H)`
    pub b_hh: ParamId,
    /// Threads for the GEMMs (default `Par::Seq`).
    pub par: Par,
}

/// What one step's backward needs; also holds the step's outputs h', c'. Starts empty (`Default`), grows on
/// the first forward.
#[derive(Clone, Debug, Default)]
pub struct LstmStepCache {
    pub batch: usize,
    /// `(B, I)` the step's input (step API only; the sequence API keeps all inputs in [`LstmSeqCache`]).
    x: Vec<f32>,
    /// `(B, H)` incoming state.
    h_prev: Vec<f32>,
    c_prev: Vec<f32>,
    /// `(B, 4H)` activated gates i, f, g, o.
    gates: Vec<f32>,
    /// `(B, 4H)` scratch for da.
    da: Vec<f32>,
    /// `(B, H)` the step's outputs and tanh(c').
    pub h: Vec<f32>,
    pub c: Vec<f32>,
    tanh_c: Vec<f32>,
}

impl LstmStepCache {
    /// Sizes every buffer for `batch` rows (no allocation once grown).
    fn shape(&mut self, cell: &LstmCell, batch: usize) {
        let (i, h) = (cell.input, cell.hidden);
        self.batch = batch;
        reuse(&mut self.x, batch * i);
        for v in [&mut self.h_prev, &mut self.c_prev, &mut self.h, &mut self.c, &mut self.tanh_c] {
            reuse(v, batch * h);
        }
        reuse(&mut self.gates, batch * 4 * h);
        reuse(&mut self.da, batch * 4 * h);
    }
}

/// Per-step caches of a sequence plus the running state gradients of BPTT. Starts empty (`Default`); the
/// step vector grows to the longest sequence seen and is reused (the sampler's 20-40 steps allocate once).
#[derive(Clone, Debug, Default)]
pub struct LstmSeqCache {
    pub steps: Vec<LstmStepCache>,
    /// Steps run by the last [`LstmCell::seq_forward`].
    pub len: usize,
    /// `(S*B, I)` the inputs of [`LstmCell::seq_forward`] (its backward does one GEMM over all steps).
    xs: Vec<f32>,
    /// `(S*B, 4H)` input projections of all steps (seq_forward) / their gradients (seq_backward).
    pre: Vec<f32>,
    /// `(B, H)` dL/dh and dL/dc flowing backwards between steps.
    dh: Vec<f32>,
    dc: Vec<f32>,
    dh_next: Vec<f32>,
    dc_next: Vec<f32>,
}

impl LstmSeqCache {
    /// The cache of step `t` (0-based), growing the step list if needed: the step API's per-step storage.
    pub fn step(&mut self, t: usize) -> &mut LstmStepCache {
        if self.steps.len() <= t {
            self.steps.resize_with(t + 1, LstmStepCache::default);
        }
        &mut self.steps[t]
    }
}

#[inline]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl LstmCell {
    /// PyTorch's init: every weight and bias U(±1/sqrt(H)).
    pub fn new(p: &mut Params, name: &str, input: usize, hidden: usize, rng: &mut Rng) -> Self {
        let bound = 1.0 / (hidden as f32).sqrt();
        let w_ih = p.add(&format!("{name}.w_ih"), &[4 * hidden, input], Init::Uniform(bound), rng);
        let w_hh = p.add(&format!("{name}.w_hh"), &[4 * hidden, hidden], Init::Uniform(bound), rng);
        let b_ih = p.add(&format!("{name}.b_ih"), &[4 * hidden], Init::Uniform(bound), rng);
        let b_hh = p.add(&format!("{name}.b_hh"), &[4 * hidden], Init::Uniform(bound), rng);
        LstmCell { input, hidden, w_ih, w_hh, b_ih, b_hh, par: Par::Seq }
    }

    /// Packs both weight matrices for their products until the weights next change.
    pub fn prepack(&self, p: &mut Params) {
        p.prepack_matrix(self.w_ih, 4 * self.hidden, self.input);
        p.prepack_matrix(self.w_hh, 4 * self.hidden, self.hidden);
    }

    /// The same cell with its GEMMs run under `par`.
    pub fn with_par(mut self, par: Par) -> Self {
        self.par = par;
        self
    }

    /// Given `cache.gates = x W_ihᵀ` (and `h_prev, c_prev` in the cache): adds `h W_hhᵀ + b_ih + b_hh`,
    /// applies the gate nonlinearities and the state update into `cache.h, cache.c`.
    fn finish_step(&self, p: &Params, cache: &mut LstmStepCache) {
        let (b, hd) = (cache.batch, self.hidden);
        let h4 = 4 * hd;
        matmul::x_wt(self.par, p, self.w_hh, b, h4, hd, &cache.h_prev, 1.0, &mut cache.gates);
        let (bih, bhh) = (p.value(self.b_ih), p.value(self.b_hh));
        for s in 0..b {
            let a = &mut cache.gates[s * h4..(s + 1) * h4];
            for j in 0..h4 {
                let v = a[j] + bih[j] + bhh[j];
                a[j] = if (2 * hd..3 * hd).contains(&j) { v.tanh() } else { sigmoid(v) };
            }
            for j in 0..hd {
                let (ig, fg, gg, og) = (a[j], a[hd + j], a[2 * hd + j], a[3 * hd + j]);
                let c = fg * cache.c_prev[s * hd + j] + ig * gg;
                let tc = c.tanh();
                cache.c[s * hd + j] = c;
                cache.tanh_c[s * hd + j] = tc;
                cache.h[s * hd + j] = og * tc;
            }
        }
    }

    /// One step: `x (B, I)`, `h_prev, c_prev (B, H)` -> `h, c (B, H)` (also kept in the cache).
    #[allow(clippy::too_many_arguments)]
    pub fn step_forward(
        &self, p: &Params, x: &[f32], batch: usize, h_prev: &[f32], c_prev: &[f32], h: &mut [f32], c: &mut [f32],
        cache: &mut LstmStepCache,
    ) {
        let (b, i, hd) = (batch, self.input, self.hidden);
        cache.shape(self, b);
        assert_eq!(x.len(), b * i, "lstm step_forward: x is not (B={b}, I={i})");
        assert!(
            h_prev.len() == b * hd && c_prev.len() == b * hd,
            "lstm step_forward: h_prev/c_prev are not (B={b}, H={hd})"
        );
        assert!(h.len() == b * hd && c.len() == b * hd, "lstm step_forward: h/c are not (B={b}, H={hd})");
        cache.x.copy_from_slice(x);
        cache.h_prev.copy_from_slice(h_prev);
        cache.c_prev.copy_from_slice(c_prev);
        matmul::x_wt(self.par, p, self.w_ih, b, 4 * hd, i, x, 0.0, &mut cache.gates);
        self.finish_step(p, cache);
        h.copy_from_slice(&cache.h);
        c.copy_from_slice(&cache.c);
    }

    /// Pre-activation gradient `da (B, 4H)` into `cache.da`, and `dc_prev += dc_tot ⊙ f`.
    fn gate_grads(&self, cache: &mut LstmStepCache, dh: &[f32], dc: &[f32], dc_prev: &mut [f32]) {
        let (b, hd) = (cache.batch, self.hidden);
        let h4 = 4 * hd;
        for s in 0..b {
            let a = &cache.gates[s * h4..(s + 1) * h4];
            let da = &mut cache.da[s * h4..(s + 1) * h4];
            for j in 0..hd {
                let k = s * hd + j;
                let (ig, fg, gg, og) = (a[j], a[hd + j], a[2 * hd + j], a[3 * hd + j]);
                let tc = cache.tanh_c[k];
                let dct = dc[k] + dh[k] * og * (1.0 - tc * tc);
                da[j] = dct * gg * ig * (1.0 - ig);
                da[hd + j] = dct * cache.c_prev[k] * fg * (1.0 - fg);
                da[2 * hd + j] = dct * ig * (1.0 - gg * gg);
                da[3 * hd + j] = dh[k] * tc * og * (1.0 - og);
                dc_prev[k] += dct * fg;
            }
        }
    }

    /// Recurrent-side gradients of one step from `cache.da`: dW_hh, both biases, `dh_prev`.
    fn recurrent_grads(&self, p: &Params, g: &mut Grads, cache: &LstmStepCache, dh_prev: &mut [f32]) {
        let (b, hd) = (cache.batch, self.hidden);
        let h4 = 4 * hd;
        sgemm(
            self.par,
            Trans::T,
            Trans::N,
            h4,
            hd,
            b,
            1.0,
            &cache.da,
            h4,
            &cache.h_prev,
            hd,
            1.0,
            g.get_mut(self.w_hh),
            hd,
        );
        self.bias_and_state_grads(p, g, cache, dh_prev);
    }

    /// Both biases' gradients and `dh_prev += da W_hh` from `cache.da`.
    fn bias_and_state_grads(&self, p: &Params, g: &mut Grads, cache: &LstmStepCache, dh_prev: &mut [f32]) {
        let (b, hd) = (cache.batch, self.hidden);
        let h4 = 4 * hd;
        for row in cache.da.chunks_exact(h4) {
            for (d, &v) in g.get_mut(self.b_ih).iter_mut().zip(row) {
                *d += v;
            }
            for (d, &v) in g.get_mut(self.b_hh).iter_mut().zip(row) {
                *d += v;
            }
        }
        matmul::dy_w(self.par, p, self.w_hh, b, h4, hd, &cache.da, 1.0, dh_prev);
    }

    /// One step's backward. `dh, dc (B, H)` are the total gradients reaching this step's h', c';
    /// accumulates the weight gradients, `dx (B, I)`, `dh_prev, dc_prev (B, H)`.
    #[allow(clippy::too_many_arguments)]
    pub fn step_backward(
        &self, p: &Params, g: &mut Grads, cache: &mut LstmStepCache, dh: &[f32], dc: &[f32], dx: &mut [f32],
        dh_prev: &mut [f32], dc_prev: &mut [f32],
    ) {
        let (b, i, hd) = (cache.batch, self.input, self.hidden);
        assert!(dh.len() == b * hd && dc.len() == b * hd, "lstm step_backward: dh/dc are not (B={b}, H={hd})");
        assert!(dh_prev.len() == b * hd && dc_prev.len() == b * hd, "lstm step_backward: dh_prev/dc_prev shape");
        assert_eq!(dx.len(), b * i, "lstm step_backward: dx is not (B={b}, I={i})");
        self.gate_grads(cache, dh, dc, dc_prev);
        let h4 = 4 * hd;
        g.add_outer(self.par, self.w_ih, h4, i, b, &cache.da, &cache.x);
        g.add_outer(self.par, self.w_hh, h4, hd, b, &cache.da, &cache.h_prev);
        matmul::dy_w(self.par, p, self.w_ih, b, h4, i, &cache.da, 1.0, dx);
        self.bias_and_state_grads(p, g, cache, dh_prev);
    }

    /// A whole sequence with known inputs: `xs (S, B, I)`, `h0, c0 (B, H)` -> `hs (S, B, H)`.
    /// The final cell state is `cache.steps[S-1].c`.
    #[allow(clippy::too_many_arguments)]
    pub fn seq_forward(
        &self, p: &Params, xs: &[f32], batch: usize, h0: &[f32], c0: &[f32], hs: &mut [f32], cache: &mut LstmSeqCache,
    ) {
        let (b, i, hd) = (batch, self.input, self.hidden);
        let h4 = 4 * hd;
        assert!(b > 0 && xs.len() % (b * i) == 0, "lstm seq_forward: xs is not (S, B={b}, I={i})");
        let steps = xs.len() / (b * i);
        assert!(steps > 0, "lstm seq_forward: empty sequence");
        assert!(h0.len() == b * hd && c0.len() == b * hd, "lstm seq_forward: h0/c0 are not (B={b}, H={hd})");
        assert_eq!(hs.len(), steps * b * hd, "lstm seq_forward: hs is not (S={steps}, B={b}, H={hd})");
        cache.step(steps - 1);
        for st in &mut cache.steps[..steps] {
            st.shape(self, b);
        }
        reuse(&mut cache.xs, steps * b * i);
        reuse(&mut cache.pre, steps * b * h4);
        for v in [&mut cache.dh, &mut cache.dc, &mut cache.dh_next, &mut cache.dc_next] {
            reuse(v, b * hd);
        }
        cache.len = steps;
        cache.xs.copy_from_slice(xs);
        // All input projections at once: (S*B, 4H) = xs (S*B, I) · W_ihᵀ.
        sgemm(
            self.par,
            Trans::N,
            Trans::T,
            steps * b,
            h4,
            i,
            1.0,
            xs,
            i,
            p.value(self.w_ih),
            i,
            0.0,
            &mut cache.pre,
            h4,
        );
        for t in 0..steps {
            let (before, rest) = cache.steps.split_at_mut(t);
            let st = &mut rest[0];
            if t == 0 {
                st.h_prev.copy_from_slice(h0);
                st.c_prev.copy_from_slice(c0);
            } else {
                st.h_prev.copy_from_slice(&before[t - 1].h);
                st.c_prev.copy_from_slice(&before[t - 1].c);
            }
            st.gates.copy_from_slice(&cache.pre[t * b * h4..(t + 1) * b * h4]);
            self.finish_step(p, st);
            hs[t * b * hd..(t + 1) * b * hd].copy_from_slice(&st.h);
        }
    }

    /// BPTT over the last [`seq_forward`](Self::seq_forward): `dhs (S, B, H)` are the gradients on each step's
    /// output h, `dh_last, dc_last (B, H)` those on the final state (zeros if unused). Accumulates the weight
    /// gradients, `dxs (S, B, I)` and `dh0, dc0 (B, H)`.
    #[allow(clippy::too_many_arguments)]
    pub fn seq_backward(
        &self, p: &Params, g: &mut Grads, cache: &mut LstmSeqCache, dhs: &[f32], dh_last: &[f32], dc_last: &[f32],
        dxs: &mut [f32], dh0: &mut [f32], dc0: &mut [f32],
    ) {
        let steps = cache.len;
        assert!(steps > 0, "lstm seq_backward: no seq_forward to differentiate");
        let b = cache.steps[0].batch;
        let (i, hd) = (self.input, self.hidden);
        let h4 = 4 * hd;
        assert_eq!(dhs.len(), steps * b * hd, "lstm seq_backward: dhs is not (S={steps}, B={b}, H={hd})");
        assert_eq!(dxs.len(), steps * b * i, "lstm seq_backward: dxs is not (S={steps}, B={b}, I={i})");
        cache.dh.copy_from_slice(dh_last);
        cache.dc.copy_from_slice(dc_last);
        for t in (0..steps).rev() {
            // dh reaching step t's output: from step t+1's recurrence (cache.dh) plus its own use (dhs[t]).
            for (d, &v) in cache.dh.iter_mut().zip(&dhs[t * b * hd..(t + 1) * b * hd]) {
                *d += v;
            }
            cache.dh_next.fill(0.0);
            cache.dc_next.fill(0.0);
            let st = &mut cache.steps[t];
            self.gate_grads(st, &cache.dh, &cache.dc, &mut cache.dc_next);
            self.recurrent_grads(p, g, st, &mut cache.dh_next);
            cache.pre[t * b * h4..(t + 1) * b * h4].copy_from_slice(&st.da);
            std::mem::swap(&mut cache.dh, &mut cache.dh_next);
            std::mem::swap(&mut cache.dc, &mut cache.dc_next);
        }
        // Input side batched over all steps: dW_ih += daᵀ xs, dxs += da W_ih.
        let da = &cache.pre[..steps * b * h4];
        sgemm(self.par, Trans::T, Trans::N, h4, i, steps * b, 1.0, da, h4, &cache.xs, i, 1.0, g.get_mut(self.w_ih), i);
        sgemm(self.par, Trans::N, Trans::N, steps * b, i, h4, 1.0, da, h4, p.value(self.w_ih), i, 1.0, dxs, i);
        for (d, &v) in dh0.iter_mut().zip(&cache.dh) {
            *d += v;
        }
        for (d, &v) in dc0.iter_mut().zip(&cache.dc) {
            *d += v;
        }
    }
}
