//! The runtime's layers: a dense layer and a blended-expert layer, each run as one parallel section with its
//! bias and activation fused into the product's epilogue.
//!
//! * **Batch 1**: the output features are cut in two halves, one per thread; each streams its half of the
//!   weights once (`gemv`, f32 or bf16) and applies bias + activation to its half.
//! * **Batch B > 1**: the weights were packed once, at build, into the GEMM microkernel's panel layout
//!   ([`PackedB`]), so a frame never re-packs them. The output COLUMNS are cut in two (aligned to the panel
//!   width): each thread runs all the batch rows against its half of the weights (each streams half the
//!   weights) and applies the epilogue to its columns. The expert layers pack each expert separately and cut
//!   every expert's columns the same way, so a thread holds all K outputs of its columns and blends them
//!   itself; the LSTM cuts the 4H gate columns, then (after the join, since the cell rewrites `h`, an input of
//!   the product) the cell update by rows.
//!
//! Layers below [`PAR_MIN_BYTES`] of weights (batch 1) or [`PAR_MIN_FLOPS`] (batch B) run on one thread: the
//! join would cost more than the half it saves.

use super::pair::{Pair, SendPtr};
use super::{Held, Weights};
use crate::kernels::bf16::{gemv_bf16, to_bf16};
use crate::kernels::fused::{bias_act_rows, blended_gemv, expert_blend_rows, Act};
use crate::kernels::gemm::{sgemm, sgemm_packed_cols, PackedB};
use crate::kernels::par::split_aligned;
use crate::kernels::{Par, Trans};
use crate::nn::expert_linear::ExpertLinear;
use crate::nn::linear::Linear;
use crate::params::Params;
use std::ops::Range;

/// Batch 1: layers with fewer weight bytes than this run on one thread (a join is ~2-5 us; 256 KiB streams in
/// ~10 us).
pub const PAR_MIN_BYTES: usize = 256 * 1024;
/// Batch B: products below this many flops run on one thread (~10 us of GEMM).
pub const PAR_MIN_FLOPS: f64 = 2.0e6;

/// Which form of the expert product a batch-1 frame uses (batch B always blends outputs: one GEMM).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ExpertBlend {
    /// One product with all K experts' stacked weights, then `y = Σ_k ω_k u_k` (the training path's form).
    Outputs,
    /// Per output row, `W(ω) = Σ_k ω_k W_k` formed in registers and dotted with `x` (never written out).
    /// f32 weights only (a bf16 runtime uses the output blend).
    Weights,
}

/// Per-call scratch shared by the layers of a frame (sized once by the state).
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    /// `(In)` the bf16 copy of a batch-1 input.
    pub x16: Vec<u16>,
    /// `(B, K*Out)` expert outputs.
    pub u: Vec<f32>,
    /// `(Out)` blended bias of the weight-blended form.
    pub bias: Vec<f32>,
}

/// The bf16 copy of `w` when `bf16`, else an empty vector.
fn bf16_copy(w: &[f32], bf16: bool) -> Vec<u16> {
    let mut w16 = Vec::new();
    if bf16 {
        w16 = vec![0u16; w.len()];
        to_bf16(w, &mut w16);
    }
    w16
}

/// Batch 1: the bf16 copy of `x` in `buf` when `bf16`, else an empty slice.
fn narrow<'s>(x: &[f32], bf16: bool, buf: &'s mut [u16]) -> &'s [u16] {
    let n = if bf16 { x.len() } else { 0 };
    if bf16 {
        to_bf16(x, &mut buf[..n]);
    }
    &buf[..n]
}

/// Batch 1: `y = W[r] x` for the rows `r` of `W (.., i)`, from the bf16 copy (`w16`, `x16`) when there is one.
fn gemv_rows(w: &[f32], w16: &[u16], r: Range<usize>, i: usize, x: &[f32], x16: &[u16], y: &mut [f32]) {
    if !w16.is_empty() {
        gemv_bf16(Par::Seq, r.len(), i, &w16[r.start * i..], i, x16, y);
    } else {
        sgemm(Par::Seq, Trans::N, Trans::T, 1, r.len(), i, 1.0, x, i, &w[r.start * i..], i, 0.0, y, r.len());
    }
}

/// One parallel section over the `n` rows (of `stride` floats) of `y`: part `t` of `parts` runs `f(rows, y_rows)`
/// on its block of rows (starts aligned to `align`), the blocks disjoint.
fn run_rows<F>(pair: &Pair, parts: usize, n: usize, align: usize, stride: usize, y: &mut [f32], f: F)
where
    F: Fn(Range<usize>, &mut [f32]) + Sync,
{
    let yp = SendPtr::new(y);
    pair.run(parts, &|t| {
        let r = split_aligned(n, parts, align, t);
        if r.is_empty() {
            return;
        }
        // Disjoint row blocks of y.
        let yh = unsafe { yp.slice(r.start * stride, r.len() * stride) };
        f(r, yh);
    });
}

/// `y = act(x Wᵀ + b)` with `W (out, in)`.
#[derive(Clone, Debug)]
pub struct Dense<'a> {
    pub out: usize,
    pub inp: usize,
    w: Weights<'a>,
    /// `(out)` the bias (zeros for a bias-free layer).
    b: Vec<f32>,
    /// bf16 copy of `w` (empty in f32 mode).
    w16: Vec<u16>,
    /// `Wᵀ (in, out)` packed for the batch-B GEMM.
    wp: PackedB,
}

impl<'a> Dense<'a> {
    pub fn new(l: &Linear, p: &Held<'a, Params>, bf16: bool) -> Self {
        let w = Weights::of(p, l.w);
        let b = l.b.map_or_else(|| vec![0.0; l.out_dim], |b| p.value(b).to_vec());
        let w16 = bf16_copy(&w, bf16);
        let wp = PackedB::pack(Trans::T, l.in_dim, l.out_dim, &w, l.in_dim);
        Dense { out: l.out_dim, inp: l.in_dim, w, b, w16, wp }
    }

    /// Bytes of weights one frame reads.
    pub fn weight_bytes(&self) -> usize {
        self.w.len() * if self.w16.is_empty() { 4 } else { 2 }
    }

    /// `x (B, in)` -> `y (B, out)`.
    pub fn run(&self, pair: &Pair, x: &[f32], batch: usize, y: &mut [f32], act: Act, sc: &mut Scratch) {
        let (o, i) = (self.out, self.inp);
        assert!(x.len() == batch * i && y.len() == batch * o, "runtime dense: x/y are not (B={batch}, {i}/{o})");
        if batch == 1 {
            let x16 = narrow(x, !self.w16.is_empty(), &mut sc.x16);
            let parts = if o * i * 4 >= PAR_MIN_BYTES { pair.threads() } else { 1 };
            run_rows(pair, parts, o, 16, 1, y, |r, yh| {
                gemv_rows(&self.w, &self.w16, r.clone(), i, x, x16, yh);
                bias_act_rows(yh, &self.b[r], act);
            });
        } else {
            let flops = 2.0 * (batch * o * i) as f64;
            let parts = if flops >= PAR_MIN_FLOPS { pair.threads() } else { 1 };
            let yp = SendPtr::new(y);
            pair.run(parts, &|t| {
                let cols = split_aligned(o, parts, self.wp.nr(), t);
                if cols.is_empty() {
                    return;
                }
                // Each part writes only its columns of y (B rows of stride o, asserted above).
                unsafe { sgemm_packed_cols(Trans::N, batch, cols.clone(), 1.0, x, i, &self.wp, 0.0, yp.ptr(), o) };
                for r in 0..batch {
                    let seg = unsafe { yp.slice(r * o + cols.start, cols.len()) };
                    bias_act_rows(seg, &self.b[cols.clone()], act);
                }
            });
        }
    }
}

/// `y = act(Σ_k ω_k (W_k x + b_k))` with K experts stacked `W (K*out, in)`, `b (K*out)`.
#[derive(Clone, Debug)]
pub struct Experts<'a> {
    pub k: usize,
    pub out: usize,
    pub inp: usize,
    w: Weights<'a>,
    b: Weights<'a>,
    w16: Vec<u16>,
    pub blend: ExpertBlend,
    /// `(K)` each expert's `W_kᵀ (in, out)` packed for the batch-B GEMM.
    wp: Vec<PackedB>,
    /// `(out)` zeros: the bias of the activation pass after the column-wise blend.
    zeros: Vec<f32>,
}

impl<'a> Experts<'a> {
    pub fn new(l: &ExpertLinear, p: &Held<'a, Params>, bf16: bool, blend: ExpertBlend) -> Self {
        let w = Weights::of(p, l.w);
        let w16 = bf16_copy(&w, bf16);
        let (o, i) = (l.output, l.input);
        let wp = (0..l.experts).map(|e| PackedB::pack(Trans::T, i, o, &w[e * o * i..(e + 1) * o * i], i)).collect();
        Experts { k: l.experts, out: o, inp: i, w, b: Weights::of(p, l.b), w16, blend, wp, zeros: vec![0.0; o] }
    }

    pub fn weight_bytes(&self) -> usize {
        self.w.len() * if self.w16.is_empty() { 4 } else { 2 }
    }

    /// `x (B, in)`, `omega (B, K)` -> `y (B, out)`; `sc.u` must hold `B * K * out` floats.
    #[allow(clippy::too_many_arguments)]
    pub fn run(&self, pair: &Pair, x: &[f32], omega: &[f32], batch: usize, y: &mut [f32], act: Act, sc: &mut Scratch) {
        let (k, o, i) = (self.k, self.out, self.inp);
        let ko = k * o;
        assert!(
            x.len() == batch * i && omega.len() == batch * k && y.len() == batch * o,
            "runtime experts: shapes (B={batch}, In={i}, K={k}, Out={o})"
        );
        let parts1 = if ko * i * 4 >= PAR_MIN_BYTES { pair.threads() } else { 1 };
        if batch == 1 && self.blend == ExpertBlend::Weights && self.w16.is_empty() {
            // Blended bias on the caller (K*Out multiply-adds), then the rows of the blended product per thread.
            let bb = &mut sc.bias[..o];
            bb.fill(0.0);
            for e in 0..k {
                crate::kernels::vec::axpy(omega[e], &self.b[e * o..(e + 1) * o], bb);
            }
            let bb = &sc.bias[..o];
            run_rows(pair, parts1, o, 16, 1, y, |r, yh| {
                blended_gemv(omega, &self.w[r.start * i..], o * i, r.len(), i, x, yh);
                bias_act_rows(yh, &bb[r], act);
            });
            return;
        }
        let u = &mut sc.u[..batch * ko];
        if batch == 1 {
            let x16 = narrow(x, !self.w16.is_empty(), &mut sc.x16);
            run_rows(pair, parts1, ko, 16, 1, u, |r, uh| gemv_rows(&self.w, &self.w16, r, i, x, x16, uh));
            expert_blend_rows(&sc.u[..ko], &self.b, omega, k, y, act);
        } else {
            let flops = 2.0 * (batch * ko * i) as f64;
            let parts = if flops >= PAR_MIN_FLOPS { pair.threads() } else { 1 };
            let (up, yp) = (SendPtr::new(u), SendPtr::new(y));
            pair.run(parts, &|t| {
                let cols = split_aligned(o, parts, self.wp[0].nr(), t);
                if cols.is_empty() {
                    return;
                }
                let n = cols.len();
                // u (B, K*out): expert e's product into its columns e*out + cols; y (B, out) columns cols. Both
                // disjoint from the other part's, whose columns are the complement of cols in every block.
                for (e, wp) in self.wp.iter().enumerate() {
                    unsafe {
                        sgemm_packed_cols(Trans::N, batch, cols.clone(), 1.0, x, i, wp, 0.0, up.ptr().add(e * o), ko)
                    };
                }
                for r in 0..batch {
                    let yr = unsafe { yp.slice(r * o + cols.start, n) };
                    yr.fill(0.0);
                    for e in 0..k {
                        let we = omega[r * k + e];
                        let ue = unsafe { &*up.slice(r * ko + e * o + cols.start, n) };
                        let be = &self.b[e * o + cols.start..e * o + cols.end];
                        for ((yv, uv), bv) in yr.iter_mut().zip(ue).zip(be) {
                            *yv += we * (uv + bv);
                        }
                    }
                    bias_act_rows(yr, &self.zeros[..n], act);
                }
            });
        }
    }
}

/// The LSTM cell: `a = x W_ihᵀ + h W_hhᵀ` (then both biases, the gates and the state update, fused), with
/// `h` and `c` updated in place.
#[derive(Clone, Debug)]
pub struct LstmLayer<'a> {
    pub input: usize,
    pub hidden: usize,
    w_ih: Weights<'a>,
    w_hh: Weights<'a>,
    b_ih: Weights<'a>,
    b_hh: Weights<'a>,
    w_ih16: Vec<u16>,
    w_hh16: Vec<u16>,
    /// `W_ihᵀ (I, 4H)` and `W_hhᵀ (H, 4H)` packed for the batch-B GEMMs.
    w_ihp: PackedB,
    w_hhp: PackedB,
}

impl<'a> LstmLayer<'a> {
    pub fn new(l: &crate::nn::lstm::LstmCell, p: &Held<'a, Params>, bf16: bool) -> Self {
        let (w_ih, w_hh) = (Weights::of(p, l.w_ih), Weights::of(p, l.w_hh));
        LstmLayer {
            input: l.input,
            hidden: l.hidden,
            w_ih16: bf16_copy(&w_ih, bf16),
            w_hh16: bf16_copy(&w_hh, bf16),
            w_ihp: PackedB::pack(Trans::T, l.input, 4 * l.hidden, &w_ih, l.input),
            w_hhp: PackedB::pack(Trans::T, l.hidden, 4 * l.hidden, &w_hh, l.hidden),
            w_ih,
            w_hh,
            b_ih: Weights::of(p, l.b_ih),
            b_hh: Weights::of(p, l.b_hh),
        }
    }

    pub fn weight_bytes(&self) -> usize {
        (self.w_ih.len() + self.w_hh.len()) * if self.w_ih16.is_empty() { 4 } else { 2 }
    }

    /// `x (B, I)`; `h, c (B, H)` the state, replaced by the next one; `gates, tmp (B, 4H)` scratch;
    /// `h16 (H)` scratch for the bf16 copy of `h`.
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &self, pair: &Pair, x: &[f32], batch: usize, h: &mut [f32], c: &mut [f32], gates: &mut [f32], tmp: &mut [f32],
        h16: &mut [u16], sc: &mut Scratch,
    ) {
        let (i, hd) = (self.input, self.hidden);
        let h4 = 4 * hd;
        assert!(
            x.len() == batch * i && h.len() == batch * hd && c.len() == batch * hd && gates.len() == batch * h4,
            "runtime lstm: shapes (B={batch}, I={i}, H={hd})"
        );
        if batch == 1 {
            let bf16 = !self.w_ih16.is_empty();
            let (x16, hh16) = (narrow(x, bf16, &mut sc.x16), narrow(h, bf16, h16));
            let parts = if h4 * (i + hd) * 4 >= PAR_MIN_BYTES { pair.threads() } else { 1 };
            let tp = SendPtr::new(tmp);
            let hr: &[f32] = h;
            run_rows(pair, parts, h4, 16, 1, gates, |r, gh| {
                gemv_rows(&self.w_ih, &self.w_ih16, r.clone(), i, x, x16, gh);
                if bf16 {
                    // tmp's rows r, disjoint like gates'.
                    let th = unsafe { tp.slice(r.start, r.len()) };
                    gemv_bf16(Par::Seq, r.len(), hd, &self.w_hh16[r.start * hd..], hd, hh16, th);
                    crate::kernels::vec::axpy(1.0, th, gh);
                } else {
                    let n = r.len();
                    sgemm(
                        Par::Seq,
                        Trans::N,
                        Trans::T,
                        1,
                        n,
                        hd,
                        1.0,
                        hr,
                        hd,
                        &self.w_hh[r.start * hd..],
                        hd,
                        1.0,
                        gh,
                        n,
                    );
                }
            });
            crate::kernels::fused::lstm_cell_rows(gates, &self.b_ih, &self.b_hh, c, h);
        } else {
            let flops = 2.0 * (batch * h4 * (i + hd)) as f64;
            let parts = if flops >= PAR_MIN_FLOPS { pair.threads() } else { 1 };
            // Section 1: the gate pre-activations, by columns (each part streams its half of both matrices).
            let gp = SendPtr::new(gates);
            let hr: &[f32] = h;
            pair.run(parts, &|t| {
                let cols = split_aligned(h4, parts, self.w_ihp.nr(), t);
                if cols.is_empty() {
                    return;
                }
                // Each part writes only its columns of gates (B rows of stride 4H, asserted above).
                unsafe {
                    sgemm_packed_cols(Trans::N, batch, cols.clone(), 1.0, x, i, &self.w_ihp, 0.0, gp.ptr(), h4);
                    sgemm_packed_cols(Trans::N, batch, cols, 1.0, hr, hd, &self.w_hhp, 1.0, gp.ptr(), h4);
                }
            });
            // Section 2: the cell update, by rows (it rewrites h, which section 1 read in full).
            let (hp, cp) = (SendPtr::new(h), SendPtr::new(c));
            run_rows(pair, parts, batch, 1, h4, gates, |r, gh| {
                let n = r.len();
                // Each part rewrites only its own rows of h and c.
                let (hh, ch) = unsafe { (hp.slice(r.start * hd, n * hd), cp.slice(r.start * hd, n * hd)) };
                crate::kernels::fused::lstm_cell_rows(gh, &self.b_ih, &self.b_hh, ch, hh);
            });
        }
    }
}
