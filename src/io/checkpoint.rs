//! Checkpoints: the parameter arena (and optionally the training state) in the safetensors format.
//!
//! # Layout
//! * one F32 tensor per slot, named by the slot (`"moe.expert1.w"`) with the slot's shape;
//! * with a training state: the optimizer moments as tensors `"optim.m.<slot>"`, `"optim.v.<slot>"` and (AMSGrad)
//!   `"optim.vmax.<slot>"`;
//! * one metadata entry, `"phasewise"`, a JSON object with the fields, in this order: `format`
//!   (`"phasewise-checkpoint"`), `format_version`, `config` (the model config, a JSON string the caller supplies
//!   and checks), `train` (step, optimizer step, RNG states, caller extras; or null) and `checksum`. One entry
//!   rather than several because safetensors keeps metadata in a hash map whose order varies between processes;
//!   with one entry the same state always gives the same file bytes.
//!
//! # Integrity
//! `checksum` is a 64-bit hash over the metadata object (serialised with an empty checksum) and every tensor's
//! name, dtype, shape and bytes, in sorted order. Each step of the hash is a bijection of its state for a fixed
//! input word and of the word for a fixed state, so changing any single 8-byte word of the covered content
//! always changes the hash; random damage goes unnoticed with probability about 2^-64.
//!
//! Loading refuses, with a typed error that says what is wrong and what to do: a missing or unreadable file, a
//! file truncated at any offset, damaged bytes (header or tensors), another format version, a config the caller's check rejects, missing / extra / renamed /
//! reshaped tensors, and non-finite values. Nothing in the file content can make loading panic, and the caller's
//! `Params` are only written once every check has passed.
//!
//! # Atomic save
//! The file is written to a temporary name in the same directory, fsynced, then renamed over the target (and the
//! directory fsynced), so a crash leaves either the old or the new checkpoint, never a half-written one, and a
//! failed save leaves the previous file untouched. Saving refuses non-finite values, so a diverged run cannot
//! replace the last good checkpoint.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};

/// A training run's resumable checkpoint (weights, optimizer state, cursor) in its output folder.
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";
/// A finished run's weights and config only, in its output folder: the shipped artefact.
pub const MODEL_FILE: &str = "model.safetensors";

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::optim::OptimState;
use crate::params::Params;

/// The safetensors metadata key holding the phasewise header.
pub const META_KEY: &str = "phasewise";
/// The `format` field of the header.
pub const FORMAT: &str = "phasewise-checkpoint";
/// The layout version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// Name prefix of the optimizer-moment tensors (model slots may not start with it).
pub const OPTIM_PREFIX: &str = "optim.";

/// Everything besides the weights that a resumed run needs to continue exactly.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainState {
    /// Training step (updates applied).
    pub step: u64,
    /// Optimizer state; its arenas have the layout of the `Params` saved with it.
    pub optim: Option<OptimState>,
    /// Named RNG states (`Rng::state()`), e.g. `"sampler"`, `"dropout"`.
    pub rngs: BTreeMap<String, [u64; 4]>,
    /// Anything else the trainer needs (epoch, curriculum bound, best validation loss, ...); `Null` if nothing.
    pub extra: serde_json::Value,
}

impl TrainState {
    pub fn new(step: u64) -> Self {
        TrainState { step, optim: None, rngs: BTreeMap::new(), extra: serde_json::Value::Null }
    }
}

/// Why a checkpoint could not be saved or loaded. Every message says what is wrong and what to do.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint {} does not exist; check the path (or train a model first)", .path.display())]
    Missing { path: PathBuf },
    #[error("cannot read checkpoint {}: {source}; check the file's permissions", .path.display())]
    Read { path: PathBuf, source: std::io::Error },
    #[error("cannot write checkpoint {}: {source}; the previous checkpoint there (if any) is unchanged; check that the directory exists, is writable and has free space", .path.display())]
    Write { path: PathBuf, source: std::io::Error },
    #[error("checkpoint {} was written, but its directory could not be synced ({source}); it may not survive a power loss: check the file system", .path.display())]
    SyncDir { path: PathBuf, source: std::io::Error },
    #[error("checkpoint is truncated ({detail}); the file was cut short (interrupted copy or download, full disk): restore it or use an earlier checkpoint")]
    Truncated { detail: String },
    #[error("checkpoint is damaged ({detail}); the file was altered after saving (disk or transfer corruption): restore it or use an earlier checkpoint")]
    Corrupt { detail: String },
    #[error("not a phasewise checkpoint ({detail}); pass a file written by phasewise")]
    NotACheckpoint { detail: String },
    #[error("checkpoint format version {found}, but this build reads version {expected}; use the phasewise version that wrote it (if you expected version {expected}, the file is damaged)")]
    Version { found: String, expected: u32 },
    #[error("checkpoint checksum mismatch (stored {stored}, contents hash to {computed}); tensor data or header bytes were altered after saving: restore the file or use an earlier checkpoint")]
    Checksum { stored: String, computed: String },
    #[error("checkpoint config does not match this model: {0}; build the model from the checkpoint's own config, or pick the checkpoint that belongs to this config")]
    ConfigMismatch(String),
    #[error("checkpoint tensors do not match the model's slots: missing {}, unexpected {}; the model architecture differs from the one that was saved (renamed or removed layers): use the matching config or checkpoint", list(.missing), list(.unexpected))]
    TensorsMismatch { missing: Vec<String>, unexpected: Vec<String> },
    #[error("tensor {name} has shape {file:?} in the checkpoint but {model:?} in the model; the layer sizes differ: build the model from the checkpoint's config")]
    ShapeMismatch { name: String, file: Vec<usize>, model: Vec<usize> },
    #[error("tensor {name} has dtype {dtype}, but phasewise stores F32; the file was not written by phasewise or is damaged")]
    WrongDtype { name: String, dtype: String },
    #[error("tensor {name}[{index}] = {value} is not finite; the run that produced it diverged: use an earlier checkpoint (saving refuses such values, so a file with them was altered)")]
    NonFinite { name: String, index: usize, value: f32 },
    #[error("checkpoint header is malformed ({0}); the file is damaged or was written by another tool")]
    BadHeader(String),
}

/// Up to five names, then a count.
fn list(names: &[String]) -> String {
    if names.is_empty() {
        return "none".into();
    }
    let shown: Vec<&str> = names.iter().take(5).map(String::as_str).collect();
    let more = names.len().saturating_sub(5);
    if more > 0 {
        format!("[{}] and {more} more", shown.join(", "))
    } else {
        format!("[{}]", shown.join(", "))
    }
}

/// 64-bit content hash (see module docs). Words are absorbed little-endian; the tail is zero-padded and the
/// total length is absorbed last, so inputs that differ only by trailing zeros hash differently.
#[derive(Clone)]
struct Hash64 {
    h: u64,
    buf: [u8; 8],
    nbuf: usize,
    total: u64,
}

/// The splitmix64 finaliser: a bijection of u64 that spreads every input bit over the output.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Hash64 {
    fn new() -> Self {
        Hash64 { h: 0x6A09_E667_F3BC_C908, buf: [0; 8], nbuf: 0, total: 0 }
    }

    fn word(&mut self, w: u64) {
        // xor, rotate, odd multiply, add: each a bijection of `h`, so one changed word always changes the state.
        self.h =
            (self.h ^ mix(w)).rotate_left(27).wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0x632B_E59B_D9B4_E019);
    }

    fn update(&mut self, mut data: &[u8]) {
        self.total += data.len() as u64;
        if self.nbuf > 0 {
            let take = (8 - self.nbuf).min(data.len());
            self.buf[self.nbuf..self.nbuf + take].copy_from_slice(&data[..take]);
            self.nbuf += take;
            data = &data[take..];
            if self.nbuf < 8 {
                return;
            }
            self.word(u64::from_le_bytes(self.buf));
            self.nbuf = 0;
        }
        let mut chunks = data.chunks_exact(8);
        for c in &mut chunks {
            self.word(u64::from_le_bytes(c.try_into().expect("8-byte chunk")));
        }
        let rest = chunks.remainder();
        self.buf[..rest.len()].copy_from_slice(rest);
        self.nbuf = rest.len();
    }

    /// Absorb a length-prefixed field (so field boundaries are part of the content).
    fn field(&mut self, data: &[u8]) {
        self.update(&(data.len() as u64).to_le_bytes());
        self.update(data);
    }

    fn finish(mut self) -> u64 {
        if self.nbuf > 0 {
            let mut last = [0u8; 8];
            last[..self.nbuf].copy_from_slice(&self.buf[..self.nbuf]);
            self.word(u64::from_le_bytes(last));
        }
        let total = self.total;
        self.word(total);
        mix(self.h)
    }
}

/// The checksum of the header (serialised with an empty `checksum`) and of every tensor, in sorted order.
fn checksum<'a>(
    header: &Header, tensors: impl Iterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>,
) -> Result<String, CheckpointError> {
    let mut h = Hash64::new();
    let canonical = Header { checksum: String::new(), ..header.clone() };
    let json = serde_json::to_string(&canonical).map_err(|e| CheckpointError::BadHeader(e.to_string()))?;
    h.field(json.as_bytes());
    let mut ts: Vec<_> = tensors.collect();
    ts.sort_by(|a, b| a.0.cmp(b.0));
    h.field(&(ts.len() as u64).to_le_bytes());
    for (name, dtype, shape, data) in ts {
        h.field(name.as_bytes());
        h.field(format!("{dtype:?}").as_bytes());
        h.field(&(shape.len() as u64).to_le_bytes());
        for &d in shape {
            h.update(&(d as u64).to_le_bytes());
        }
        h.field(data);
    }
    Ok(format!("{:016x}", h.finish()))
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(v.len() * 4);
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

/// The header: the one metadata entry, fields serialised in this order.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
struct Header {
    format: String,
    format_version: u32,
    config: String,
    train: Option<TrainMeta>,
    checksum: String,
}

/// The training state besides the moment tensors.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
struct TrainMeta {
    step: u64,
    /// `(optimizer step, has vmax)` when the optimizer state is saved.
    optim: Option<OptimMeta>,
    rngs: BTreeMap<String, [u64; 4]>,
    extra: serde_json::Value,
}

#[derive(Clone, serde::Serialize, serde::Deserialize)]
struct OptimMeta {
    step: u64,
    amsgrad: bool,
}

fn first_non_finite(name: &str, v: &[f32]) -> Result<(), CheckpointError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(CheckpointError::NonFinite { name: name.to_string(), index, value: v[index] }),
        None => Ok(()),
    }
}

/// The checkpoint as bytes (what [`save`] writes). Refuses non-finite values.
pub fn to_bytes(params: &Params, config: &str, train: Option<&TrainState>) -> Result<Vec<u8>, CheckpointError> {
    // (name, shape, bytes) of every tensor.
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for s in params.slots() {
        assert!(!s.name.starts_with(OPTIM_PREFIX), "slot name {:?} uses the reserved prefix {OPTIM_PREFIX:?}", s.name);
        let v = &params.as_slice()[s.range()];
        first_non_finite(&s.name, v)?;
        tensors.push((s.name.clone(), s.shape.clone(), f32_bytes(v)));
    }
    let mut header = Header {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        config: config.into(),
        train: None,
        checksum: String::new(),
    };
    if let Some(t) = train {
        if let Some(o) = &t.optim {
            let n = params.len();
            assert!(
                o.m.len() == n && o.v.len() == n && (o.v_max.is_empty() || o.v_max.len() == n),
                "optimizer state does not fit the parameter arena"
            );
            for (arena_name, arena) in o.arenas() {
                for s in params.slots() {
                    let name = format!("{OPTIM_PREFIX}{arena_name}.{}", s.name);
                    let v = &arena[s.range()];
                    first_non_finite(&name, v)?;
                    tensors.push((name, s.shape.clone(), f32_bytes(v)));
                }
            }
        }
        header.train = Some(TrainMeta {
            step: t.step,
            optim: t.optim.as_ref().map(|o| OptimMeta { step: o.step, amsgrad: !o.v_max.is_empty() }),
            rngs: t.rngs.clone(),
            extra: t.extra.clone(),
        });
    }
    header.checksum = checksum(&header, tensors.iter().map(|(n, s, b)| (n.as_str(), Dtype::F32, &s[..], &b[..])))?;
    let json = serde_json::to_string(&header).map_err(|e| CheckpointError::BadHeader(e.to_string()))?;
    let metadata = HashMap::from([(META_KEY.to_string(), json)]);
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, s, b)| {
            (n.clone(), TensorView::new(Dtype::F32, s.clone(), b).expect("shape and byte length agree by construction"))
        })
        .collect();
    safetensors::serialize(views, Some(metadata))
        .map_err(|e| CheckpointError::BadHeader(format!("safetensors refused to serialise it: {e}")))
}

/// Write the checkpoint atomically (temporary file in the same directory, fsync, rename, fsync the directory).
pub fn save(path: &Path, params: &Params, config: &str, train: Option<&TrainState>) -> Result<(), CheckpointError> {
    let bytes = to_bytes(params, config, train)?;
    write_atomic(path, &bytes)
}

/// Replace `path` with `bytes` so that a crash leaves either the old or the new content.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let werr = |source| CheckpointError::Write { path: path.to_path_buf(), source };
    let tmp = temp_path_for(path)
        .ok_or_else(|| werr(std::io::Error::new(std::io::ErrorKind::InvalidInput, "the path has no file name")))?;
    let dir = tmp.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    super::atomic::write(path, bytes).map_err(werr)?;
    // Make the rename itself durable. Directories cannot be opened for syncing on every platform; on Unix
    // they can, and a failure there is reported.
    #[cfg(unix)]
    std::fs::File::open(&dir)
        .and_then(|d| d.sync_all())
        .map_err(|source| CheckpointError::SyncDir { path: path.to_path_buf(), source })?;
    Ok(())
}

/// The temporary file [`write_atomic`] writes before renaming: `.<name>.tmp-<pid>` in the target's directory
/// (same file system, so the rename is atomic; the pid keeps two processes from sharing one). `None` if the path
/// has no file name.
pub fn temp_path_for(path: &Path) -> Option<PathBuf> {
    super::atomic::temp_path_for(path)
}

/// A checkpoint read and verified (structure, format, version, checksum, finite values), not yet applied to a
/// model. Read the config first (to build the model), then [`Checkpoint::load_into`].
pub struct Checkpoint {
    bytes: Vec<u8>,
    header: Header,
}

impl fmt::Debug for Checkpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Checkpoint").field("bytes", &self.bytes.len()).field("config", &self.header.config).finish()
    }
}

/// The end of the tensor data a header declares (max of `data_offsets[1]`), if it can be read from the JSON.
fn declared_data_len(header: &[u8]) -> Option<u64> {
    let v: serde_json::Value = serde_json::from_slice(header).ok()?;
    v.as_object()?
        .iter()
        .filter(|(k, _)| k.as_str() != "__metadata__")
        .filter_map(|(_, t)| t.get("data_offsets")?.get(1)?.as_u64())
        .max()
        .or(Some(0))
}

impl Checkpoint {
    /// Read and verify a checkpoint file.
    pub fn open(path: &Path) -> Result<Self, CheckpointError> {
        let io_err = |e: std::io::Error| match e.kind() {
            std::io::ErrorKind::NotFound => CheckpointError::Missing { path: path.to_path_buf() },
            _ => CheckpointError::Read { path: path.to_path_buf(), source: e },
        };
        // A device or pipe (`/dev/zero`) would stream without end; a folder gives a confusing OS error.
        if !std::fs::metadata(path).map_err(io_err)?.is_file() {
            let e =
                std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a regular file (a folder, device or pipe)");
            return Err(io_err(e));
        }
        let bytes = std::fs::read(path).map_err(io_err)?;
        Self::from_bytes(bytes)
    }

    /// Verify a checkpoint held in memory.
    pub fn from_bytes(bytes: Vec<u8>) -> Result<Self, CheckpointError> {
        let header = {
            let (st, metadata) = parse(&bytes)?;
            let header = read_header(&metadata)?;
            let views = st.tensors();
            let computed = checksum(&header, views.iter().map(|(n, v)| (n.as_str(), v.dtype(), v.shape(), v.data())))?;
            if header.checksum != computed {
                return Err(CheckpointError::Checksum { stored: header.checksum.clone(), computed });
            }
            for (name, v) in &views {
                if v.dtype() != Dtype::F32 {
                    return Err(CheckpointError::WrongDtype { name: name.clone(), dtype: format!("{:?}", v.dtype()) });
                }
                let vals = decode(v.data());
                first_non_finite(name, &vals)?;
            }
            header
        };
        Ok(Checkpoint { bytes, header })
    }

    /// The model config saved with the weights (the caller's JSON string).
    pub fn config(&self) -> &str {
        &self.header.config
    }

    /// The same checkpoint with another config string: the tensors and training state as they are, the
    /// checksum recomputed. For rewriting provenance (the paths a config names) without loading the model;
    /// the caller checks that the new config still describes the same model.
    pub fn with_config(&self, config: &str) -> Result<Vec<u8>, CheckpointError> {
        let st = parse(&self.bytes).expect("verified at open").0;
        let views = st.tensors();
        let mut header = Header { config: config.into(), checksum: String::new(), ..self.header.clone() };
        header.checksum = checksum(&header, views.iter().map(|(n, v)| (n.as_str(), v.dtype(), v.shape(), v.data())))?;
        let json = serde_json::to_string(&header).map_err(|e| CheckpointError::BadHeader(e.to_string()))?;
        let metadata = HashMap::from([(META_KEY.to_string(), json)]);
        safetensors::serialize(views, Some(metadata))
            .map_err(|e| CheckpointError::BadHeader(format!("safetensors refused to serialise it: {e}")))
    }

    /// The training step, if a training state was saved.
    pub fn step(&self) -> Option<u64> {
        self.header.train.as_ref().map(|t| t.step)
    }

    /// Names of all tensors in the file, sorted.
    pub fn tensor_names(&self) -> Vec<String> {
        let st = parse(&self.bytes).expect("verified at open").0;
        let mut n: Vec<String> = st.names().into_iter().map(String::from).collect();
        n.sort();
        n
    }

    /// Every tensor as `(name, shape, values)`, sorted by name (the optimizer moments included, named with
    /// [`OPTIM_PREFIX`]): for tools that compare checkpoints without building their model.
    pub fn tensors(&self) -> Vec<(String, Vec<usize>, Vec<f32>)> {
        let st = parse(&self.bytes).expect("verified at open").0;
        let mut out: Vec<(String, Vec<usize>, Vec<f32>)> =
            st.tensors().into_iter().map(|(n, v)| (n, v.shape().to_vec(), decode(v.data()))).collect();
        out.sort_by(|a, b| a.0.cmp(&b.0));
        out
    }

    /// Check the config (`check_config` returns a message on disagreement), every name and shape against
    /// `params`, then copy the weights in and return the training state (if one was saved). On any error
    /// `params` is unchanged.
    pub fn load_into(
        &self, params: &mut Params, check_config: impl FnOnce(&str) -> Result<(), String>,
    ) -> Result<Option<TrainState>, CheckpointError> {
        check_config(self.config()).map_err(CheckpointError::ConfigMismatch)?;
        let st = parse(&self.bytes).expect("verified at open").0;
        let views: HashMap<String, TensorView<'_>> = st.tensors().into_iter().collect();
        let optim = self.header.train.as_ref().and_then(|t| t.optim.as_ref());
        let mut arenas: Vec<&str> = Vec::new();
        if let Some(o) = optim {
            arenas.extend(["m", "v"]);
            if o.amsgrad {
                arenas.push("vmax");
            }
        }
        // Expected tensors: every slot, and its moments when the optimizer was saved.
        let mut expected: Vec<(String, usize)> = Vec::new(); // (tensor name, slot index)
        for (i, s) in params.slots().iter().enumerate() {
            expected.push((s.name.clone(), i));
            for a in &arenas {
                expected.push((format!("{OPTIM_PREFIX}{a}.{}", s.name), i));
            }
        }
        let mut missing: Vec<String> =
            expected.iter().filter(|(n, _)| !views.contains_key(n)).map(|(n, _)| n.clone()).collect();
        let known: std::collections::HashSet<&str> = expected.iter().map(|(n, _)| n.as_str()).collect();
        let mut unexpected: Vec<String> = views.keys().filter(|n| !known.contains(n.as_str())).cloned().collect();
        if !missing.is_empty() || !unexpected.is_empty() {
            missing.sort();
            unexpected.sort();
            return Err(CheckpointError::TensorsMismatch { missing, unexpected });
        }
        for (name, i) in &expected {
            let (v, s) = (&views[name], &params.slots()[*i]);
            if v.shape() != s.shape.as_slice() {
                return Err(CheckpointError::ShapeMismatch {
                    name: name.clone(),
                    file: v.shape().to_vec(),
                    model: s.shape.clone(),
                });
            }
        }
        // Every check passed: now write.
        let mut state = optim.map(|o| crate::optim::OptimState::zeros(params.len(), o.amsgrad));
        for (name, i) in &expected {
            let range = params.slots()[*i].range();
            let vals = decode(views[name].data());
            let dst: &mut [f32] = match name.strip_prefix(OPTIM_PREFIX) {
                None => &mut params.as_mut_slice()[range],
                Some(rest) => {
                    let st = state.as_mut().expect("moments only expected with an optimizer state");
                    let arena = if rest.starts_with("m.") {
                        &mut st.m
                    } else if rest.starts_with("vmax.") {
                        &mut st.v_max
                    } else {
                        &mut st.v
                    };
                    &mut arena[range]
                }
            };
            dst.copy_from_slice(&vals);
        }
        Ok(self.header.train.as_ref().map(|t| TrainState {
            step: t.step,
            optim: state.map(|mut s| {
                s.step = t.optim.as_ref().map_or(0, |o| o.step);
                s
            }),
            rngs: t.rngs.clone(),
            extra: t.extra.clone(),
        }))
    }
}

/// The header from the safetensors metadata: format and version first (so another version gets a version
/// error, not a parse error), then the fields.
fn read_header(metadata: &HashMap<String, String>) -> Result<Header, CheckpointError> {
    let Some(json) = metadata.get(META_KEY) else {
        return Err(CheckpointError::NotACheckpoint { detail: "a safetensors file without phasewise metadata".into() });
    };
    if metadata.len() != 1 {
        // Only tampering adds keys; they would not be covered by the checksum.
        return Err(CheckpointError::Corrupt { detail: format!("{} metadata entries, expected 1", metadata.len()) });
    }
    let v: serde_json::Value = serde_json::from_str(json)
        .map_err(|e| CheckpointError::Corrupt { detail: format!("header is not JSON: {e}") })?;
    match v.get("format").and_then(|f| f.as_str()) {
        Some(FORMAT) => {}
        other => {
            return Err(CheckpointError::NotACheckpoint { detail: format!("format is {other:?}, expected {FORMAT:?}") })
        }
    }
    match v.get("format_version") {
        Some(n) if n.as_u64() == Some(FORMAT_VERSION as u64) => {}
        other => {
            return Err(CheckpointError::Version {
                found: other.map_or("none".into(), |n| n.to_string()),
                expected: FORMAT_VERSION,
            })
        }
    }
    serde_json::from_value(v).map_err(|e| CheckpointError::BadHeader(e.to_string()))
}

/// Open, verify and load in one call; returns the config and the training state.
pub fn load(
    path: &Path, params: &mut Params, check_config: impl FnOnce(&str) -> Result<(), String>,
) -> Result<(String, Option<TrainState>), CheckpointError> {
    let ck = Checkpoint::open(path)?;
    let train = ck.load_into(params, check_config)?;
    Ok((ck.config().to_string(), train))
}

fn decode(bytes: &[u8]) -> Vec<f32> {
    bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

/// Parse the safetensors structure, classifying failures as truncation or damage.
fn parse(bytes: &[u8]) -> Result<(SafeTensors<'_>, HashMap<String, String>), CheckpointError> {
    let len = bytes.len();
    if len < 8 {
        return Err(CheckpointError::Truncated {
            detail: format!("{len} bytes, shorter than the 8-byte header length"),
        });
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
    if n.saturating_add(8) > len as u64 {
        return Err(CheckpointError::Truncated {
            detail: format!(
                "the header claims {n} bytes but the file has {len} bytes in all (or the header length is damaged)"
            ),
        });
    }
    let header = &bytes[8..8 + n as usize];
    // safetensors writes compact JSON padded with spaces. JSON parsers accept any whitespace there, so a damaged
    // padding byte (space -> tab, newline, CR) would otherwise load silently; the checksum cannot cover the header
    // bytes that hold it, so the layout is checked here.
    let end = header.iter().rposition(|&b| b == b'}').map_or(0, |i| i + 1);
    if header[end..].iter().any(|&b| b != b' ') || header[..end].iter().any(|&b| matches!(b, b'\t' | b'\n' | b'\r')) {
        return Err(CheckpointError::Corrupt { detail: "unexpected bytes in the header's layout".into() });
    }
    match SafeTensors::deserialize(bytes) {
        Ok(st) => {
            let (_, meta) =
                SafeTensors::read_metadata(bytes).map_err(|e| CheckpointError::Corrupt { detail: e.to_string() })?;
            let metadata = meta.metadata().clone().unwrap_or_default();
            Ok((st, metadata))
        }
        Err(safetensors::SafeTensorError::MetadataIncompleteBuffer) => {
            let have = len as u64 - 8 - n;
            match declared_data_len(header) {
                Some(want) if have < want => Err(CheckpointError::Truncated {
                    detail: format!("tensor data is {have} bytes, the header declares {want}"),
                }),
                _ => Err(CheckpointError::Corrupt {
                    detail: format!("tensor data is {have} bytes, which does not match the header"),
                }),
            }
        }
        Err(e) => Err(CheckpointError::Corrupt { detail: e.to_string() }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hash_sees_every_single_word_and_length() {
        let data: Vec<u8> = (0..100u8).collect();
        let base = {
            let mut h = Hash64::new();
            h.update(&data);
            h.finish()
        };
        for i in 0..data.len() {
            for bit in [0x01u8, 0x80] {
                let mut d = data.clone();
                d[i] ^= bit;
                let mut h = Hash64::new();
                h.update(&d);
                assert_ne!(h.finish(), base, "flip at {i}");
            }
        }
        // Split updates hash like one update; an extra zero byte changes the hash.
        let mut h = Hash64::new();
        h.update(&data[..13]);
        h.update(&data[13..]);
        assert_eq!(h.finish(), base);
        let mut h = Hash64::new();
        h.update(&data);
        h.update(&[0]);
        assert_ne!(h.finish(), base);
    }

    fn tiny() -> Params {
        let mut rng = crate::rng::Rng::new(1);
        let mut p = Params::new();
        p.add("w", &[3], crate::params::Init::Normal(1.0), &mut rng);
        p
    }

    /// A new config keeps the weights and the training state, and the file verifies; the old config gives
    /// back the very bytes `save` wrote.
    #[test]
    fn with_config_keeps_tensors_and_state_and_verifies() {
        let p = tiny();
        let mut state = TrainState::new(7);
        state.optim = Some(OptimState::zeros(p.len(), false));
        state.rngs.insert("sampler".into(), [1, 2, 3, 4]);
        let bytes = to_bytes(&p, r#"{"data":"/abs/run/x.cache"}"#, Some(&state)).unwrap();
        let ck = Checkpoint::from_bytes(bytes.clone()).unwrap();
        assert_eq!(ck.with_config(ck.config()).unwrap(), bytes);
        let moved = Checkpoint::from_bytes(ck.with_config(r#"{"data":"run/x.cache"}"#).unwrap()).unwrap();
        assert_eq!(moved.config(), r#"{"data":"run/x.cache"}"#);
        assert_eq!(moved.tensors(), ck.tensors());
        let mut q = tiny();
        q.as_mut_slice().fill(0.0);
        let got = moved.load_into(&mut q, |_| Ok(())).unwrap().unwrap();
        assert_eq!(q.as_slice(), p.as_slice());
        assert_eq!((got.step, got.rngs, got.optim.map(|o| o.m.len())), (7, state.rngs, Some(p.len())));
    }

    /// A file whose checksum is right but which holds a NaN (saving refuses to write one, so build it by hand)
    /// is refused at open with the tensor and index.
    #[test]
    fn non_finite_values_in_a_consistent_file_are_refused() {
        let data = f32_bytes(&[1.0, f32::INFINITY, 2.0]);
        let mut header = Header {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            config: "{}".into(),
            train: None,
            checksum: String::new(),
        };
        header.checksum = checksum(&header, std::iter::once(("w", Dtype::F32, &[3usize][..], &data[..]))).unwrap();
        let meta = HashMap::from([(META_KEY.to_string(), serde_json::to_string(&header).unwrap())]);
        let view = TensorView::new(Dtype::F32, vec![3], &data).unwrap();
        let bytes = safetensors::serialize([("w", view)], Some(meta)).unwrap();
        match Checkpoint::from_bytes(bytes) {
            Err(CheckpointError::NonFinite { name, index, .. }) => {
                assert_eq!((name.as_str(), index), ("w", 1))
            }
            other => panic!("{other:?}"),
        }
    }

    /// Header padding is spaces; a damaged padding byte that JSON would still accept (tab, newline, CR) is refused.
    #[test]
    fn damaged_header_padding_is_refused() {
        let p = tiny();
        // Vary the config length until the header needs padding.
        let (bytes, pad_at) = (0..16)
            .find_map(|k| {
                let b = to_bytes(&p, &"x".repeat(k), None).unwrap();
                let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
                let last = b[8..8 + n].iter().rposition(|&c| c == b'}').unwrap() + 8;
                (last + 1 < 8 + n).then_some((b, last + 1))
            })
            .expect("some config length needs padding");
        assert!(Checkpoint::from_bytes(bytes.clone()).is_ok());
        for ws in [b'\t', b'\n', b'\r'] {
            let mut b = bytes.clone();
            b[pad_at] = ws;
            assert!(matches!(Checkpoint::from_bytes(b), Err(CheckpointError::Corrupt { .. })));
        }
    }
}
