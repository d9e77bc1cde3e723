//! The model bundle: one directory holding everything inference needs and nothing machine-specific.
//!
//! ```text
//! <bundle>/model.toml          the manifest: format + version, name, profile, part scheme, phase channels,
//!                              fps, context and style-clip length, each file's size and FNV-64 digest, and
//!                              what trained each network (stage, steps, seed, which weights)
//! <bundle>/profile.toml        the skeleton profile (so a user profile travels with its model)
//! <bundle>/pae.safetensors     the body-part phase autoencoder      (weights only, `phasewise train phase`)
//!                              and, where the bundle has one, the context phase estimator that stands in for
//!                              it on the context frames (`phasewise train context-phase`; its slots beside
//!                              the PAE's, its config under `"context_phase"`)
//! <bundle>/moe.safetensors     the BPMoE (its decoder is what runs)  (weights only, `phasewise train moe`)
//! <bundle>/sampler.safetensors the motion sampler                    (weights only, `phasewise train sampler`)
//! ```
//!
//! The three networks are ordinary phasewise checkpoints (their own checksums, configs in their headers), so
//! `models::pae::load` and `models::moe::load_moe` read them too. [`Bundle::from_training`] rewrites them without
//! the optimizer state and replaces the one machine path a checkpoint records (the sampler's BPMoE directory)
//! by the bundle's file name.
//!
//! Loading ([`Model::from_bundle`]) checks, with an error that names what disagrees: the manifest's format and
//! version; every file's size and digest; each checkpoint's integrity; that the PAE is for the manifest's
//! profile, scheme, channels and fps; that the BPMoE's gate reads 2 x parts x channels phase values; that the
//! sampler's phase layout, state width, z width, frame time and context agree with the PAE and the BPMoE;
//! and that the profile's part names are the PAE's. [`Bundle::from_bytes`] does the same from memory (for the
//! C ABI).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::engine::{self, MoeDecoderStep};
use super::ApiError;
use crate::data::hash::fnv64;
use crate::io::checkpoint::{self, Checkpoint};
use crate::models::context_phase::{ContextPhase, ContextPhaseConfig};
use crate::models::moe::{self, Moe, MoeCheckpointConfig};
use crate::models::pae::{Pae, PaeConfig};
use crate::models::sampler::{Sampler, SamplerConfig};
use crate::models::style::{motion_channels, MotionStyleNorm, StyleInput};
use crate::motion::profile::Profile;
use crate::params::Params;
use crate::rng::Rng;
use crate::runtime::Runtime;

/// The `format` field of model.toml.
pub const FORMAT: &str = "phasewise-bundle";
/// The bundle layout version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
pub const MANIFEST_FILE: &str = "model.toml";
pub const PROFILE_FILE: &str = "profile.toml";
pub const PAE_FILE: &str = "pae.safetensors";
pub const MOE_FILE: &str = "moe.safetensors";
pub const SAMPLER_FILE: &str = "sampler.safetensors";

/// Frames of a style clip (METHOD §4.4: the style CNN reads frames 1..120 of a 120-frame clip).
pub const STYLE_CLIP_FRAMES: usize = 120;

/// One file of the bundle as the manifest records it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    /// File name inside the bundle (always the fixed name of its role).
    pub path: String,
    pub bytes: u64,
    /// FNV-64 of the file's bytes, 16 hex digits (detects swapped or altered files, not tampering).
    pub fnv64: String,
}

impl FileEntry {
    /// The entry of a file's bytes.
    pub fn of(path: &str, bytes: &[u8]) -> Self {
        FileEntry { path: path.into(), bytes: bytes.len() as u64, fnv64: format!("{:016x}", fnv64(bytes)) }
    }

    fn verify(&self, role: &str, bytes: &[u8]) -> Result<(), ApiError> {
        let bad = |what: String| ApiError::Digest { file: role.to_string(), what };
        if self.path != role {
            return Err(bad(format!("model.toml names it {:?}", self.path)));
        }
        if self.bytes != bytes.len() as u64 {
            return Err(bad(format!("{} bytes, model.toml says {}", bytes.len(), self.bytes)));
        }
        let d = format!("{:016x}", fnv64(bytes));
        if d != self.fnv64 {
            return Err(bad(format!("digest {d}, model.toml says {}", self.fnv64)));
        }
        Ok(())
    }
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Files {
    pub profile: FileEntry,
    pub pae: FileEntry,
    pub moe: FileEntry,
    pub sampler: FileEntry,
}

/// What trained each network, in words (stage, sizes, steps, seed, and which weights were taken).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance {
    pub pae: String,
    /// The context phase estimator, where the bundle has one (it travels in pae.safetensors).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub context_phase: Option<String>,
    pub moe: String,
    pub sampler: String,
}

/// model.toml.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub format_version: u32,
    /// `phasewise-2part`, ...: the evaluation's method name with `_` for `-`.
    pub name: String,
    /// The skeleton profile (`profile.toml` holds it).
    pub profile: String,
    /// Body-part scheme (1, 2 or 5) and the profile's part names, in phase-channel order.
    pub parts: usize,
    pub part_names: Vec<String>,
    /// Phase channels per part (m).
    pub channels: usize,
    pub fps: f32,
    /// Context frames before a transition (10).
    pub context: usize,
    /// Frames of a style clip (120).
    pub style_frames: usize,
    /// What the style encoder reads (`Phase`, or `Motion` for the ablation).
    pub style_input: StyleInput,
    /// The sampler's size preset (`small`, `paper`, or `custom`).
    pub sampler_size: String,
    pub files: Files,
    pub trained: Provenance,
    /// Free text (licence of the training data, who built it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub notes: Option<String>,
}

impl Manifest {
    /// Parses model.toml, checking the format and version before the other fields (so another version gets a
    /// version error, not a parse error).
    pub fn parse(text: &str) -> Result<Manifest, ApiError> {
        let v: toml::Table = toml::from_str(text).map_err(|e| ApiError::Manifest { what: one_line(&e.to_string()) })?;
        match v.get("format").and_then(|f| f.as_str()) {
            Some(FORMAT) => {}
            other => return Err(ApiError::Manifest { what: format!("format is {other:?}, expected {FORMAT:?}") }),
        }
        match v.get("format_version").and_then(|n| n.as_integer()) {
            Some(n) if n == FORMAT_VERSION as i64 => {}
            other => {
                return Err(ApiError::Version {
                    found: other.map_or("none".into(), |n| n.to_string()),
                    expected: FORMAT_VERSION,
                })
            }
        }
        toml::from_str(text).map_err(|e| ApiError::Manifest { what: one_line(&e.to_string()) })
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the manifest serialises")
    }
}

fn one_line(s: &str) -> String {
    s.split('\n').map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" ")
}

/// A bundle's bytes, digests verified (not yet built into networks: see [`Model::from_bundle`]).
#[derive(Clone, Debug)]
pub struct Bundle {
    pub manifest: Manifest,
    pub profile_toml: String,
    pub pae: Vec<u8>,
    pub moe: Vec<u8>,
    pub sampler: Vec<u8>,
}

fn read(path: &Path) -> Result<Vec<u8>, ApiError> {
    let err = |source| ApiError::Read { path: path.display().to_string(), source };
    // A device or pipe would stream without end; a folder gives a confusing OS error.
    let meta = std::fs::metadata(path).map_err(err)?;
    if !meta.is_file() {
        return Err(err(std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a regular file")));
    }
    std::fs::read(path).map_err(err)
}

impl Bundle {
    /// Reads and verifies a bundle directory.
    pub fn load(dir: &Path) -> Result<Bundle, ApiError> {
        if !dir.join(MANIFEST_FILE).is_file() {
            return Err(ApiError::NotABundle { dir: dir.display().to_string() });
        }
        let manifest = read(&dir.join(MANIFEST_FILE))?;
        let profile = read(&dir.join(PROFILE_FILE))?;
        let (pae, moe, sampler) =
            (read(&dir.join(PAE_FILE))?, read(&dir.join(MOE_FILE))?, read(&dir.join(SAMPLER_FILE))?);
        Bundle::from_bytes(&manifest, &profile, pae, moe, sampler)
    }

    /// A bundle from the bytes of its five files; checks the manifest and every digest.
    pub fn from_bytes(
        model_toml: &[u8], profile_toml: &[u8], pae: Vec<u8>, moe: Vec<u8>, sampler: Vec<u8>,
    ) -> Result<Bundle, ApiError> {
        let text = std::str::from_utf8(model_toml)
            .map_err(|_| ApiError::Manifest { what: "model.toml is not UTF-8 text".into() })?;
        let manifest = Manifest::parse(text)?;
        manifest.files.profile.verify(PROFILE_FILE, profile_toml)?;
        manifest.files.pae.verify(PAE_FILE, &pae)?;
        manifest.files.moe.verify(MOE_FILE, &moe)?;
        manifest.files.sampler.verify(SAMPLER_FILE, &sampler)?;
        let profile_toml = String::from_utf8(profile_toml.to_vec())
            .map_err(|_| ApiError::Component { file: PROFILE_FILE.into(), what: "not UTF-8 text".into() })?;
        Ok(Bundle { manifest, profile_toml, pae, moe, sampler })
    }

    /// Writes the five files into `dir` (created if missing), each atomically.
    pub fn save(&self, dir: &Path) -> Result<(), ApiError> {
        std::fs::create_dir_all(dir).map_err(|source| ApiError::Write { path: dir.display().to_string(), source })?;
        let manifest = self.manifest.to_toml();
        let files: [(&str, &[u8]); 5] = [
            (PROFILE_FILE, self.profile_toml.as_bytes()),
            (PAE_FILE, &self.pae),
            (MOE_FILE, &self.moe),
            (SAMPLER_FILE, &self.sampler),
            (MANIFEST_FILE, manifest.as_bytes()),
        ];
        for (name, bytes) in files {
            let path = dir.join(name);
            crate::io::atomic::write(&path, bytes)
                .map_err(|source| ApiError::Write { path: path.display().to_string(), source })?;
        }
        Ok(())
    }

    /// A bundle from built networks (the tiny test bundle, and [`Bundle::from_training`] after loading).
    /// `trained` describes where each came from. The checkpoints are written weights-only. `style_norm`: the
    /// motion style input's normalisation (a sampler with `StyleInput::Motion` needs it; `None` otherwise).
    #[allow(clippy::too_many_arguments)]
    pub fn from_networks(
        name: &str, profile: &Profile, pae: &Pae, pae_params: &Params, context_phase: Option<(&ContextPhase, &Params)>,
        moe_cfg: &MoeCheckpointConfig, moe_params: &Params, sampler: &Sampler, sampler_params: &Params,
        style_norm: Option<&MotionStyleNorm>, sampler_size: &str, trained: Provenance, notes: Option<String>,
    ) -> Result<Bundle, ApiError> {
        let ck = |file: &str, p: &Params, cfg: serde_json::Value| {
            checkpoint::to_bytes(p, &cfg.to_string(), None)
                .map_err(|source| ApiError::Checkpoint { file: file.into(), source })
        };
        let pae_bytes = match context_phase {
            None => ck(PAE_FILE, pae_params, serde_json::json!({ "model": pae.config }))?,
            Some((est, est_params)) => {
                // One arena in load order (the PAE's slots, then the estimator's), filled by slot name.
                let mut p = Params::new();
                let _ = Pae::new(&mut p, pae.config.clone(), &mut Rng::new(0));
                let _ = ContextPhase::new(&mut p, est.config.clone(), &mut Rng::new(0));
                let ids: Vec<_> = p.iter().map(|(id, slot)| (id, slot.name.clone())).collect();
                for (id, name) in ids {
                    let src = [est_params, pae_params]
                        .into_iter()
                        .find_map(|q| q.id(&name).map(|i| q.value(i).to_vec()))
                        .expect("every slot of the merged arena is in one of its two sources");
                    p.value_mut(id).copy_from_slice(&src);
                }
                let cfg = serde_json::json!({ "model": pae.config, "context_phase": est.config });
                ck(PAE_FILE, &p, cfg)?
            }
        };
        let moe_bytes = ck(MOE_FILE, moe_params, serde_json::json!({ "model": moe_cfg }))?;
        let sampler_cfg = SamplerCheckpointConfig {
            kind: "sampler".into(),
            config: sampler.config.clone(),
            size: sampler_size.into(),
            parts: moe_cfg.parts,
            moe: MOE_FILE.into(),
            style_norm: style_norm.cloned(),
        };
        let sampler_bytes = ck(SAMPLER_FILE, sampler_params, serde_json::json!({ "model": sampler_cfg }))?;
        let profile_toml = toml::to_string(profile)
            .map_err(|e| ApiError::Component { file: PROFILE_FILE.into(), what: format!("does not serialise: {e}") })?;
        let c = &pae.config;
        let manifest = Manifest {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            name: name.into(),
            profile: profile.name.clone(),
            parts: c.parts,
            part_names: c.part_names.clone(),
            channels: c.channels,
            fps: c.fps,
            context: sampler.config.context,
            style_frames: STYLE_CLIP_FRAMES,
            style_input: sampler.config.style_input,
            sampler_size: sampler_size.into(),
            files: Files {
                profile: FileEntry::of(PROFILE_FILE, profile_toml.as_bytes()),
                pae: FileEntry::of(PAE_FILE, &pae_bytes),
                moe: FileEntry::of(MOE_FILE, &moe_bytes),
                sampler: FileEntry::of(SAMPLER_FILE, &sampler_bytes),
            },
            trained,
            notes,
        };
        let b = Bundle { manifest, profile_toml, pae: pae_bytes, moe: moe_bytes, sampler: sampler_bytes };
        // Refuse to write a bundle that would not load.
        Model::from_bundle(b.clone())?;
        Ok(b)
    }

    /// A bundle from the three training output directories (each a directory written by `phasewise train
    /// phase|moe|sampler`, or a .safetensors file in it; a directory's `model.safetensors` is preferred over
    /// a still-running `checkpoint.safetensors`). `name` defaults to `phasewise-<n>part` (or
    /// `phasewise-motion-style` for a sampler with the motion style encoder).
    pub fn from_training(
        pae_dir: &Path, context_phase_dir: Option<&Path>, moe_dir: &Path, sampler_dir: &Path, name: Option<&str>,
        notes: Option<String>,
    ) -> Result<Bundle, ApiError> {
        let (pae_file, moe_file, sampler_file) = (resolve(pae_dir)?, resolve(moe_dir)?, resolve(sampler_dir)?);
        let open = |f: &Path| -> Result<Checkpoint, ApiError> {
            let ck =
                Checkpoint::open(f).map_err(|source| ApiError::Checkpoint { file: f.display().to_string(), source })?;
            Ok(ck)
        };
        let (pae_ck, moe_ck, sampler_ck) = (open(&pae_file)?, open(&moe_file)?, open(&sampler_file)?);
        let shown = |f: &Path| f.display().to_string();
        let (pae, pae_params, _, _) = pae_from(&pae_ck, &shown(&pae_file))?;
        let context_phase = match context_phase_dir {
            None => None,
            Some(dir) => {
                let f = resolve(dir)?;
                let c = open(&f)?;
                Some((context_phase_from(&c, &shown(&f))?, provenance("context-phase", &c, &f, "")))
            }
        };
        let (moe_cfg, _, moe_params) = moe_from(&moe_ck, &shown(&moe_file))?;
        let (sampler, sampler_params, sampler_cfg) = sampler_from(&sampler_ck, &shown(&sampler_file))?;
        // The sampler records the BPMoE directory it was trained through; where that still exists here, it
        // must hold the same weights as the BPMoE given.
        let recorded = PathBuf::from(&sampler_cfg.moe);
        let moe_note = match moe::checkpoint_file(&recorded) {
            Ok(f) if f.is_file() => {
                let same_file = std::fs::canonicalize(&f).ok() == std::fs::canonicalize(&moe_file).ok();
                if !same_file {
                    let other = open(&f)?;
                    let (_, _, other_params) = moe_from(&other, &shown(&f))?;
                    if other_params.as_slice() != moe_params.as_slice() {
                        return Err(ApiError::Mismatch {
                            what: format!(
                                "the sampler was trained through the BPMoE in {}, whose weights differ from {}",
                                recorded.display(),
                                moe_file.display()
                            ),
                        });
                    }
                }
                "checked: the BPMoE the sampler was trained through".to_string()
            }
            _ => format!(
                "not checked: the BPMoE recorded by the sampler ({}) is not on this machine",
                recorded.file_name().map_or("?".into(), |n| n.to_string_lossy().into_owned())
            ),
        };
        let profile = crate::motion::profile::builtin(&pae.config.profile).ok_or_else(|| ApiError::Unsupported {
            what: format!(
                "the PAE is for profile `{}`, which is not built in; bundles of user profiles need the profile file",
                pae.config.profile
            ),
        })?;
        let default_name = match sampler.config.style_input {
            StyleInput::Phase => format!("phasewise-{}part", pae.config.parts),
            StyleInput::Motion => "phasewise-motion-style".to_string(),
        };
        let trained = Provenance {
            pae: provenance("phase", &pae_ck, &pae_file, ""),
            context_phase: context_phase.as_ref().map(|(_, p)| p.clone()),
            moe: provenance("moe", &moe_ck, &moe_file, ""),
            sampler: provenance("sampler", &sampler_ck, &sampler_file, &format!("; BPMoE {moe_note}")),
        };
        Bundle::from_networks(
            name.unwrap_or(&default_name),
            &profile,
            &pae,
            &pae_params,
            context_phase.as_ref().map(|((e, p), _)| (e, p)),
            &moe_cfg,
            &moe_params,
            &sampler,
            &sampler_params,
            sampler_cfg.style_norm.as_ref(),
            &sampler_cfg.size,
            trained,
            notes,
        )
    }
}

/// The checkpoint file of a training directory (or the file itself).
fn resolve(dir: &Path) -> Result<PathBuf, ApiError> {
    if !dir.exists() {
        return Err(ApiError::Read {
            path: dir.display().to_string(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or directory"),
        });
    }
    moe::checkpoint_file(dir).map_err(|e| ApiError::Component { file: dir.display().to_string(), what: e.to_string() })
}

/// "phasewise train sampler, 2000 steps (batch 2, seed 3407); final weights; from sampler-2part/model.safetensors".
fn provenance(stage: &str, ck: &Checkpoint, file: &Path, extra: &str) -> String {
    let v: serde_json::Value = serde_json::from_str(ck.config()).unwrap_or_default();
    let train = v.get("train");
    let num = |k: &str| train.and_then(|t| t.get(k)).and_then(|x| x.as_u64());
    let steps = num("steps").map_or("? steps".into(), |s| format!("{s} steps"));
    let detail = format!(
        "batch {}, seed {}",
        num("batch_size").map_or("?".into(), |b| b.to_string()),
        num("seed").map_or("?".into(), |b| b.to_string())
    );
    let which = match ck.step() {
        None => "final weights".to_string(),
        Some(s) => format!("checkpoint of step {s} (training had not finished)"),
    };
    let model = v.get("model");
    let size = model.and_then(|m| m.get("size")).and_then(|s| s.as_str());
    let mut size = size.map_or(String::new(), |s| format!(" --config {s}"));
    // The sampler's departures from the default data and losses (`train sampler --max-len`, ...).
    for (key, flag) in [
        ("max_len", "--max-len"),
        ("long_share", "--long-share"),
        ("hip_rot_weight", "--hip-rot-weight"),
        ("hip_turn_weight", "--hip-turn-weight"),
        ("first_frame_weight", "--first-frame-weight"),
        ("root_weight", "--root-weight"),
        ("last_frame_weight", "--last-frame-weight"),
        ("last_root_weight", "--last-root-weight"),
    ] {
        // As the flag was given: the run config holds f32 options widened to f64 (0.1 as 0.10000000149).
        if let Some(x) = model.and_then(|m| m.get(key)).and_then(|x| x.as_f64()) {
            size.push_str(&format!(" {flag} {}", x as f32));
        }
    }
    if model.and_then(|m| m.get("detach_hip_rotation")).and_then(|x| x.as_bool()) == Some(true) {
        size.push_str(" --detach-hip-rotation");
    }
    if model.and_then(|m| m.get("context_phase")).is_some() {
        size.push_str(" --context-phase");
    }
    // A fine-tune names the weights it started from (`train sampler --init-from`).
    let init = model.and_then(|m| m.get("init_from")).map_or(String::new(), |i| {
        // Its folder and name only, as for the file bundled: no path of the training machine.
        let file = i.get("file").and_then(|f| f.as_str()).map(Path::new).map_or("?".to_string(), |f| {
            let dir = f.parent().and_then(|d| d.file_name()).map(|d| d.to_string_lossy().into_owned());
            let name = f.file_name().map_or("?".into(), |n| n.to_string_lossy().into_owned());
            dir.map_or(name.clone(), |d| format!("{d}/{name}"))
        });
        let at = i.get("step").and_then(|s| s.as_u64()).map_or(String::new(), |s| format!(" (step {s})"));
        format!("; fine-tuned from {file}{at}")
    });
    let dir = file.parent().and_then(|d| d.file_name()).map_or(String::new(), |d| d.to_string_lossy().into_owned());
    let name = file.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned());
    format!("phasewise train {stage}{size}, {steps} ({detail}){init}; {which}; from {dir}/{name}{extra}")
}

/// The sampler's checkpoint config (`phasewise train sampler`'s `"model"` object).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SamplerCheckpointConfig {
    pub kind: String,
    pub config: SamplerConfig,
    pub size: String,
    pub parts: usize,
    /// The BPMoE it was trained through (a directory when written by training, `moe.safetensors` in a bundle).
    pub moe: String,
    /// The motion-feature style input's normalisation, fitted by the trainer on its training style clips
    /// (only for `StyleInput::Motion`, the Table 3 ablation; inference must z-score with the same values).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub style_norm: Option<MotionStyleNorm>,
}

/// The `"model"` field of a checkpoint config, or the config itself.
fn model_json(ck: &Checkpoint, file: &str) -> Result<serde_json::Value, ApiError> {
    let v: serde_json::Value = serde_json::from_str(ck.config())
        .map_err(|e| ApiError::Component { file: file.into(), what: format!("the config is not JSON ({e})") })?;
    Ok(v.get("model").cloned().unwrap_or(v))
}

/// The PAE of a checkpoint and, when its config has one (a bundle's pae.safetensors), the context phase
/// estimator stored beside it, both in one arena.
fn pae_from(ck: &Checkpoint, file: &str) -> Result<(Pae, Params, PaeConfig, Option<ContextPhase>), ApiError> {
    let config: PaeConfig = serde_json::from_value(model_json(ck, file)?).map_err(|e| ApiError::Component {
        file: file.into(),
        what: format!("not a phase-autoencoder model ({e}); pass the output of `phasewise train phase`"),
    })?;
    let v: serde_json::Value = serde_json::from_str(ck.config()).unwrap_or_default();
    let est_config: Option<ContextPhaseConfig> = match v.get("context_phase") {
        None => None,
        Some(c) => Some(serde_json::from_value(c.clone()).map_err(|e| ApiError::Component {
            file: file.into(),
            what: format!("its context phase estimator's config does not parse ({e}); rebuild the bundle"),
        })?),
    };
    let mut p = Params::new();
    let pae = Pae::new(&mut p, config.clone(), &mut Rng::new(0));
    let est = est_config.map(|c| ContextPhase::new(&mut p, c, &mut Rng::new(0)));
    ck.load_into(&mut p, |_| Ok(())).map_err(|source| ApiError::Checkpoint { file: file.into(), source })?;
    Ok((pae, p, config, est))
}

/// A context phase estimator written by `phasewise train context-phase`.
fn context_phase_from(ck: &Checkpoint, file: &str) -> Result<(ContextPhase, Params), ApiError> {
    let run = model_json(ck, file)?;
    let config: ContextPhaseConfig =
        serde_json::from_value(run.get("model").cloned().unwrap_or(run)).map_err(|e| ApiError::Component {
            file: file.into(),
            what: format!("not a context phase estimator ({e}); pass the output of `phasewise train context-phase`"),
        })?;
    let mut p = Params::new();
    let est = ContextPhase::new(&mut p, config, &mut Rng::new(0));
    ck.load_into(&mut p, |_| Ok(())).map_err(|source| ApiError::Checkpoint { file: file.into(), source })?;
    Ok((est, p))
}

fn moe_from(ck: &Checkpoint, file: &str) -> Result<(MoeCheckpointConfig, Moe, Params), ApiError> {
    let cfg = moe::parse_checkpoint_config(Path::new(file), ck.config())
        .map_err(|e| ApiError::Component { file: file.into(), what: e.to_string() })?;
    let mut p = Params::new();
    let m = Moe::new(&mut p, &cfg.layout, &cfg.config, &mut Rng::new(0));
    ck.load_into(&mut p, |_| Ok(())).map_err(|source| ApiError::Checkpoint { file: file.into(), source })?;
    Ok((cfg, m, p))
}

fn sampler_from(ck: &Checkpoint, file: &str) -> Result<(Sampler, Params, SamplerCheckpointConfig), ApiError> {
    let cfg: SamplerCheckpointConfig =
        serde_json::from_value(model_json(ck, file)?).map_err(|e| ApiError::Component {
            file: file.into(),
            what: format!("not a motion-sampler model ({e}); pass the output of `phasewise train sampler`"),
        })?;
    if cfg.kind != "sampler" {
        return Err(ApiError::Component {
            file: file.into(),
            what: format!("kind {:?}, expected \"sampler\"", cfg.kind),
        });
    }
    // The pace input indexes the state: checked before any layer is sized by it.
    let (sd, pace) = (cfg.config.state_dim, &cfg.config.pace_from);
    if pace.len() > sd || pace.iter().any(|&i| i >= sd) {
        return Err(ApiError::Component {
            file: file.into(),
            what: format!(
                "its pace input reads state entries {pace:?}, not all among the {sd} values of its state; the file \
                 is damaged or was not written by `phasewise train sampler`"
            ),
        });
    }
    let mut p = Params::new();
    let s = Sampler::new(&mut p, cfg.config.clone(), &mut Rng::new(0));
    ck.load_into(&mut p, |_| Ok(())).map_err(|source| ApiError::Checkpoint { file: file.into(), source })?;
    Ok((s, p, cfg))
}

/// A loaded, validated bundle: the networks inference runs.
pub struct Model {
    pub(crate) manifest: Manifest,
    pub(crate) profile: Profile,
    pub(crate) pae: Pae,
    /// Its slots live in `pae_params` (the bundle stores them in the PAE's file).
    pub(crate) context_phase: Option<ContextPhase>,
    pub(crate) pae_params: Params,
    pub(crate) decoder: MoeDecoderStep,
    pub(crate) sampler: Sampler,
    /// The motion style input's normalisation (`Some` exactly when the sampler reads motion features).
    pub(crate) style_norm: Option<MotionStyleNorm>,
    /// The sampler and the BPMoE decoder prepared for inference once, at load (the batch GEMM's packed copy of
    /// the weights, as large as them): what every transition of this model runs (`api::engine`). It holds
    /// the two weight arenas (`runtime.params`, `runtime.moe_params`).
    pub(crate) runtime: Runtime<'static>,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model").field("manifest", &self.manifest).finish_non_exhaustive()
    }
}

impl Model {
    /// Loads and validates a bundle directory.
    pub fn load(dir: &Path) -> Result<Model, ApiError> {
        Model::from_bundle(Bundle::load(dir)?)
    }

    /// Builds the networks of a bundle and checks that they fit together (module docs).
    pub fn from_bundle(b: Bundle) -> Result<Model, ApiError> {
        let man = b.manifest;
        let mismatch = |what: String| ApiError::Mismatch { what };
        let profile: Profile = toml::from_str(&b.profile_toml)
            .map_err(|e| ApiError::Component { file: PROFILE_FILE.into(), what: one_line(&e.to_string()) })?;
        profile.validate().map_err(|e| ApiError::Component { file: PROFILE_FILE.into(), what: e.to_string() })?;
        if profile.name != man.profile {
            return Err(mismatch(format!("profile.toml is `{}`, model.toml says `{}`", profile.name, man.profile)));
        }
        let open = |file: &str, bytes: Vec<u8>| {
            Checkpoint::from_bytes(bytes).map_err(|source| ApiError::Checkpoint { file: file.into(), source })
        };
        let (pae, pae_params, pc, context_phase) = pae_from(&open(PAE_FILE, b.pae)?, PAE_FILE)?;
        let (mc, moe, moe_params) = moe_from(&open(MOE_FILE, b.moe)?, MOE_FILE)?;
        let (sampler, sampler_params, sc) = sampler_from(&open(SAMPLER_FILE, b.sampler)?, SAMPLER_FILE)?;
        let scheme =
            profile.parts(man.parts).ok_or_else(|| mismatch(format!("{} parts is not a scheme", man.parts)))?;
        let names: Vec<String> = scheme.iter().map(|p| p.name.clone()).collect();
        let checks: [(bool, String); 14] = [
            (
                pc.profile == man.profile,
                format!("the PAE is for profile `{}`, the bundle for `{}`", pc.profile, man.profile),
            ),
            (pc.parts == man.parts, format!("the PAE has {} parts, model.toml {}", pc.parts, man.parts)),
            (
                pc.part_names == man.part_names,
                format!("the PAE's parts are {:?}, model.toml's {:?}", pc.part_names, man.part_names),
            ),
            (
                names == man.part_names,
                format!("the profile's {}-part scheme is {names:?}, model.toml's {:?}", man.parts, man.part_names),
            ),
            (
                pc.channels == man.channels,
                format!("the PAE has {} channels per part, model.toml {}", pc.channels, man.channels),
            ),
            (pc.fps == man.fps, format!("the PAE runs at {} fps, model.toml at {}", pc.fps, man.fps)),
            (
                mc.parts == man.parts,
                format!("the BPMoE was trained on {}-part phases, the PAE has {}", mc.parts, man.parts),
            ),
            (
                mc.config.phase_dim == 2 * man.parts * man.channels,
                format!(
                    "the BPMoE's gate reads {} phase values, the PAE gives 2 x {} x {}",
                    mc.config.phase_dim, man.parts, man.channels
                ),
            ),
            (
                sc.config.part_channels == vec![man.channels; man.parts],
                format!(
                    "the sampler's phase channels per part are {:?}, the PAE's {} x {}",
                    sc.config.part_channels, man.parts, man.channels
                ),
            ),
            (
                sc.config.state_dim == mc.layout.state_dim(),
                format!(
                    "the sampler's state has {} values, the BPMoE's {}",
                    sc.config.state_dim,
                    mc.layout.state_dim()
                ),
            ),
            (
                sc.config.z_dim == mc.config.z_dim,
                format!("the sampler's z has {} values, the BPMoE's {}", sc.config.z_dim, mc.config.z_dim),
            ),
            (
                (sc.config.dt * man.fps - 1.0).abs() < 1e-4,
                format!("the sampler's frame time is {} s, the PAE's fps {}", sc.config.dt, man.fps),
            ),
            (
                sc.config.context == man.context && man.context >= 2,
                format!("the sampler's context is {} frames, model.toml {}", sc.config.context, man.context),
            ),
            (
                sc.config.style_input == man.style_input,
                format!("the sampler's style input is {:?}, model.toml {:?}", sc.config.style_input, man.style_input),
            ),
        ];
        if let Some((_, what)) = checks.into_iter().find(|(ok, _)| !ok) {
            return Err(mismatch(what));
        }
        if mc.layout.parents.len() != profile.parts.one.iter().map(|p| p.joints.len()).sum::<usize>() {
            return Err(mismatch(format!(
                "the BPMoE's skeleton has {} joints, the profile's parts {}",
                mc.layout.parents.len(),
                profile.parts.one.iter().map(|p| p.joints.len()).sum::<usize>()
            )));
        }
        if pc.part_joints.iter().flatten().any(|&j| j >= mc.layout.joints) {
            return Err(mismatch("the PAE's part joints index past the BPMoE's skeleton".into()));
        }
        match sc.config.style_input {
            StyleInput::Phase if sc.config.style_channels == 2 * man.parts * man.channels => {}
            StyleInput::Phase => {
                return Err(mismatch(format!(
                    "the style encoder reads {} channels, the phase vectors have {}",
                    sc.config.style_channels,
                    2 * man.parts * man.channels
                )))
            }
            StyleInput::Motion => {
                let want = motion_channels(mc.layout.joints);
                if sc.config.style_channels != want {
                    return Err(mismatch(format!(
                        "the motion style encoder reads {} channels, the BPMoE's {} joints give {want}",
                        sc.config.style_channels, mc.layout.joints
                    )));
                }
                match &sc.style_norm {
                    Some(n) if n.mean.len() == want && n.is_finite_and_positive() => {}
                    Some(_) => {
                        return Err(ApiError::Component {
                            file: SAMPLER_FILE.into(),
                            what: format!(
                                "the motion style input's normalisation is not {want} finite means with positive \
                                 stds; retrain with `phasewise train sampler --style-input motion`"
                            ),
                        })
                    }
                    None => {
                        return Err(ApiError::Component {
                            file: SAMPLER_FILE.into(),
                            what: "the sampler reads motion features but its config has no `style_norm` (the \
                                   trainer's fitted normalisation); retrain with `phasewise train sampler \
                                   --style-input motion`"
                                .into(),
                        })
                    }
                }
            }
        }
        if man.style_frames < crate::models::style::STYLE_FRAMES_LOST + 2 {
            return Err(mismatch(format!("a style clip of {} frames is shorter than the style CNN", man.style_frames)));
        }
        if let Some(est) = &context_phase {
            let c = &est.config;
            let want = crate::models::context_phase::joints_of(&pc.part_joints);
            if c.profile != man.profile || c.parts != man.parts || c.channels != man.channels {
                return Err(mismatch(format!(
                    "the context phase estimator is for {} parts x {} channels of `{}`, the PAE {} x {} of `{}`",
                    c.parts, c.channels, c.profile, man.parts, man.channels, man.profile
                )));
            }
            if c.context != man.context || c.joints != want {
                return Err(mismatch(format!(
                    "the context phase estimator reads {} frames of joints {:?}, the bundle's context is {} frames of the PAE's joints {want:?}",
                    c.context, c.joints, man.context
                )));
            }
        }
        let decoder = MoeDecoderStep::new(moe.decoder, mc.layout);
        let style_norm = sc.style_norm;
        // The runtime owns the weight arenas and its own copies of the networks' descriptions (slot ids and
        // shapes, a few KB; the model keeps its own for the bridge).
        let runtime = Runtime::shared(
            Arc::new(sampler.clone()),
            Arc::new(sampler_params),
            Arc::new(decoder.moe.clone()),
            Arc::new(moe_params),
            Arc::new(decoder.pose.clone()),
            engine::runtime_options(),
        );
        Ok(Model { manifest: man, profile, pae, pae_params, context_phase, decoder, sampler, style_norm, runtime })
    }

    /// Whether the bundle has a context phase estimator (without one, online context phases come from the PAE
    /// on the frames up to the last context frame, far less accurately: `api::PhaseWindow`).
    pub fn has_context_phase_estimator(&self) -> bool {
        self.context_phase.is_some()
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The skeleton profile the model was trained for (what a clip must fit).
    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    /// The body parts edits and swaps name, in the model's phase-channel order.
    pub fn part_names(&self) -> &[String] {
        &self.manifest.part_names
    }

    pub fn fps(&self) -> f64 {
        f64::from(self.manifest.fps)
    }

    /// Context frames a transition starts from (the last of them is the request's context frame).
    pub fn context_frames(&self) -> usize {
        self.manifest.context
    }

    /// The BPMoE's pose layout: the model's skeleton (feature joints' parents, root, feet) and where each
    /// value sits in a pose state.
    pub fn pose_layout(&self) -> &crate::models::moe::PoseLayout {
        &self.decoder.pose
    }

    /// Frames of a style clip the style encoder reads.
    pub fn style_frames(&self) -> usize {
        self.manifest.style_frames
    }
}
