//! Gradient checks of the whole body-part phase autoencoder and of its context phase estimator (cases
//! registered in `models::pae` and `models::context_phase`).

#[test]
fn pae_model() {
    phasewise::models::gradcheck::run_case("pae_model");
}

/// The context phase estimator that stands in for the PAE on the context frames (registered in
/// `models::context_phase`).
#[test]
fn context_phase() {
    phasewise::models::gradcheck::run_case("context_phase");
}
