//! Test support shipped with the library, so integration tests and `phasewise gradcheck` share it.
//!
//! * [`gradcheck`]: the finite-difference harness ([`gradcheck::Problem`], [`gradcheck::Spec`], [`gradcheck::Report`]).
//! * [`compare`]: `assert_close` and friends for float buffers.
//! * [`cases_core`] / [`cases_layers`]: the gradient-check cases of the layers, one per layer and chain. Each
//!   [`Case`] builds its problem at a tiny size with a fixed seed and returns the report. The models add
//!   theirs, and `models::gradcheck` lists them all (it sits above both, so this harness depends on no
//!   model): integration tests call them by name (one `#[test]` per case) and `phasewise gradcheck` runs
//!   them all.
//!
//! Adding a case: write a `fn my_layer() -> Report` next to the others (build `Params` with a seeded `Rng`,
//! wrap the layer in a [`gradcheck::Problem`], set a [`gradcheck::Spec`] with a written reason for any
//! tolerance looser than the default), list it in that file's `cases()`, and add a `#[test]` that calls
//! `models::gradcheck::run_case("my_layer")`.

pub mod cases_core;
pub mod cases_layers;
pub mod compare;
pub mod gradcheck;

/// A registered gradient-check case.
#[derive(Clone, Copy)]
pub struct Case {
    /// Unique, stable name (`"linear"`, `"chain_linear_plu_linear_softmax"`).
    pub name: &'static str,
    /// One line saying what is checked.
    pub what: &'static str,
    pub run: fn() -> gradcheck::Report,
}
