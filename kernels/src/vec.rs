//! Vector kernels: elementwise activations (forward and backward), bias, reductions, row softmax.
//!
//! Each kernel is one generic body over [`Simd`] (`*_g` below), instantiated for AVX-512, AVX2 and the scalar
//! oracle. `name(..)` runs on [`crate::isa()`]; `name_isa(isa, ..)` forces a path (tests compare every path
//! against the scalar one, and the scalar one against f64 maths). Tails shorter than a vector use masked
//! loads/stores, so every length is handled by the same code.
//!
//! Conventions: slices given together must have equal lengths (asserted: a shape-contract violation is a
//! programmer error). Backward kernels **accumulate** into `dx` (`dx += ...`), never assign. Transcendentals
//! use the exp of [`crate::simd`] (max error about 1-2 ulp, see `exp_family_accuracy_vs_f64`).
//! Reductions (`dot`, `sum`, softmax row sums) are accumulated in f32 lanes, so their rounding differs from a
//! sequential sum by O(n eps sum|x|).

use crate::simd::{exp_nonpos, expm1_nonpos, isa_fns, Simd};
use crate::Isa;

/// Load `cnt <= LANES` floats (masked when short), zero-filled.
#[inline(always)]
pub(crate) unsafe fn ld<S: Simd>(p: *const f32, cnt: usize) -> S::V {
    if cnt == S::LANES {
        S::load(p)
    } else {
        S::load_partial(p, cnt, 0.0)
    }
}

/// Store `cnt <= LANES` floats (masked when short).
#[inline(always)]
pub(crate) unsafe fn st<S: Simd>(p: *mut f32, cnt: usize, v: S::V) {
    if cnt == S::LANES {
        S::store(p, v)
    } else {
        S::store_partial(p, cnt, v)
    }
}

/// `for (i, cnt) in vector chunks of 0..n { body }`, the tail chunk shorter.
macro_rules! chunks {
    ($S:ty, $n:expr, |$i:ident, $cnt:ident| $body:block) => {{
        let n = $n;
        let mut $i = 0usize;
        while $i < n {
            let $cnt = (n - $i).min(<$S as Simd>::LANES);
            $body
            $i += $cnt;
        }
    }};
}

fn same_len(what: &str, a: usize, b: usize) {
    assert_eq!(a, b, "{what}: slices of different lengths ({a} vs {b})");
}

/// `dx[0..cnt] += dy[0..cnt] * d` (one FMA): the chain-rule store of every elementwise backward.
#[inline(always)]
unsafe fn add_scaled<S: Simd>(dx: *mut f32, dy: *const f32, cnt: usize, d: S::V) {
    st::<S>(dx, cnt, S::fma(ld::<S>(dy, cnt), d, ld::<S>(dx, cnt)));
}

// The activations of one vector, shared by the slice kernels below and the fused epilogues of `crate::fused`.

/// ELU (alpha = 1): `v` for v > 0, `expm1(v)` otherwise.
#[inline(always)]
pub(crate) unsafe fn elu<S: Simd>(v: S::V) -> S::V {
    // min(0, v) keeps a NaN v (x86 min returns its second operand on NaN).
    let neg = expm1_nonpos::<S>(S::min(S::zero(), v));
    S::select(S::gt(v, S::zero()), v, neg)
}

/// tanh, as `-e / (e + 2)` with `e = expm1(-2|v|)`, sign restored; NaN stays NaN.
#[inline(always)]
pub(crate) unsafe fn tanh<S: Simd>(v: S::V) -> S::V {
    let e = expm1_nonpos::<S>(S::mul(S::splat(-2.0), S::abs(v)));
    let t = S::div(S::sub(S::zero(), e), S::add(e, S::splat(2.0)));
    let t = S::select(S::lt(v, S::zero()), S::sub(S::zero(), t), t);
    S::select(S::is_nan(v), v, t)
}

/// Logistic sigmoid, as `1/(1+e)` for v >= 0 and `e/(1+e)` for v < 0 with `e = exp(-|v|)`.
#[inline(always)]
pub(crate) unsafe fn sigmoid<S: Simd>(v: S::V) -> S::V {
    let one = S::splat(1.0);
    let e = exp_nonpos::<S>(S::sub(S::zero(), S::abs(v)));
    let num = S::select(S::lt(v, S::zero()), e, one);
    S::div(num, S::add(one, e))
}

/// PLU with `va = splat(alpha)`, `vc = splat(c)`: `max(alpha (v + c) - c, min(alpha (v - c) + c, v))`.
#[inline(always)]
pub(crate) unsafe fn plu<S: Simd>(va: S::V, vc: S::V, v: S::V) -> S::V {
    let lo = S::sub(S::mul(va, S::add(v, vc)), vc);
    let hi = S::add(S::mul(va, S::sub(v, vc)), vc);
    S::max(lo, S::min(hi, v))
}

/// An elementwise activation as a type, so that its slice kernels are one generic body each ([`map_g`],
/// [`bwd_from_output_g`]): static calls only, inlined into each path's entry point like the [`Simd`] methods.
trait Activation {
    /// The activation of one vector.
    unsafe fn value<S: Simd>(v: S::V) -> S::V;
}

/// An activation whose derivative is a function of its output `y`.
trait SlopeFromOutput: Activation {
    unsafe fn slope<S: Simd>(y: S::V) -> S::V;
}

struct Elu;
struct Tanh;
struct Sigmoid;
struct Relu;

impl Activation for Elu {
    #[inline(always)]
    unsafe fn value<S: Simd>(v: S::V) -> S::V {
        elu::<S>(v)
    }
}

impl Activation for Tanh {
    #[inline(always)]
    unsafe fn value<S: Simd>(v: S::V) -> S::V {
        tanh::<S>(v)
    }
}

impl SlopeFromOutput for Tanh {
    /// `1 - y^2`
    #[inline(always)]
    unsafe fn slope<S: Simd>(y: S::V) -> S::V {
        S::fma(S::sub(S::zero(), y), y, S::splat(1.0))
    }
}

impl Activation for Sigmoid {
    #[inline(always)]
    unsafe fn value<S: Simd>(v: S::V) -> S::V {
        sigmoid::<S>(v)
    }
}

impl SlopeFromOutput for Sigmoid {
    /// `y (1 - y)`
    #[inline(always)]
    unsafe fn slope<S: Simd>(y: S::V) -> S::V {
        S::mul(y, S::sub(S::splat(1.0), y))
    }
}

impl Activation for Relu {
    /// `max(0, v)`
    #[inline(always)]
    unsafe fn value<S: Simd>(v: S::V) -> S::V {
        S::max(S::zero(), v)
    }
}

/// `y = A(x)` elementwise: the body of the forward kernels without parameters.
#[inline(always)]
unsafe fn map_g<S: Simd, A: Activation>(what: &str, x: &[f32], y: &mut [f32]) {
    same_len(what, x.len(), y.len());
    let (xp, yp) = (x.as_ptr(), y.as_mut_ptr());
    chunks!(S, y.len(), |i, c| {
        st::<S>(yp.add(i), c, A::value::<S>(ld::<S>(xp.add(i), c)));
    });
}

/// `dx += dy * A'` with `A'` from the forward output `y`: the body of the tanh and sigmoid backward kernels.
/// `what` names the `y` and `dy` arguments in the length asserts.
#[inline(always)]
unsafe fn bwd_from_output_g<S: Simd, A: SlopeFromOutput>(what: [&str; 2], y: &[f32], dy: &[f32], dx: &mut [f32]) {
    let n = dx.len();
    same_len(what[0], y.len(), n);
    same_len(what[1], dy.len(), n);
    let (yp, gp, dp) = (y.as_ptr(), dy.as_ptr(), dx.as_mut_ptr());
    chunks!(S, n, |i, c| {
        add_scaled::<S>(dp.add(i), gp.add(i), c, A::slope::<S>(ld::<S>(yp.add(i), c)));
    });
}

macro_rules! public {
    ($(#[$m:meta])* fn $name:ident / $isa_name:ident => $body:ident ( $($arg:ident : $ty:ty),* ) $(-> $ret:ty)?) => {
        $(#[$m])*
        pub fn $name($($arg: $ty),*) $(-> $ret)? { $isa_name(crate::isa(), $($arg),*) }
        isa_fns!(
            /// The kernel of the same name without `_isa`, on a forced path (panics if the CPU lacks it).
            pub fn $isa_name => $body($($arg: $ty),*) $(-> $ret)?
        );
    };
}

public!(
    /// `y += alpha * x`
    fn axpy / axpy_isa => axpy_g(alpha: f32, x: &[f32], y: &mut [f32])
);
#[inline(always)]
unsafe fn axpy_g<S: Simd>(alpha: f32, x: &[f32], y: &mut [f32]) {
    same_len("axpy", x.len(), y.len());
    let (xp, yp, va) = (x.as_ptr(), y.as_mut_ptr(), S::splat(alpha));
    chunks!(S, y.len(), |i, c| {
        st::<S>(yp.add(i), c, S::fma(va, ld::<S>(xp.add(i), c), ld::<S>(yp.add(i), c)));
    });
}

public!(
    /// `x *= alpha`
    fn scale / scale_isa => scale_g(alpha: f32, x: &mut [f32])
);
#[inline(always)]
unsafe fn scale_g<S: Simd>(alpha: f32, x: &mut [f32]) {
    let (xp, va) = (x.as_mut_ptr(), S::splat(alpha));
    chunks!(S, x.len(), |i, c| {
        st::<S>(xp.add(i), c, S::mul(va, ld::<S>(xp.add(i), c)));
    });
}

public!(
    /// Dot product, accumulated in f32 lanes (four vector accumulators).
    fn dot / dot_isa => dot_g(x: &[f32], y: &[f32]) -> f32
);
#[inline(always)]
unsafe fn dot_g<S: Simd>(x: &[f32], y: &[f32]) -> f32 {
    same_len("dot", x.len(), y.len());
    let (xp, yp, n, l) = (x.as_ptr(), y.as_ptr(), x.len(), S::LANES);
    let mut acc = [S::zero(); 4];
    let mut i = 0;
    while i + 4 * l <= n {
        for (q, a) in acc.iter_mut().enumerate() {
            *a = S::fma(S::load(xp.add(i + q * l)), S::load(yp.add(i + q * l)), *a);
        }
        i += 4 * l;
    }
    chunks!(S, n - i, |j, c| {
        acc[0] = S::fma(ld::<S>(xp.add(i + j), c), ld::<S>(yp.add(i + j), c), acc[0]);
    });
    S::reduce_sum(S::add(S::add(acc[0], acc[1]), S::add(acc[2], acc[3])))
}

public!(
    /// Sum of all elements, accumulated in f32 lanes.
    fn sum / sum_isa => sum_g(x: &[f32]) -> f32
);
#[inline(always)]
unsafe fn sum_g<S: Simd>(x: &[f32]) -> f32 {
    let (xp, n, l) = (x.as_ptr(), x.len(), S::LANES);
    let mut acc = [S::zero(); 4];
    let mut i = 0;
    while i + 4 * l <= n {
        for (q, a) in acc.iter_mut().enumerate() {
            *a = S::add(S::load(xp.add(i + q * l)), *a);
        }
        i += 4 * l;
    }
    chunks!(S, n - i, |j, c| {
        acc[0] = S::add(ld::<S>(xp.add(i + j), c), acc[0]);
    });
    S::reduce_sum(S::add(S::add(acc[0], acc[1]), S::add(acc[2], acc[3])))
}

public!(
    /// Add `bias` (length `cols`) to every row of the row-major `rows x cols` matrix `y`.
    fn add_bias_rows / add_bias_rows_isa => add_bias_rows_g(y: &mut [f32], bias: &[f32])
);
#[inline(always)]
unsafe fn add_bias_rows_g<S: Simd>(y: &mut [f32], bias: &[f32]) {
    let rows = row_count("add_bias_rows", y.len(), bias.len());
    for r in 0..rows {
        add_into::<S>(y.as_mut_ptr().add(r * bias.len()), bias.as_ptr(), bias.len());
    }
}

/// Rows of a matrix of `len` elements with `cols` columns (asserting it is one).
pub(crate) fn row_count(what: &str, len: usize, cols: usize) -> usize {
    if cols == 0 {
        assert!(len == 0, "{what}: zero columns for a non-empty matrix");
        return 0;
    }
    assert!(len.is_multiple_of(cols), "{what}: {len} elements are not rows of {cols}");
    len / cols
}

/// `dst[0..n] += src[0..n]`.
#[inline(always)]
unsafe fn add_into<S: Simd>(dst: *mut f32, src: *const f32, n: usize) {
    chunks!(S, n, |j, c| {
        st::<S>(dst.add(j), c, S::add(ld::<S>(dst.add(j), c), ld::<S>(src.add(j), c)));
    });
}

public!(
    /// `db += column sums of dy` (dy row-major with `db.len()` columns).
    fn sum_rows_into / sum_rows_into_isa => sum_rows_into_g(dy: &[f32], db: &mut [f32])
);
#[inline(always)]
unsafe fn sum_rows_into_g<S: Simd>(dy: &[f32], db: &mut [f32]) {
    let rows = row_count("sum_rows_into", dy.len(), db.len());
    for r in 0..rows {
        add_into::<S>(db.as_mut_ptr(), dy.as_ptr().add(r * db.len()), db.len());
    }
}

public!(
    /// ELU (alpha = 1): `y = x` for x > 0, `exp(x) - 1` otherwise (expm1, accurate near 0).
    fn elu_fwd / elu_fwd_isa => elu_fwd_g(x: &[f32], y: &mut [f32])
);
#[inline(always)]
unsafe fn elu_fwd_g<S: Simd>(x: &[f32], y: &mut [f32]) {
    map_g::<S, Elu>("elu_fwd", x, y)
}

public!(
    /// `dx += dy * elu'(x)`, with `elu'(x) = 1` for x > 0 and `y + 1` otherwise (y = forward output).
    fn elu_bwd / elu_bwd_isa => elu_bwd_g(x: &[f32], y: &[f32], dy: &[f32], dx: &mut [f32])
);
#[inline(always)]
unsafe fn elu_bwd_g<S: Simd>(x: &[f32], y: &[f32], dy: &[f32], dx: &mut [f32]) {
    let n = dx.len();
    same_len("elu_bwd x", x.len(), n);
    same_len("elu_bwd y", y.len(), n);
    same_len("elu_bwd dy", dy.len(), n);
    let (xp, yp, gp, dp, one) = (x.as_ptr(), y.as_ptr(), dy.as_ptr(), dx.as_mut_ptr(), S::splat(1.0));
    chunks!(S, n, |i, c| {
        let v = ld::<S>(xp.add(i), c);
        let d = S::select(S::gt(v, S::zero()), one, S::add(ld::<S>(yp.add(i), c), one));
        add_scaled::<S>(dp.add(i), gp.add(i), c, d);
    });
}

public!(
    /// tanh, as `-e / (e + 2)` with `e = expm1(-2|x|)`, sign restored (accurate near 0 and saturating).
    fn tanh_fwd / tanh_fwd_isa => tanh_fwd_g(x: &[f32], y: &mut [f32])
);
#[inline(always)]
unsafe fn tanh_fwd_g<S: Simd>(x: &[f32], y: &mut [f32]) {
    map_g::<S, Tanh>("tanh_fwd", x, y)
}

public!(
    /// `dx += dy * (1 - y^2)`
    fn tanh_bwd / tanh_bwd_isa => tanh_bwd_g(y: &[f32], dy: &[f32], dx: &mut [f32])
);
#[inline(always)]
unsafe fn tanh_bwd_g<S: Simd>(y: &[f32], dy: &[f32], dx: &mut [f32]) {
    bwd_from_output_g::<S, Tanh>(["tanh_bwd y", "tanh_bwd dy"], y, dy, dx)
}

public!(
    /// Logistic sigmoid, as `1/(1+e)` for x >= 0 and `e/(1+e)` for x < 0 with `e = exp(-|x|)` (accurate in both
    /// tails).
    fn sigmoid_fwd / sigmoid_fwd_isa => sigmoid_fwd_g(x: &[f32], y: &mut [f32])
);
#[inline(always)]
unsafe fn sigmoid_fwd_g<S: Simd>(x: &[f32], y: &mut [f32]) {
    map_g::<S, Sigmoid>("sigmoid_fwd", x, y)
}

public!(
    /// `dx += dy * y (1 - y)`
    fn sigmoid_bwd / sigmoid_bwd_isa => sigmoid_bwd_g(y: &[f32], dy: &[f32], dx: &mut [f32])
);
#[inline(always)]
unsafe fn sigmoid_bwd_g<S: Simd>(y: &[f32], dy: &[f32], dx: &mut [f32]) {
    bwd_from_output_g::<S, Sigmoid>(["sigmoid_bwd y", "sigmoid_bwd dy"], y, dy, dx)
}

public!(
    /// ReLU (NaN stays NaN).
    fn relu_fwd / relu_fwd_isa => relu_fwd_g(x: &[f32], y: &mut [f32])
);
#[inline(always)]
unsafe fn relu_fwd_g<S: Simd>(x: &[f32], y: &mut [f32]) {
    map_g::<S, Relu>("relu_fwd", x, y)
}

public!(
    /// `dx += dy * [x > 0]`
    fn relu_bwd / relu_bwd_isa => relu_bwd_g(x: &[f32], dy: &[f32], dx: &mut [f32])
);
#[inline(always)]
unsafe fn relu_bwd_g<S: Simd>(x: &[f32], dy: &[f32], dx: &mut [f32]) {
    let n = dx.len();
    same_len("relu_bwd x", x.len(), n);
    same_len("relu_bwd dy", dy.len(), n);
    let (xp, gp, dp) = (x.as_ptr(), dy.as_ptr(), dx.as_mut_ptr());
    chunks!(S, n, |i, c| {
        let g = S::select(S::gt(ld::<S>(xp.add(i), c), S::zero()), ld::<S>(gp.add(i), c), S::zero());
        st::<S>(dp.add(i), c, S::add(ld::<S>(dp.add(i), c), g));
    });
}

public!(
    /// PLU: `y = max(alpha (x + c) - c, min(alpha (x - c) + c, x))`.
    fn plu_fwd / plu_fwd_isa => plu_fwd_g(alpha: f32, c: f32, x: &[f32], y: &mut [f32])
);
#[inline(always)]
unsafe fn plu_fwd_g<S: Simd>(alpha: f32, c: f32, x: &[f32], y: &mut [f32]) {
    same_len("plu_fwd", x.len(), y.len());
    let (xp, yp, va, vc) = (x.as_ptr(), y.as_mut_ptr(), S::splat(alpha), S::splat(c));
    chunks!(S, y.len(), |i, cnt| {
        st::<S>(yp.add(i), cnt, plu::<S>(va, vc, ld::<S>(xp.add(i), cnt)));
    });
}

public!(
    /// PLU backward: `dx += dy * dy/dx`; returns `(dL/dalpha, dL/dc)` summed over the elements (caller
    /// accumulates). Regions: `x > c` (slope alpha), else `x < -c` (slope alpha), else identity.
    fn plu_bwd / plu_bwd_isa => plu_bwd_g(alpha: f32, c: f32, x: &[f32], dy: &[f32], dx: &mut [f32]) -> (f32, f32)
);
#[inline(always)]
unsafe fn plu_bwd_g<S: Simd>(alpha: f32, c: f32, x: &[f32], dy: &[f32], dx: &mut [f32]) -> (f32, f32) {
    let n = dx.len();
    same_len("plu_bwd x", x.len(), n);
    same_len("plu_bwd dy", dy.len(), n);
    let (xp, gp, dp) = (x.as_ptr(), dy.as_ptr(), dx.as_mut_ptr());
    let (va, vc, one, zero) = (S::splat(alpha), S::splat(c), S::splat(1.0), S::zero());
    let (mut da, mut dc) = (S::zero(), S::zero());
    chunks!(S, n, |i, cnt| {
        let v = ld::<S>(xp.add(i), cnt);
        let g = ld::<S>(gp.add(i), cnt);
        let (hi, lo) = (S::gt(v, vc), S::lt(v, S::sub(zero, vc)));
        // d y / d x, d y / d alpha, d y / d c per region (hi wins when both hold, as for c < 0).
        let slope = S::select(hi, va, S::select(lo, va, one));
        let d_alpha = S::select(hi, S::sub(v, vc), S::select(lo, S::add(v, vc), zero));
        let d_c = S::select(hi, S::sub(one, va), S::select(lo, S::sub(va, one), zero));
        st::<S>(dp.add(i), cnt, S::fma(g, slope, ld::<S>(dp.add(i), cnt)));
        da = S::fma(g, d_alpha, da);
        dc = S::fma(g, d_c, dc);
    });
    (S::reduce_sum(da), S::reduce_sum(dc))
}

public!(
    /// Softmax of each row (length `cols`) of the row-major matrix, in place, max-subtracted.
    fn softmax_rows / softmax_rows_isa => softmax_rows_g(x: &mut [f32], cols: usize)
);
#[inline(always)]
unsafe fn softmax_rows_g<S: Simd>(x: &mut [f32], cols: usize) {
    if row_count("softmax_rows", x.len(), cols) == 0 {
        return;
    }
    for row in x.chunks_exact_mut(cols) {
        let rp = row.as_mut_ptr();
        let mut mx = S::splat(f32::NEG_INFINITY);
        chunks!(S, cols, |j, c| {
            mx = S::max(mx, S::load_partial_or_full(rp.add(j), c, f32::NEG_INFINITY));
        });
        let m = S::splat(S::reduce_max(mx));
        let mut s = S::zero();
        chunks!(S, cols, |j, c| {
            let e = exp_nonpos::<S>(S::sub(S::load_partial_or_full(rp.add(j), c, f32::NEG_INFINITY), m));
            s = S::add(s, e);
            st::<S>(rp.add(j), c, e);
        });
        let inv = S::splat(1.0 / S::reduce_sum(s));
        chunks!(S, cols, |j, c| {
            st::<S>(rp.add(j), c, S::mul(ld::<S>(rp.add(j), c), inv));
        });
    }
}

public!(
    /// Softmax backward per row: `dx += y ⊙ (dy - <dy, y>)`.
    fn softmax_rows_bwd / softmax_rows_bwd_isa => softmax_rows_bwd_g(y: &[f32], dy: &[f32], dx: &mut [f32], cols: usize)
);
#[inline(always)]
unsafe fn softmax_rows_bwd_g<S: Simd>(y: &[f32], dy: &[f32], dx: &mut [f32], cols: usize) {
    same_len("softmax_rows_bwd y", y.len(), dx.len());
    same_len("softmax_rows_bwd dy", dy.len(), dx.len());
    for r in 0..row_count("softmax_rows_bwd", dx.len(), cols) {
        let (yp, gp, dp) = (y.as_ptr().add(r * cols), dy.as_ptr().add(r * cols), dx.as_mut_ptr().add(r * cols));
        let mut acc = S::zero();
        chunks!(S, cols, |j, c| {
            acc = S::fma(ld::<S>(yp.add(j), c), ld::<S>(gp.add(j), c), acc);
        });
        let d = S::splat(S::reduce_sum(acc));
        chunks!(S, cols, |j, c| {
            let yv = ld::<S>(yp.add(j), c);
            st::<S>(dp.add(j), c, S::fma(yv, S::sub(ld::<S>(gp.add(j), c), d), ld::<S>(dp.add(j), c)));
        });
    }
}

/// Every path the CPU supports, best first (for tests and tools that compare paths).
pub fn available_isas() -> Vec<Isa> {
    Isa::ALL.into_iter().filter(|i| i.available()).collect()
}
