//! One test per gradient-check case of the model layers (`src/check/cases_layers.rs`), looked up by name
//! through `phasewise::models::gradcheck::run_case` so the CLI (`phasewise gradcheck`) and these tests run the same code.
//! Each panics with the per-slot table (worst relative error, index, analytic, numeric) when a gradient is wrong.

use phasewise::models::gradcheck::run_case;

#[test]
fn conv1d_same() {
    run_case("conv1d_same");
}

#[test]
fn conv1d_valid() {
    run_case("conv1d_valid");
}

#[test]
fn conv1d_whole_window() {
    run_case("conv1d_whole_window");
}

#[test]
fn batchnorm_train_bct() {
    run_case("batchnorm_train_bct");
}

#[test]
fn batchnorm_train_bc() {
    run_case("batchnorm_train_bc");
}

#[test]
fn batchnorm_eval() {
    run_case("batchnorm_eval");
}

#[test]
fn feature_norm() {
    run_case("feature_norm");
}

#[test]
fn feature_norm_all() {
    run_case("feature_norm_all");
}

#[test]
fn adain() {
    run_case("adain");
}

#[test]
fn lstm_cell() {
    run_case("lstm_cell");
}

#[test]
fn lstm_seq() {
    run_case("lstm_seq");
}

#[test]
fn lstm_autoregressive() {
    run_case("lstm_autoregressive");
}

#[test]
fn expert_linear() {
    run_case("expert_linear");
}

#[test]
fn dft_odd() {
    run_case("dft_odd");
}

#[test]
fn dft_even() {
    run_case("dft_even");
}

#[test]
fn pae_frequency() {
    run_case("pae_frequency");
}

#[test]
fn pae_amplitude() {
    run_case("pae_amplitude");
}

#[test]
fn pae_offset() {
    run_case("pae_offset");
}

#[test]
fn pae_phase_angle() {
    run_case("pae_phase_angle");
}

#[test]
fn pae_phase_shift() {
    run_case("pae_phase_shift");
}

#[test]
fn pae_sinusoid() {
    run_case("pae_sinusoid");
}

#[test]
fn pae_chain() {
    run_case("pae_chain");
}

#[test]
fn gating_experts_chain() {
    run_case("gating_experts_chain");
}

#[test]
fn style_attention() {
    run_case("style_attention");
}
