//! Test support shipped with the library, so integration tests and `phasewise gradcheck` share it.
//!
//! * [`gradcheck`]: the finite-difference harness ([`gradcheck::Problem`], [`gradcheck::Spec`], [`gradcheck::Report`]).
//! * [`compare`]: `assert_close` and friends for float buffers.
//! * [`cases_core`] / [`cases_layers`]: the registered gradient-check cases, one per layer and chain. Each
//!   [`Case`] builds its problem at a tiny size with a fixed seed and returns the report; integration tests call
//!   them by name (one `#[test]` per case) and `phasewise gradcheck` runs them all.
//!
//! Adding a case: write a `fn my_layer() -> Report` next to the others (build `Params` with a seeded `Rng`,
//! wrap the layer in a [`gradcheck::Problem`], set a [`gradcheck::Spec`] with a written reason for any
//! tolerance looser than the default), list it in that file's `cases()`, and add a `#[test]` that calls
//! `run_case("my_layer")`.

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

/// Every case: the core ones, then the layer ones.
pub fn all_cases() -> Vec<Case> {
    let mut v = cases_core::cases();
    v.extend(cases_layers::cases());
    v.extend(crate::models::pae::gradcheck_cases());
    v.extend(crate::models::context_phase::gradcheck_cases());
    v.extend(crate::models::moe::gradcheck_cases());
    v.extend(crate::models::sampler::gradcheck_cases());
    v
}

/// The case of that name (exact match).
pub fn find_case(name: &str) -> Option<Case> {
    all_cases().into_iter().find(|c| c.name == name)
}

/// Run the named case and panic with its report if it fails (one `#[test]` per case calls this).
/// Panics if no case has that name, so a renamed case cannot silently pass.
#[track_caller]
pub fn run_case(name: &str) -> gradcheck::Report {
    let case = find_case(name).unwrap_or_else(|| panic!("no gradient-check case named {name:?}"));
    let report = (case.run)();
    report.assert_ok();
    report
}
