//! One test per core gradient-check case (the cases live in `phasewise::check::cases_core`, shared with
//! `phasewise gradcheck`). Each panics with the per-slot table when a gradient is wrong.

use phasewise::models::gradcheck::run_case;

#[test]
fn linear() {
    let r = run_case("linear");
    // Every slot of the tiny layer is checked in full (x: 15, w: 20, b: 4 elements).
    assert_eq!(r.slot("lin.w").unwrap().checked, 20);
    assert_eq!(r.slot("x").unwrap().checked, 15);
}

#[test]
fn linear_no_bias() {
    run_case("linear_no_bias");
}

#[test]
fn relu() {
    run_case("relu");
}

#[test]
fn elu() {
    run_case("elu");
}

#[test]
fn tanh() {
    run_case("tanh");
}

#[test]
fn sigmoid() {
    run_case("sigmoid");
}

#[test]
fn plu() {
    let r = run_case("plu");
    // alpha and c are real slots and influence the loss (a check of a slot with no influence proves nothing).
    for s in ["plu.alpha", "plu.c"] {
        assert!(r.slot(s).unwrap().max_abs_numeric > 1e-3, "{s} had no influence:\n{r}");
    }
}

#[test]
fn plu_general() {
    run_case("plu_general");
}

#[test]
fn softmax() {
    run_case("softmax");
}

#[test]
fn mse() {
    run_case("mse");
}

#[test]
fn l1() {
    run_case("l1");
}

#[test]
fn mse_weighted() {
    run_case("mse_weighted");
}

#[test]
fn l1_weighted() {
    run_case("l1_weighted");
}

#[test]
fn mse_masked() {
    run_case("mse_masked");
}

#[test]
fn l1_masked() {
    run_case("l1_masked");
}

#[test]
fn kl_normal() {
    run_case("kl_normal");
}

#[test]
fn chain_linear_plu_linear_softmax() {
    let r = run_case("chain_linear_plu_linear_softmax");
    // The kink filter must only drop a few elements, not hollow the check out.
    let (checked, skipped): (usize, usize) = r.slots.iter().fold((0, 0), |(c, s), x| (c + x.checked, s + x.skipped));
    assert!(skipped * 10 < checked, "{skipped} skipped of {checked}:\n{r}");
    assert!(r.slot("gate.plu.alpha").unwrap().max_abs_numeric > 0.0);
}

/// Case names are unique (tests and `--filter` address cases by name).
#[test]
fn case_names_are_unique() {
    let mut names: Vec<&str> = phasewise::models::gradcheck::all_cases().iter().map(|c| c.name).collect();
    let n = names.len();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), n, "duplicate case names");
}
