//! Tiny random-weight bundles for tests of the API's mechanics (shapes, determinism, batching, errors),
//! which must not depend on a trained model, or on training quality.

use super::bundle::{Bundle, Provenance};
use super::ApiError;
use crate::data::build::clip_frames;
use crate::data::Settings;
use crate::models::moe::{Moe, MoeCheckpointConfig, MoeConfig, PoseLayout, CHECKPOINT_KIND};
use crate::models::pae::{Pae, PaeConfig};
use crate::models::sampler::{Sampler, SamplerConfig};
use crate::models::style::StyleInput;
use crate::motion::{profile, Clip};
use crate::params::Params;
use crate::rng::Rng;

/// Phase channels per part of the tiny bundle.
pub const TINY_CHANNELS: usize = 2;

/// A bundle of the built-in profile `profile_name` for the skeleton of `clip`, with `parts` parts, random
/// weights from `seed` and tiny widths (the PAE keeps the real 61-frame window, so its labelling reads the
/// same frames a trained one does).
pub fn tiny_bundle(profile_name: &str, clip: &Clip, parts: usize, seed: u64) -> Result<Bundle, ApiError> {
    build(profile_name, clip, parts, seed, StyleInput::Phase, None)
}

/// [`tiny_bundle`] with the style encoder reading `style_input` (for `StyleInput::Motion`, the motion features'
/// normalisation is fitted on `clip`'s first 120 frames, as the trainer fits it on its style clips).
pub fn tiny_bundle_with(
    profile_name: &str, clip: &Clip, parts: usize, seed: u64, style_input: StyleInput,
) -> Result<Bundle, ApiError> {
    build(profile_name, clip, parts, seed, style_input, None)
}

/// A bundle around a trained PAE (as `models::pae::load` gives it) with a tiny random BPMoE and sampler:
/// for tests of the bridge's phase inputs, which only the PAE computes.
pub fn bundle_with_pae(pae: &Pae, pae_params: &Params, clip: &Clip, seed: u64) -> Result<Bundle, ApiError> {
    build(&pae.config.profile, clip, pae.config.parts, seed, StyleInput::Phase, Some((pae, pae_params)))
}

fn build(
    profile_name: &str, clip: &Clip, parts: usize, seed: u64, style_input: StyleInput,
    trained_pae: Option<(&Pae, &Params)>,
) -> Result<Bundle, ApiError> {
    let prof = profile::builtin(profile_name)
        .ok_or_else(|| ApiError::Unsupported { what: format!("no built-in profile `{profile_name}`") })?;
    let settings = Settings::default();
    let cf = clip_frames(clip, &prof, &settings).map_err(|detail| ApiError::Skeleton {
        which: "tiny bundle's".into(),
        profile: profile_name.into(),
        detail,
    })?;
    let scheme = cf.parts.get(&parts.to_string()).ok_or_else(|| ApiError::Unsupported {
        what: format!("profile `{profile_name}` has no {parts}-part scheme"),
    })?;
    let mut rng = Rng::new(seed);
    let fps = settings.fps as f32;
    let (pae, pae_p) = match trained_pae {
        Some((pae, p)) => (pae.clone(), p.clone()),
        None => {
            let cfg = PaeConfig {
                profile: profile_name.into(),
                parts,
                part_names: scheme.iter().map(|p| p.name.clone()).collect(),
                part_joints: scheme.iter().map(|p| p.joints.clone()).collect(),
                channels: TINY_CHANNELS,
                window: 61,
                fps,
                input: settings.pae_input,
            };
            let mut p = Params::new();
            (Pae::new(&mut p, cfg, &mut rng), p)
        }
    };
    let channels = pae.config.channels;
    let offsets: Vec<f32> = cf.skeleton.offsets_cm.iter().flatten().copied().collect();
    let layout = PoseLayout::new(&cf.skeleton.parents, cf.rig.root, &cf.rig.feet, &offsets)
        .map_err(|e| ApiError::Unsupported { what: e.to_string() })?;
    let moe_cfg = MoeConfig::tiny(2 * parts * channels);
    let mut moe_p = Params::new();
    let _moe = Moe::new(&mut moe_p, &layout, &moe_cfg, &mut rng);
    let moe_ck =
        MoeCheckpointConfig { kind: CHECKPOINT_KIND.into(), config: moe_cfg.clone(), layout: layout.clone(), parts };
    let mut scfg = SamplerConfig::tiny(layout.state_dim(), &vec![channels; parts], moe_cfg.z_dim, 1.0 / fps);
    if style_input == StyleInput::Motion {
        // RSMT's motion features: (joints - 1) x (3 + 3 + 6) channels (METHOD §3.7).
        scfg.style_input = style_input;
        scfg.style_channels = 12 * (layout.joints - 1);
    }
    let style_norm = (style_input == StyleInput::Motion).then(|| {
        let seq = cf.view();
        let facings = crate::data::features::frame_facings(&seq, &cf.rig);
        let frames = cf.frames.min(crate::api::bundle::STYLE_CLIP_FRAMES);
        let x = crate::models::style::motion_features_with(&seq, &cf.rig, &facings, 0, frames);
        crate::models::style::MotionStyleNorm::fit(&[x], scfg.style_channels)
    });
    let mut sampler_p = Params::new();
    let sampler = Sampler::new(&mut sampler_p, scfg, &mut rng);
    let what = format!("random weights (seed {seed}), tiny widths: for tests only");
    let pae_what = if trained_pae.is_some() { "a trained PAE (given)".to_string() } else { what.clone() };
    let trained = Provenance { pae: pae_what, context_phase: None, moe: what.clone(), sampler: what };
    Bundle::from_networks(
        &format!("tiny-{parts}part"),
        &prof,
        &pae,
        &pae_p,
        None,
        &moe_ck,
        &moe_p,
        &sampler,
        &sampler_p,
        style_norm.as_ref(),
        "tiny",
        trained,
        None,
    )
}
