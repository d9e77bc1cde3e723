//! One test per registered sampler gradient-check case (see `phasewise::models::sampler::cases`).

use phasewise::models::gradcheck::run_case;

#[test]
fn sampler_style_encoder() {
    run_case("sampler_style_encoder");
}

#[test]
fn sampler_encoder_plu() {
    run_case("sampler_encoder_plu");
}

#[test]
fn sampler_style_embed_adain_atn() {
    run_case("sampler_style_embed_adain_atn");
}

#[test]
fn sampler_phase_update() {
    run_case("sampler_phase_update");
}

#[test]
fn sampler_phase_decoder_step_rsmt() {
    run_case("sampler_phase_decoder_step_rsmt");
}

#[test]
fn sampler_rollout_rsmt() {
    run_case("sampler_rollout_rsmt");
}

#[test]
fn sampler_rollout_paper_decoder() {
    run_case("sampler_rollout_paper_decoder");
}

#[test]
fn sampler_rollout_loss() {
    run_case("sampler_rollout_loss");
}

#[test]
fn sampler_rollout_moe() {
    run_case("sampler_rollout_moe");
}

#[test]
fn sampler_rollout_pace() {
    run_case("sampler_rollout_pace");
}
