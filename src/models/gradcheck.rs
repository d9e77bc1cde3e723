//! The gradient-check registry: every case, the layers' (`check::cases_core`, `check::cases_layers`) and the
//! models'. It lives here, above both the harness and the models, so that `check` depends on no model.

use crate::check::Case;

/// Every case: the core ones, the layer ones, then each model's.
pub fn all_cases() -> Vec<Case> {
    let mut v = crate::check::cases_core::cases();
    v.extend(crate::check::cases_layers::cases());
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
pub fn run_case(name: &str) -> crate::check::gradcheck::Report {
    let case = find_case(name).unwrap_or_else(|| panic!("no gradient-check case named {name:?}"));
    let report = (case.run)();
    report.assert_ok();
    report
}
