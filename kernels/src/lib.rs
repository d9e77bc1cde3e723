//! phasewise-kernels: single-precision GEMM and vector kernels for 2-core x86-64 CPUs.
//!
//! This crate knows nothing of models. It offers
//! * [`gemm::sgemm`]: `C = alpha * op(A) * op(B) + beta * C` on row-major matrices with leading dimensions,
//! * [`vec`](mod@vec): elementwise and reduction kernels (bias, activations and their derivatives, softmax, axpy, ...),
//! * [`im2col`]: data movement for 1-D convolution,
//! * [`fused`]: inference epilogues (bias + activation, expert blend, LSTM cell, weight-blended gemv),
//! * [`bf16`](mod@bf16): bf16-stored matrices and their matrix-vector product (`vdpbf16ps` where the CPU has it),
//! * [`bench`](mod@bench): the machine probes (FMA peak, read bandwidth) and validate-then-time used by the benchmarks,
//! * [`gemm::profile`]: an opt-in tally of GEMM calls by shape (where a workload's products spend their time).
//!
//! # Dispatch
//! Every kernel has an AVX-512F, an AVX2+FMA and a scalar path, written once as a generic body over the
//! [`simd::Simd`] trait and instantiated through thin `#[target_feature]` entry points (the intrinsics inline
//! into code compiled for the right features; nothing branches on the ISA per element). The path is chosen
//! once per process ([`dispatch::isa`], cached in a `OnceLock`) from the CPU's features, and
//! `PHASEWISE_ISA=scalar|avx2|avx512` forces one so that one machine tests every path. The `*_isa` variants
//! (`gemm::sgemm_isa`, `vec::elu_fwd_isa`, ...) take the path as an argument; tests and benchmarks use them.
//! The scalar path is always compiled and is the oracle the SIMD paths are tested against.
//!
//! # Blocking
//! SGEMM follows BLIS: op(B) is packed into `KC x NR` micro-panels, op(A) into `MR x KC` micro-panels (both
//! transposes are absorbed by the packing; `x W^T` uses register transposes: 16 x 16 on AVX-512, 8 x 8 on AVX2), and a
//! register-blocked microkernel (AVX-512 12 x 32, AVX2 6 x 16, scalar 4 x 4) runs over them in five loops
//! NC -> KC -> MC -> NR -> MR. MC, KC, NC were derived for a 48 KiB L1d and 2 MiB L2 per core; the L2 budgets
//! (packed A of the prepacked product, the row-strip walk) follow the L2 `cpuid` reports ([`gemm::params::caches`]);
//! the arithmetic is in [`gemm::params`]. Two variants of the loop order serve the model's shapes: when all of
//! `m` fits one MC block (batch 32..256) each B micro-panel is packed right before use and consumed from L1;
//! when the packed B block fits L2 (short depth, weight gradients) C is walked by row strips. Batch-1
//! products (`m == 1`, or `n == 1` with A as stored) stream the matrix once ([`gemm::gemv`]).
//! Packing buffers are per-thread scratch that only grows: steady-state calls do not allocate.
//!
//! # Threading
//! Parallelism is always an explicit argument ([`Par::Seq`] or [`Par::Rayon`]`(n)`, rayon behind the `rayon`
//! feature). The whole policy is in [`par`]: below a flop (GEMM) or byte (gemv) threshold a call stays on one
//! thread; above it the output is cut into disjoint row blocks (or column blocks when `n > m`) aligned to the
//! register tile, one per thread; and a call made from a rayon worker never forks again (no nesting).

pub mod bench;
pub mod bf16;
pub mod dispatch;
pub mod fpenv;
pub mod fused;
pub mod gemm;
pub mod im2col;
pub mod par;
pub mod simd;
pub mod vec;

pub use dispatch::{isa, Isa};
pub use gemm::{sgemm, Trans};
pub use par::Par;
