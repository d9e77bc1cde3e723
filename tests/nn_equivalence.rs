//! Layers against independent formulations of the same function: the blended-expert layer's two paths, the
//! DFT basis against a naive O(T²) DFT in f64, the im2col convolution against direct loops, the LSTM's
//! sequence API against its step API, batch-norm running statistics against PyTorch's update rule, and the
//! PAE heads on signals whose frequency, amplitude and offset are known in closed form.

use phasewise::nn::batchnorm::{BatchNorm1d, BatchNormCache};
use phasewise::nn::conv1d::{Conv1d, Conv1dCache, Padding};
use phasewise::nn::dft::Dft;
use phasewise::nn::expert_linear::{BlendScratch, ExpertLinear, ExpertLinearCache};
use phasewise::nn::lstm::{LstmCell, LstmSeqCache};
use phasewise::nn::phase::{PaeHeads, PaeHeadsCache, SpectrumHeads};
use phasewise::nn::Mode;
use phasewise::params::Params;
use phasewise::rng::Rng;

fn randn(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.normal()).collect()
}

/// `max |a - b| / max(1, |b|)` over the entries.
fn max_rel(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(&x, &y)| (x as f64 - y as f64).abs() / (y as f64).abs().max(1.0)).fold(0.0, f64::max)
}

/// Output blending (one GEMM for the batch, then Σ_k ω_k u_k) and weight blending (W(ω) = Σ ω_k W_k, then a
/// matvec) are the same function for one linear layer; they differ only in summation order, so the results
/// agree to f32 rounding (1e-5 relative on values of order 1, with In = 263 terms per dot product).
#[test]
fn expert_linear_output_and_weight_blending_agree() {
    let (bsz, k, i, o) = (5, 8, 263, 64);
    let mut rng = Rng::new(3);
    let mut p = Params::new();
    let layer = ExpertLinear::new(&mut p, "moe", k, i, o, &mut rng);
    let x = randn(&mut rng, bsz * i);
    // Softmax-like coefficients: positive, summing to 1 per sample.
    let mut omega: Vec<f32> = (0..bsz * k).map(|_| rng.uniform() + 0.01).collect();
    for row in omega.chunks_exact_mut(k) {
        let s: f32 = row.iter().sum();
        row.iter_mut().for_each(|v| *v /= s);
    }
    let mut cache = ExpertLinearCache::default();
    let mut y_out = vec![0.0; bsz * o];
    layer.forward(&p, &x, &omega, bsz, &mut y_out, &mut cache, Mode::Eval);
    let mut scratch = BlendScratch::default();
    let mut y_w = vec![0.0; bsz * o];
    for s in 0..bsz {
        layer.infer_blended(
            &p,
            &x[s * i..(s + 1) * i],
            &omega[s * k..(s + 1) * k],
            &mut y_w[s * o..(s + 1) * o],
            &mut scratch,
        );
    }
    let err = max_rel(&y_w, &y_out);
    assert!(err < 1e-5, "weight-blended and output-blended differ by {err:e}");
    // And both equal the definition Σ_k ω_k (W_k x + b_k), computed here in f64.
    let (w, b) = (p.value(layer.w), p.value(layer.b));
    let mut y_ref = vec![0.0f32; bsz * o];
    for s in 0..bsz {
        for oo in 0..o {
            let mut acc = 0.0f64;
            for kk in 0..k {
                let row = &w[(kk * o + oo) * i..(kk * o + oo + 1) * i];
                let u: f64 = row.iter().zip(&x[s * i..(s + 1) * i]).map(|(&a, &c)| a as f64 * c as f64).sum::<f64>()
                    + b[kk * o + oo] as f64;
                acc += omega[s * k + kk] as f64 * u;
            }
            y_ref[s * o + oo] = acc as f32;
        }
    }
    assert!(max_rel(&y_out, &y_ref) < 1e-5, "output-blended vs f64 definition: {:e}", max_rel(&y_out, &y_ref));
}

/// The basis-GEMM DFT against the defining sum `c_k = Σ_t x_t e^{-2πi kt/T}` evaluated in f64, at the PAE's
/// T = 61 and at an even T. Entries are sums of 61 terms of order 1, so f32 agreement is ~1e-5 absolute.
#[test]
fn dft_matches_naive_dft() {
    for (rows, t) in [(7usize, 61usize), (3, 8), (2, 1)] {
        let mut rng = Rng::new(4);
        let x = randn(&mut rng, rows * t);
        let dft = Dft::new(t);
        let nk = dft.nk;
        let mut spec = vec![0.0; rows * dft.spec_len()];
        dft.forward(&x, rows, &mut spec);
        for r in 0..rows {
            for k in 0..nk {
                let (mut re, mut im) = (0.0f64, 0.0f64);
                for ti in 0..t {
                    let ang = 2.0 * std::f64::consts::PI * (k * ti) as f64 / t as f64;
                    re += x[r * t + ti] as f64 * ang.cos();
                    im -= x[r * t + ti] as f64 * ang.sin();
                }
                let (gr, gi) = (spec[r * 2 * nk + k] as f64, spec[r * 2 * nk + nk + k] as f64);
                assert!(
                    (gr - re).abs() < 2e-5 && (gi - im).abs() < 2e-5,
                    "T={t} row {r} k={k}: ({gr}, {gi}) vs ({re}, {im})"
                );
            }
        }
    }
}

/// im2col + GEMM against the direct definition `y[o,t] = b[o] + Σ_{c,k} W[o,c,k] x[c, t + k - pad]`, for
/// the PAE's whole-window kernel (T = K = 61, 'same') and a 'valid' style-encoder shape.
#[test]
fn conv1d_matches_direct_loops() {
    for (bsz, c_in, c_out, t, k, padding) in
        [(2usize, 5usize, 3usize, 61usize, 61usize, Padding::Same), (3, 4, 6, 20, 5, Padding::Valid)]
    {
        let mut rng = Rng::new(5);
        let mut p = Params::new();
        let conv = Conv1d::new(&mut p, "c", c_in, c_out, k, padding, &mut rng);
        let mut cache = Conv1dCache::default();
        let t_out = conv.t_out(t);
        let x = randn(&mut rng, bsz * c_in * t);
        let mut y = vec![0.0; bsz * c_out * t_out];
        conv.forward(&p, &x, bsz, t, &mut y, &mut cache, Mode::Eval);
        let (w, b) = (p.value(conv.w), p.value(conv.b));
        let pad = conv.pad() as isize;
        let mut y_ref = vec![0.0f32; y.len()];
        for s in 0..bsz {
            for o in 0..c_out {
                for to in 0..t_out {
                    let mut acc = b[o] as f64;
                    for c in 0..c_in {
                        for kk in 0..k {
                            let src = to as isize + kk as isize - pad;
                            if src >= 0 && (src as usize) < t {
                                acc += w[(o * c_in + c) * k + kk] as f64 * x[(s * c_in + c) * t + src as usize] as f64;
                            }
                        }
                    }
                    y_ref[(s * c_out + o) * t_out + to] = acc as f32;
                }
            }
        }
        let err = max_rel(&y, &y_ref);
        assert!(err < 1e-5, "conv1d {padding:?} K={k}: max rel err {err:e}");
    }
}

/// The sequence API (input GEMM batched over all steps) and the step API compute the same states and, run
/// backwards with the same output gradients, the same weight and input gradients.
#[test]
fn lstm_sequence_api_matches_step_api() {
    let (bsz, i, h, steps) = (3, 5, 4, 6);
    let mut rng = Rng::new(6);
    let mut p = Params::new();
    let cell = LstmCell::new(&mut p, "lstm", i, h, &mut rng);
    let xs = randn(&mut rng, steps * bsz * i);
    let (h0, c0) = (randn(&mut rng, bsz * h), randn(&mut rng, bsz * h));
    let dhs = randn(&mut rng, steps * bsz * h);
    let n = bsz * h;

    let mut seq = LstmSeqCache::default();
    let mut hs = vec![0.0; steps * n];
    cell.seq_forward(&p, &xs, bsz, &h0, &c0, &mut hs, &mut seq);
    let mut g_seq = p.new_grads();
    let (mut dxs_seq, mut dh0_seq, mut dc0_seq) = (vec![0.0; xs.len()], vec![0.0; n], vec![0.0; n]);
    let zeros = vec![0.0; n];
    cell.seq_backward(&p, &mut g_seq, &mut seq, &dhs, &zeros, &zeros, &mut dxs_seq, &mut dh0_seq, &mut dc0_seq);

    let mut stepc = LstmSeqCache::default();
    let (mut hcur, mut ccur) = (h0.clone(), c0.clone());
    let mut hs_step = Vec::new();
    for t in 0..steps {
        let (mut hn, mut cn) = (vec![0.0; n], vec![0.0; n]);
        cell.step_forward(&p, &xs[t * bsz * i..(t + 1) * bsz * i], bsz, &hcur, &ccur, &mut hn, &mut cn, stepc.step(t));
        hs_step.extend_from_slice(&hn);
        hcur = hn;
        ccur = cn;
    }
    assert!(max_rel(&hs, &hs_step) < 1e-6, "forward: {:e}", max_rel(&hs, &hs_step));
    let mut g_step = p.new_grads();
    let mut dxs_step = vec![0.0; xs.len()];
    let (mut dh, mut dc) = (vec![0.0; n], vec![0.0; n]);
    for t in (0..steps).rev() {
        for (d, &v) in dh.iter_mut().zip(&dhs[t * n..(t + 1) * n]) {
            *d += v;
        }
        let (mut dhp, mut dcp) = (vec![0.0; n], vec![0.0; n]);
        cell.step_backward(
            &p,
            &mut g_step,
            &mut stepc.steps[t],
            &dh,
            &dc,
            &mut dxs_step[t * bsz * i..(t + 1) * bsz * i],
            &mut dhp,
            &mut dcp,
        );
        dh = dhp;
        dc = dcp;
    }
    assert!(max_rel(&dxs_seq, &dxs_step) < 1e-5, "dxs: {:e}", max_rel(&dxs_seq, &dxs_step));
    assert!(max_rel(&dh0_seq, &dh) < 1e-5 && max_rel(&dc0_seq, &dc) < 1e-5, "dh0/dc0 differ");
    assert!(
        max_rel(g_seq.as_slice(), g_step.as_slice()) < 1e-5,
        "weight gradients: {:e}",
        max_rel(g_seq.as_slice(), g_step.as_slice())
    );

    // The sampler's path: the arena defers every step's weight-gradient products, then one GEMM per weight
    // over all steps adds them. Same gradients (the sums only run in another order), into grads that already
    // hold some, to check that it accumulates; and reading the arena before the flush is refused.
    let mut g_deferred = p.new_grads();
    g_deferred.as_mut_slice().fill(0.25);
    assert!(g_deferred.defer_outer_products(), "a fresh arena is not deferring yet");
    assert!(!g_deferred.defer_outer_products(), "a nested start reports that someone else flushes");
    let mut dxs_deferred = vec![0.0; xs.len()];
    let (mut dh, mut dc) = (vec![0.0; n], vec![0.0; n]);
    for t in (0..steps).rev() {
        for (d, &v) in dh.iter_mut().zip(&dhs[t * n..(t + 1) * n]) {
            *d += v;
        }
        let (mut dhp, mut dcp) = (vec![0.0; n], vec![0.0; n]);
        let dx = &mut dxs_deferred[t * bsz * i..(t + 1) * bsz * i];
        cell.step_backward(&p, &mut g_deferred, &mut stepc.steps[t], &dh, &dc, dx, &mut dhp, &mut dcp);
        dh = dhp;
        dc = dcp;
    }
    let read_early = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| g_deferred.norm()));
    assert!(read_early.is_err(), "reading the arena with products pending should panic");
    g_deferred.flush_outer_products(phasewise::kernels::Par::Seq);
    let expected: Vec<f32> = g_step.as_slice().iter().map(|v| v + 0.25).collect();
    let err = max_rel(g_deferred.as_slice(), &expected);
    assert!(err < 1e-5, "deferred weight gradients: {err:e}");
    assert_eq!(dxs_deferred, dxs_step, "the input gradients take the same path and should be identical");
}

/// Running statistics follow PyTorch: `m <- 0.9 m + 0.1 μ`, `v <- 0.9 v + 0.1 σ²_unbiased`, and Eval
/// normalises with them. Input: channel 0 of a (B=2, C=2, T=2) batch holds {1, 2, 3, 4} (mean 2.5, unbiased
/// variance 5/3), channel 1 holds {0, 0, 0, 8} (mean 2, unbiased variance 16).
#[test]
fn batchnorm_running_statistics_follow_pytorch() {
    let mut rng = Rng::new(7);
    let mut p = Params::new();
    let bn = BatchNorm1d::new(&mut p, "bn", 2, &mut rng);
    // layout (B, C, T): sample 0 = [c0: 1 2 | c1: 0 0], sample 1 = [c0: 3 4 | c1: 0 8]
    let x = [1.0f32, 2.0, 0.0, 0.0, 3.0, 4.0, 0.0, 8.0];
    let mut cache = BatchNormCache::default();
    let mut y = [0.0f32; 8];
    bn.forward(&p, &x, 2, 2, &mut y, &mut cache, Mode::Train);
    // Train output: (x - μ)/sqrt(σ²_biased + eps); channel 0 biased variance 1.25, so x=1 -> -1.5/sqrt(1.25 + 1e-5).
    assert!((y[0] as f64 + 1.5 / (1.25f64 + 1e-5).sqrt()).abs() < 1e-6, "train output {}", y[0]);
    bn.update_running_stats(&mut p, &cache);
    let (m, v) = (p.value(bn.running_mean).to_vec(), p.value(bn.running_var).to_vec());
    assert!((m[0] - 0.25).abs() < 1e-6 && (m[1] - 0.2).abs() < 1e-6, "running mean {m:?}");
    assert!(
        (v[0] as f64 - (0.9 + 0.1 * 5.0 / 3.0)).abs() < 1e-6 && (v[1] - (0.9 + 1.6)).abs() < 1e-6,
        "running var {v:?}"
    );
    // Eval uses them: x = 1 in channel 0 -> (1 - 0.25)/sqrt(v0 + eps) (γ = 1, β = 0 at init).
    bn.forward(&p, &x, 2, 2, &mut y, &mut cache, Mode::Eval);
    let want = 0.75 / (v[0] as f64 + 1e-5).sqrt();
    assert!((y[0] as f64 - want).abs() < 1e-6, "eval output {} vs {want}", y[0]);
}

/// A latent that is exactly periodic over the window, `x_t = a cos(2π k0 t/T + φ) + b`, has all its power
/// in bin k0: `|c_k0| = a T/2`. So F = k0 / W, A = 2 |c_k0| / T = a, B = b, whatever φ.
#[test]
fn spectrum_heads_recover_a_pure_tone() {
    let (t, window) = (61usize, 2.0f32);
    let heads = SpectrumHeads::new(t, window);
    let dft = Dft::new(t);
    let cases = [(3usize, 1.7f32, 0.4f32, -0.3f32), (1, 0.5, 1.0, 2.0), (30, 2.0, -0.6, 0.0)];
    let rows = cases.len();
    let mut x = vec![0.0f32; rows * t];
    for (r, &(k0, a, phi, b)) in cases.iter().enumerate() {
        for ti in 0..t {
            let ang = 2.0 * std::f64::consts::PI * (k0 * ti) as f64 / t as f64 + phi as f64;
            x[r * t + ti] = (a as f64 * ang.cos() + b as f64) as f32;
        }
    }
    let mut spec = vec![0.0; rows * dft.spec_len()];
    dft.forward(&x, rows, &mut spec);
    let (mut f, mut amp, mut off) = (vec![0.0; rows], vec![0.0; rows], vec![0.0; rows]);
    heads.frequency_forward(&spec, &mut f);
    heads.amplitude_forward(&spec, &mut amp);
    heads.offset_forward(&spec, &mut off);
    for (r, &(k0, a, _, b)) in cases.iter().enumerate() {
        assert!((f[r] - k0 as f32 / window).abs() < 1e-4, "row {r}: F = {} want {}", f[r], k0 as f32 / window);
        assert!((amp[r] - a).abs() < 1e-4, "row {r}: A = {} want {a}", amp[r]);
        assert!((off[r] - b).abs() < 1e-5, "row {r}: B = {} want {b}", off[r]);
    }
}

/// The composite heads reproduce a latent that is exactly a sinusoid on the explicit time axis, when the
/// phase-shift head is given the answer: with F, A, B from the spectrum and S set by hand, the sinusoid must
/// equal `A sin(2π(F τ + S)) + B`. This pins the time axis: τ runs over linspace(-W/2, W/2, T), so τ = 0 is
/// the centre frame (t = 30 at T = 61) and the reconstruction there is `A sin(2π S) + B`.
#[test]
fn pae_heads_time_axis_is_centred() {
    let (t, window) = (61usize, 2.0f32);
    let mut rng = Rng::new(8);
    let mut p = Params::new();
    let heads = PaeHeads::new(&mut p, "h", 1, t, window, &mut rng);
    assert!(
        (heads.sinusoid.tau[30]).abs() < 1e-7
            && (heads.sinusoid.tau[0] + 1.0).abs() < 1e-7
            && (heads.sinusoid.tau[60] - 1.0).abs() < 1e-7
    );
    let latent: Vec<f32> = (0..2 * t).map(|i| ((i % t) as f32 * 0.3).sin()).collect();
    let mut cache = PaeHeadsCache::default();
    heads.forward(&p, &latent, 2, &mut cache, Mode::Train);
    for r in 0..2 {
        let want = cache.amp[r] * (std::f32::consts::TAU * cache.shift[r]).sin() + cache.offset[r];
        assert!(
            (cache.recon[r * t + 30] - want).abs() < 1e-5,
            "row {r}: centre frame {} vs {want}",
            cache.recon[r * t + 30]
        );
    }
}

/// The ATN block against a direct f64 evaluation of its definition (METHOD §4.3, matching RSMT's `ATNBlock`):
/// G = g(norm_all(s)), H = h(s), q = f(norm(x)), a = softmax_n(G q / sqrt(D)), y = k(Hᵀ a) + x. Two frames
/// share one `prepare`, and the batch of 3 must equal three independent samples.
#[test]
fn style_attention_matches_definition() {
    use phasewise::nn::attention::{AttnFrameCache, AttnSeqCache, StyleAttention};
    let (bsz, n, d) = (3usize, 5usize, 8usize);
    let mut rng = Rng::new(9);
    let mut p = Params::new();
    let attn = StyleAttention::new(&mut p, "atn", d, &mut rng);
    let s = randn(&mut rng, bsz * n * d);
    let xs = [randn(&mut rng, bsz * d), randn(&mut rng, bsz * d)];
    let mut seq = AttnSeqCache::default();
    attn.prepare(&p, &s, bsz, n, &mut seq, Mode::Eval);
    // Linear in f64: y = W x + b with W (out, in).
    let lin = |l: &phasewise::nn::linear::Linear, x: &[f64]| -> Vec<f64> {
        let (w, b) = (p.value(l.w), p.value(l.b.unwrap()));
        (0..d).map(|o| b[o] as f64 + (0..d).map(|i| w[o * d + i] as f64 * x[i]).sum::<f64>()).collect()
    };
    let norm = |x: &[f64]| -> Vec<f64> {
        let m = x.iter().sum::<f64>() / x.len() as f64;
        let v = x.iter().map(|a| (a - m).powi(2)).sum::<f64>() / x.len() as f64;
        x.iter().map(|a| (a - m) / (v + 1e-5).sqrt()).collect()
    };
    for x in &xs {
        let mut fc = AttnFrameCache::default();
        let mut y = vec![0.0; bsz * d];
        attn.frame_forward(&p, &seq, x, bsz, &mut y, &mut fc, Mode::Eval);
        for b in 0..bsz {
            let sb: Vec<f64> = s[b * n * d..(b + 1) * n * d].iter().map(|&v| v as f64).collect();
            let sn = norm(&sb);
            let keys: Vec<Vec<f64>> = (0..n).map(|j| lin(&attn.g, &sn[j * d..(j + 1) * d])).collect();
            let vals: Vec<Vec<f64>> = (0..n).map(|j| lin(&attn.h, &sb[j * d..(j + 1) * d])).collect();
            let xb: Vec<f64> = x[b * d..(b + 1) * d].iter().map(|&v| v as f64).collect();
            let q = lin(&attn.f, &norm(&xb));
            let z: Vec<f64> =
                keys.iter().map(|kj| kj.iter().zip(&q).map(|(a, c)| a * c).sum::<f64>() / (d as f64).sqrt()).collect();
            let zmax = z.iter().cloned().fold(f64::MIN, f64::max);
            let e: Vec<f64> = z.iter().map(|v| (v - zmax).exp()).collect();
            let es: f64 = e.iter().sum();
            let ctx: Vec<f64> = (0..d).map(|i| (0..n).map(|j| e[j] / es * vals[j][i]).sum()).collect();
            let out = lin(&attn.k, &ctx);
            for i in 0..d {
                let want = out[i] + xb[i];
                assert!(
                    (y[b * d + i] as f64 - want).abs() < 1e-4 * want.abs().max(1.0),
                    "sample {b} feature {i}: {} vs {want}",
                    y[b * d + i]
                );
            }
        }
    }
}

/// A first layer skips its input gradient when given an empty `dx`; the parameter gradients must not change.
#[test]
fn empty_dx_skips_only_the_input_gradient() {
    let mut rng = Rng::new(10);
    let mut p = Params::new();
    let conv = Conv1d::new(&mut p, "c", 3, 2, 5, Padding::Same, &mut rng);
    let experts = ExpertLinear::new(&mut p, "e", 3, 4, 2, &mut rng);
    let (bsz, t) = (2, 9);
    let x = randn(&mut rng, bsz * 3 * t);
    let xe = randn(&mut rng, bsz * 4);
    let omega = randn(&mut rng, bsz * 3);
    let (mut cc, mut ce) = (Conv1dCache::default(), ExpertLinearCache::default());
    let (mut y, mut ye) = (vec![0.0; bsz * 2 * t], vec![0.0; bsz * 2]);
    conv.forward(&p, &x, bsz, t, &mut y, &mut cc, Mode::Train);
    experts.forward(&p, &xe, &omega, bsz, &mut ye, &mut ce, Mode::Train);
    let (dy, dye) = (randn(&mut rng, y.len()), randn(&mut rng, ye.len()));
    let (mut g_full, mut g_skip) = (p.new_grads(), p.new_grads());
    let (mut dx, mut dxe, mut dom) = (vec![0.0; x.len()], vec![0.0; xe.len()], vec![0.0; omega.len()]);
    conv.backward(&p, &mut g_full, &mut cc, &dy, &mut dx);
    experts.backward(&p, &mut g_full, &mut ce, &dye, &mut dxe, &mut dom);
    let mut dom2 = vec![0.0; omega.len()];
    conv.backward(&p, &mut g_skip, &mut cc, &dy, &mut []);
    experts.backward(&p, &mut g_skip, &mut ce, &dye, &mut [], &mut dom2);
    assert_eq!(g_full.as_slice(), g_skip.as_slice());
    assert_eq!(dom, dom2);
    assert!(
        dx.iter().any(|&v| v != 0.0) && dxe.iter().any(|&v| v != 0.0),
        "the full path must produce input gradients"
    );
}

/// The documented singular points: a channel with no oscillation (D = Σ_k p_k = 0) gives F = A = 0 with zero
/// gradient instead of 0/0, and atan2 at the origin gives S = 0 with zero gradient; nothing becomes NaN.
#[test]
fn phase_heads_singular_points_are_finite() {
    use phasewise::nn::phase::{phase_angle_backward, phase_angle_forward};
    let heads = SpectrumHeads::new(9, 2.0);
    // One row: only the DC term is non-zero (a constant latent of 0.5 over 9 frames: Re c_0 = 4.5).
    let mut spec = vec![0.0f32; 2 * heads.nk];
    spec[0] = 4.5;
    let (mut f, mut a, mut b) = ([1.0f32], [1.0f32], [0.0f32]);
    heads.frequency_forward(&spec, &mut f);
    heads.amplitude_forward(&spec, &mut a);
    heads.offset_forward(&spec, &mut b);
    assert_eq!((f[0], a[0]), (0.0, 0.0));
    assert!((b[0] - 0.5).abs() < 1e-7, "offset {}", b[0]);
    let mut dspec = vec![0.0f32; spec.len()];
    heads.frequency_backward(&spec, &[1.0], &mut dspec);
    heads.amplitude_backward(&spec, &[1.0], &mut dspec);
    assert!(dspec.iter().all(|&v| v == 0.0), "{dspec:?}");
    let mut s = [1.0f32];
    phase_angle_forward(&[0.0, 0.0], &mut s);
    let mut dsxy = [0.0f32; 2];
    phase_angle_backward(&[0.0, 0.0], &[1.0], &mut dsxy);
    assert_eq!((s[0], dsxy), (0.0, [0.0, 0.0]));
}

/// Outputs and every gradient of a layer run twice on the same inputs: once with plain GEMMs (`plain`) and
/// once after `prepack` (`packed`).
fn run_both<F: FnMut(&Params) -> Vec<Vec<f32>>>(p: &Params, prepack: impl Fn(&mut Params), mut run: F) {
    let plain = run(p);
    let mut pp = p.clone();
    prepack(&mut pp);
    let packed = run(&pp);
    for (k, (a, b)) in packed.iter().zip(&plain).enumerate() {
        assert!(!a.is_empty());
        // Both add the same products over the same KC blocks, but fold them into an accumulating C (beta = 1)
        // at different points, so the last bits may differ: measured 1.2e-6 at most (the LSTM's dx, 1024-term
        // sums starting from a non-zero dx). 1e-5 is about 8x that; a wrong operand, a dropped
        // beta or a stale pack is off by O(1) (the planted bugs gave 2.0 and a shape panic).
        let e = max_rel(a, b);
        assert!(e <= 1e-5, "output {k}: prepacked and plain products differ by {e:.2e}");
    }
}

/// `Params::prepack_matrix` changes how the weight products run, not what they compute: Linear, the LSTM
/// step and the blended experts (forward, weight and input gradients) agree with and without packs, at a
/// training batch (16 rows) and at the edge shapes (1 row, sizes that are not multiples of the tile).
#[test]
fn prepacked_weights_give_the_same_products() {
    use phasewise::nn::linear::{Linear, LinearCache};
    use phasewise::nn::lstm::LstmSeqCache;
    for &(bsz, i, o) in &[(16usize, 256usize, 256usize), (1, 37, 70), (13, 100, 33)] {
        let mut rng = Rng::new(11 + bsz as u64);
        let mut p = Params::new();
        let lin = Linear::new(&mut p, "lin", i, o, &mut rng);
        let cell = LstmCell::new(&mut p, "lstm", i, o, &mut rng);
        let moe = ExpertLinear::new(&mut p, "moe", 4, i, o, &mut rng);
        let x = randn(&mut rng, bsz * i);
        let dy = randn(&mut rng, bsz * o);
        let (h0, c0) = (randn(&mut rng, bsz * o), randn(&mut rng, bsz * o));
        let omega: Vec<f32> = (0..bsz * 4).map(|_| 0.25).collect();
        // Backward accumulates: the input gradients start non-zero, so a product that overwrote them would show.
        let (dx0, dxo0) = (randn(&mut rng, bsz * i), randn(&mut rng, bsz * o));
        run_both(
            &p,
            |pp| {
                lin.prepack(pp);
                cell.prepack(pp);
                moe.prepack(pp);
            },
            |pp| {
                let mut g = pp.new_grads();
                let (mut y, mut dx, mut c) = (vec![0.0; bsz * o], dx0.clone(), LinearCache::default());
                lin.forward(pp, &x, bsz, &mut y, &mut c, Mode::Train);
                lin.backward(pp, &mut g, &c, &dy, &mut dx);
                let mut seq = LstmSeqCache::default();
                let (mut h, mut cc) = (vec![0.0; bsz * o], vec![0.0; bsz * o]);
                cell.step_forward(pp, &x, bsz, &h0, &c0, &mut h, &mut cc, seq.step(0));
                let (mut dxl, mut dh0, mut dc0) = (dx0.clone(), dxo0.clone(), vec![0.0; bsz * o]);
                cell.step_backward(pp, &mut g, seq.step(0), &dy, &dy, &mut dxl, &mut dh0, &mut dc0);
                let (mut ye, mut dxe, mut dom) = (vec![0.0; bsz * o], dx0.clone(), vec![0.0; bsz * 4]);
                let mut ec = ExpertLinearCache::default();
                moe.forward(pp, &x, &omega, bsz, &mut ye, &mut ec, Mode::Train);
                moe.backward(pp, &mut g, &mut ec, &dy, &mut dxe, &mut dom);
                vec![y, dx, h, cc, dxl, dh0, ye, dxe, dom, g.as_slice().to_vec()]
            },
        );
    }
}

/// A pack never outlives its weights: any mutable access to the values drops every pack, so a layer reads the
/// new weights (here: a Linear whose weights are zeroed after packing outputs its bias only).
#[test]
fn changing_the_weights_drops_their_packs() {
    use phasewise::nn::linear::{Linear, LinearCache};
    let mut rng = Rng::new(5);
    let mut p = Params::new();
    let lin = Linear::new(&mut p, "lin", 40, 24, &mut rng);
    lin.prepack(&mut p);
    assert!(p.packs(lin.w).is_some());
    p.value_mut(lin.w).fill(0.0);
    assert!(p.packs(lin.w).is_none(), "value_mut kept a stale pack");
    let x = randn(&mut rng, 3 * 40);
    let mut y = vec![0.0; 3 * 24];
    lin.forward(&p, &x, 3, &mut y, &mut LinearCache::default(), Mode::Eval);
    let bias = p.value(lin.b.expect("a bias")).to_vec();
    for row in y.chunks_exact(24) {
        assert_eq!(row, &bias[..]);
    }
    lin.prepack(&mut p);
    p.as_mut_slice()[0] = 1.0;
    assert!(p.packs(lin.w).is_none(), "as_mut_slice kept a stale pack");
}
