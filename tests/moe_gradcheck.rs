//! One test per BPMoE gradient-check case (the cases live in `phasewise::models::moe::cases`).

use phasewise::models::gradcheck::run_case;

#[test]
fn moe_fk() {
    run_case("moe_fk");
}

#[test]
fn moe_gate_experts() {
    run_case("moe_gate_experts");
}

#[test]
fn moe_step() {
    run_case("moe_step");
}

#[test]
fn moe_rollout3() {
    run_case("moe_rollout3");
}
