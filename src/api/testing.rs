//! A tiny random-weight bundle for tests of the API's mechanics (shapes, determinism, batching, errors),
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
    tiny_bundle_with(profile_name, clip, parts, seed, StyleInput::Phase)
}

/// [`tiny_bundle`] with the style encoder reading `style_input` (the motion ablation's bundle is refused by
/// `Model::from_bundle`, so this returns that error for `StyleInput::Motion`).
pub fn tiny_bundle_with(
    profile_name: &str, clip: &Clip, parts: usize, seed: u64, style_input: StyleInput,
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
    let pae_cfg = PaeConfig {
        profile: profile_name.into(),
        parts,
        part_names: scheme.iter().map(|p| p.name.clone()).collect(),
        part_joints: scheme.iter().map(|p| p.joints.clone()).collect(),
        channels: TINY_CHANNELS,
        window: 61,
        fps,
        input: settings.pae_input,
    };
    let mut pae_p = Params::new();
    let pae = Pae::new(&mut pae_p, pae_cfg, &mut rng);
    let offsets: Vec<f32> = cf.skeleton.offsets_cm.iter().flatten().copied().collect();
    let layout = PoseLayout::new(&cf.skeleton.parents, cf.rig.root, &cf.rig.feet, &offsets)
        .map_err(|e| ApiError::Unsupported { what: e.to_string() })?;
    let phase_dim = 2 * parts * TINY_CHANNELS;
    let moe_cfg = MoeConfig::tiny(phase_dim);
    let mut moe_p = Params::new();
    let _moe = Moe::new(&mut moe_p, &layout, &moe_cfg, &mut rng);
    let moe_ck =
        MoeCheckpointConfig { kind: CHECKPOINT_KIND.into(), config: moe_cfg.clone(), layout: layout.clone(), parts };
    let mut scfg = SamplerConfig::tiny(layout.state_dim(), &vec![TINY_CHANNELS; parts], moe_cfg.z_dim, 1.0 / fps);
    if style_input == StyleInput::Motion {
        // RSMT's motion features: (joints - 1) x (3 + 3 + 6) channels (METHOD §3.7).
        scfg.style_input = style_input;
        scfg.style_channels = 12 * (layout.joints - 1);
    }
    let mut sampler_p = Params::new();
    let sampler = Sampler::new(&mut sampler_p, scfg, &mut rng);
    let what = format!("random weights (seed {seed}), tiny widths: for tests only");
    let trained = Provenance { pae: what.clone(), moe: what.clone(), sampler: what };
    Bundle::from_networks(
        &format!("tiny-{parts}part"),
        &prof,
        &pae,
        &pae_p,
        &moe_ck,
        &moe_p,
        &sampler,
        &sampler_p,
        "tiny",
        trained,
        None,
    )
}
