//! Hand-written layers: each file holds one layer's forward and backward, with the derivation on top.
//!
//! # Conventions (every file in `nn/` follows them; [`linear`] is the worked example)
//!
//! * **Weights live in the arena.** A layer struct holds its dimensions and [`ParamId`](crate::params::ParamId)s,
//!   never weights. It is built by `Layer::new(p: &mut Params, name: &str, dims..., rng: &mut Rng)`, which
//!   registers slots named `"{name}.w"`, `"{name}.b"`, ... (so a model's slots read `"moe.expert1.w"`).
//!   State that is saved with the weights but not learned (batch-norm running statistics) is registered with
//!   `Params::add_buffer`: the optimizer never touches it and the gradient check skips it.
//! * **Shapes.** Activations are row-major with the batch first: `(B, features)` or `(B, C, T)`. Every buffer
//!   argument has its shape in the doc comment; shape-contract violations are `assert!`s naming the layer and the
//!   shapes (they are programming errors, not user errors).
//! * **Forward** `forward(&self, p: &Params, x: &[f32], /*dims*/, y: &mut [f32], cache: &mut <Layer>Cache,
//!   mode: Mode)` writes `y` (it never accumulates into `y`) and whatever backward needs into the cache.
//!   A cache is created once (`<Layer>Cache::default()` or `Layer::cache()`), grows on the first call for a batch
//!   shape and is reused: no heap allocation in steady state (use [`reuse`]).
//! * **Backward** `backward(&self, p: &Params, g: &mut Grads, cache: &<Layer>Cache, dy: &[f32], dx: &mut [f32])`
//!   ACCUMULATES into `g` and `dx` (`+=`); callers zero (`Grads::zero`, `dx.fill(0.0)`). Accumulating is what
//!   lets a tensor feed two consumers and lets per-thread arenas be summed. Where the input gradient is not
//!   needed (the first layer sees data), layers accept an empty `dx` and skip that product; this is documented
//!   on each layer that supports it.
//! * **Kernels.** Matrix products go through `phasewise_kernels::gemm::sgemm`; elementwise maths through
//!   `phasewise_kernels::vec`. Layers use `Par::Seq` unless they hold or are passed a `par: Par`.
//! * **Parameter-free layers** (activations, softmax, embeddings) are free-function pairs or structs without ids.
//! * **Mode.** [`Mode::Train`] vs [`Mode::Eval`] matters to batch norm (batch vs running statistics) and dropout;
//!   other layers ignore it but take it so every forward reads the same.
//! * **Gradient check.** Every layer has a case in `check::cases_core` / `check::cases_layers` (run by
//!   `phasewise gradcheck` and by one `#[test]` each), using the harness in [`crate::check::gradcheck`].

// core: arena-facing basics
pub mod activation;
pub mod linear;
pub mod loss;
pub mod matmul;
pub mod softmax;

// layers the three networks need
pub mod attention;
pub mod batchnorm;
pub mod conv1d;
pub mod dft;
pub mod embedding;
pub mod expert_linear;
pub mod lstm;
pub mod norm;
pub mod phase;

// kinematics inside the networks
pub mod fk;

/// Training or inference behaviour (batch norm statistics, dropout).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    Train,
    Eval,
}

/// Size a cache buffer to `len` floats, reusing its allocation (no heap traffic once it has grown).
/// The contents are unspecified afterwards (callers overwrite them).
pub fn reuse(buf: &mut Vec<f32>, len: usize) {
    if buf.len() != len {
        buf.resize(len, 0.0);
    }
}
