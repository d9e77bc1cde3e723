//! The shared training loop: seeded, deterministic, data-parallel over a fixed number of threads, with
//! global grad-norm clipping, any `optim` optimizer and schedule, a progress callback, a loss log (CSV),
//! checkpoints that resume exactly, and a stop on the first non-finite loss or gradient.
//!
//! # What a model implements
//! [`Model`]: a worker object (it owns its forward/backward caches) that is cloned once per thread. Items are
//! plain indices `0..train_len()` (training set) or `0..val_len()` (held-out set); the model maps an index to
//! its own data (a window of the dataset, a clip, ...). `batch_loss_and_grads` gets a sub-batch of indices,
//! returns the MEAN loss over that sub-batch and ACCUMULATES the gradient of that mean into a zeroed `Grads`.
//!
//! # One step (step s, 0-based: s updates applied before it)
//! 1. The batch is the next `batch_size` indices of the epoch permutation (epoch e's permutation is a Fisher-
//!    Yates shuffle of `0..train_len` by `Rng::new(seed ^ EPOCH_SALT * (e+1))`, so the data cursor is just
//!    `(epoch, position)`: nothing to save but two integers). An epoch's tail shorter than a batch is skipped.
//! 2. It is split into `threads` contiguous chunks (sizes differ by at most one). Each thread gets its own
//!    child RNG (`master.split()`, in thread order) and its own zeroed `Grads`.
//! 3. Reduction in thread order: `g = Σ_i (n_i / N) g_i` and `loss = Σ_i (n_i / N) loss_i`, so the result
//!    is the mean over the batch, and bit-identical for a given thread count (the sum order never changes).
//!    Models whose loss couples items (batch norm) see per-thread statistics: results depend on the thread
//!    count, never on scheduling.
//! 4. Non-finite loss or gradient: stop with [`TrainError::NonFinite`] naming the step and slot. Nothing is
//!    saved, so the last good checkpoint stays.
//! 5. Clip the global gradient norm (if configured), `optimizer.step(params, g, schedule.lr(s))`, then
//!    `Model::after_update` (e.g. batch-norm running statistics from the workers' caches).
//! 6. Every `val_every` steps (and at the end): the validation loss on the first `val_items` held-out items
//!    (Mode::Eval, same thread split), logged.
//! 7. Every `checkpoint_every` steps and at the end: an atomic checkpoint `<out>/checkpoint.safetensors`
//!    (params, optimizer moments, master RNG, step, cursor, config JSON) and the loss log `<out>/loss.csv`.
//!    At the end also `<out>/model.safetensors` (weights and config only: the shipped artefact).
//!
//! # Several processes (MPI)
//! [`train_with`] runs the same loop on every rank of a [`Comm`] (`train` is the one-process case). Every
//! rank holds all the weights, the optimizer and the master RNG, and draws the same batches. `threads` is the
//! number of *shards* each batch is cut into (step 2): the shards are dealt to the ranks in contiguous runs
//! ([`split_ranges`]), and each rank runs its own on its threads, with the child RNGs of those shards (every
//! rank splits all of them off the master, so the streams are the shards', not the ranks'). The gradients are
//! then added in shard order by a reduce-scatter that is ours, not the MPI library's: rank `r` receives
//! segment `r` of every shard's gradient and adds them exactly as step 3 does, then every rank gathers the
//! sums. The losses, and the worker state `after_update` reads ([`Model::update_state`]), are gathered in
//! shard order too. So the weights depend on the shard count only: 1 process of 2 threads and 2 processes of
//! 1 thread give bit-identical checkpoints, and a run may resume on another layout of the same shard count.
//! Every rank makes the same decisions (the same sums), so none waits for ever on another that stopped;
//! rank 0 alone writes the checkpoint, the loss log and the final model, and calls `progress`.
//!
//! # Resume
//! [`train`] with `resume = true` loads `<out>/checkpoint.safetensors`, checks that its config equals this
//! run's (model config and training config; `stop_at` is not part of it, and `steps` may grow, which extends a
//! finished run, and the learning-rate schedule may change from the checkpoint's step on, which branches a
//! run into, say, a decay), restores
//! everything above, truncates the loss log to the saved step and continues: a run of N steps and a run stopped
//! at any checkpoint and resumed to N end with bit-identical weights (tested in `tests/train_resume.rs`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::comm::{Comm, SingleProcess};
use crate::io::checkpoint::{self, CheckpointError, TrainState};
use crate::optim::{Adam, AdamConfig, OptimStateError, Schedule};
use crate::params::{Grads, Params};
use crate::rng::Rng;
use phasewise_kernels::fpenv::FlushDenormals;

/// Mixes the epoch number into the permutation seed.
const EPOCH_SALT: u64 = 0x9E37_79B9_7F4A_7C15;

/// A loss value and its named terms (each already weighted; `total` is what is optimised).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Loss {
    pub total: f64,
    /// `(name, value)` in a fixed order (the same names every step); logged as CSV columns.
    pub terms: Vec<(&'static str, f64)>,
}

impl From<f64> for Loss {
    fn from(total: f64) -> Self {
        Loss { total, terms: Vec::new() }
    }
}

impl Loss {
    /// `Σ_i w_i loss_i` term by term (terms matched by position).
    fn weighted_sum(parts: &[(f64, Loss)]) -> Loss {
        let mut out = Loss {
            total: 0.0,
            terms: parts.first().map(|(_, l)| l.terms.iter().map(|&(n, _)| (n, 0.0)).collect()).unwrap_or_default(),
        };
        for (w, l) in parts {
            out.total += w * l.total;
            for (o, &(_, v)) in out.terms.iter_mut().zip(&l.terms) {
                o.1 += w * v;
            }
        }
        out
    }
}

/// Where a training step is: passed to the model so it can run curricula, teacher-forcing schedules, ...
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StepInfo {
    /// Updates applied before this step (0-based).
    pub step: u64,
    /// Total steps of the run.
    pub total_steps: u64,
    pub epoch: u64,
    /// Which worker (thread) this is, `0..threads`.
    pub worker: usize,
}

/// What the training loop needs from a model. Implemented by a per-thread worker: it holds the model's layers
/// (ids only) and its forward/backward caches; [`train`] clones it once per thread.
pub trait Model: Clone + Send {
    /// Number of training items (batches draw indices `0..train_len()`).
    fn train_len(&self) -> usize;
    /// Number of held-out validation items (0: no validation loss).
    fn val_len(&self) -> usize;
    /// Mean loss over the training items `batch`, and its gradient ACCUMULATED into `g` (zeroed by the caller).
    /// `rng` is this worker's stream for this step (dropout, noise, sampling).
    fn batch_loss_and_grads(
        &mut self, p: &Params, g: &mut Grads, batch: &[usize], rng: &mut Rng, info: StepInfo,
    ) -> Loss;
    /// Mean loss over the validation items `items`, no gradients (Mode::Eval unless the model says otherwise).
    fn val_loss(&mut self, p: &Params, items: &[usize]) -> Loss;
    /// After the optimizer update, with every worker (in thread order) as it was after its forward/backward:
    /// fold state that is not learned by gradient (batch-norm running statistics) into `p`. Default: nothing.
    fn after_update(_workers: &[Self], _p: &mut Params) {}
    /// What `after_update` reads of this worker after its forward/backward, as floats, so that a run over
    /// several processes can hand it to the ranks that did not run this shard ([`Model::load_update_state`]
    /// on their stand-in worker). Default: nothing, for models whose `after_update` reads no worker state.
    fn update_state(&self) -> Vec<f32> {
        Vec::new()
    }
    /// Make this (stand-in) worker look, to `after_update`, like the one whose [`Model::update_state`] this is.
    fn load_update_state(&mut self, _state: &[f32]) {}
    /// Before the first step and after every update (after `after_update`): derived, read-only forms of the
    /// weights the workers use, such as prepacked GEMM operands (`Params::prepack_matrix`). Default: nothing.
    fn prepare_params(&self, _p: &mut Params) {}
}

/// The training hyper-parameters (saved in the checkpoint; a resume must use the same ones).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainConfig {
    pub steps: u64,
    pub batch_size: usize,
    /// Data-parallel shards of each batch: threads of one process, or threads per process times processes
    /// over MPI (results are bit-identical for a given count however the shards are spread, not across counts).
    pub threads: usize,
    pub seed: u64,
    /// Global gradient-norm clip (None: no clipping).
    pub clip_norm: Option<f64>,
    pub optim: AdamConfig,
    pub schedule: Schedule,
    /// Checkpoint every this many steps (0: only at the end).
    pub checkpoint_every: u64,
    /// Validation loss every this many steps (0: only at the end).
    pub val_every: u64,
    /// Validation items evaluated each time (the first ones of the held-out set; capped at `val_len`).
    pub val_items: usize,
}

impl TrainConfig {
    /// A config with the paper's optimizer (AMSGrad, METHOD §3.4) at constant lr 1e-3 and no clipping.
    pub fn new(steps: u64, batch_size: usize, seed: u64) -> Self {
        TrainConfig {
            steps,
            batch_size,
            threads: 2,
            seed,
            clip_norm: None,
            optim: AdamConfig::paper(),
            schedule: Schedule::Constant { lr: 1e-3 },
            checkpoint_every: 500,
            val_every: 100,
            val_items: 256,
        }
    }
}

/// Where outputs go and how to start.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Output directory (created if missing): `checkpoint.safetensors`, `model.safetensors`, `loss.csv`.
    pub out_dir: PathBuf,
    /// Continue from `<out_dir>/checkpoint.safetensors`.
    pub resume: bool,
    /// Stop (with a checkpoint) after this many steps, as if interrupted there; `None`: run to `steps`.
    /// Not part of the config, so a stopped run can be resumed to the end.
    pub stop_at: Option<u64>,
}

impl RunOptions {
    pub fn new(out_dir: impl Into<PathBuf>) -> Self {
        RunOptions { out_dir: out_dir.into(), resume: false, stop_at: None }
    }

    pub fn checkpoint_path(&self) -> PathBuf {
        self.out_dir.join(CHECKPOINT_FILE)
    }

    pub fn model_path(&self) -> PathBuf {
        self.out_dir.join(MODEL_FILE)
    }

    pub fn loss_csv_path(&self) -> PathBuf {
        self.out_dir.join(LOSS_CSV)
    }
}

pub use crate::io::checkpoint::{CHECKPOINT_FILE, MODEL_FILE};
pub const LOSS_CSV: &str = "loss.csv";

/// One row of the loss log.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LogRow {
    /// Updates applied including this one (1-based).
    pub step: u64,
    pub epoch: u64,
    pub lr: f32,
    /// The batch loss (`Loss::total`) and its terms.
    pub loss: f64,
    pub terms: Vec<(String, f64)>,
    /// Before clipping.
    pub grad_norm: f64,
    /// Validation loss and terms, on the rows where it was computed.
    pub val: Option<f64>,
    pub val_terms: Vec<(String, f64)>,
}

fn owned_terms(l: &Loss) -> Vec<(String, f64)> {
    l.terms.iter().map(|&(n, v)| (n.to_string(), v)).collect()
}

/// What the progress callback sees after every step.
#[derive(Clone, Debug)]
pub struct Progress<'a> {
    pub step: u64,
    pub total_steps: u64,
    /// Step this process started from (non-zero after a resume), for the ETA.
    pub start_step: u64,
    pub row: &'a LogRow,
    /// The most recent validation loss, if any so far.
    pub last_val: Option<f64>,
    /// Seconds since this process started training.
    pub elapsed: f64,
}

impl Progress<'_> {
    /// Seconds left at the current rate.
    pub fn eta_seconds(&self) -> f64 {
        let done = (self.step - self.start_step) as f64;
        if done <= 0.0 {
            return f64::NAN;
        }
        self.elapsed / done * (self.total_steps - self.step) as f64
    }
}

/// How training can fail. Every message says what to do.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("non-finite {what} at step {step}{}: training stopped; the last good checkpoint is kept (if one was written); lower the learning rate or enable --clip-norm", .slot.as_ref().map(|(s, i)| format!(" in {s}[{i}]")).unwrap_or_default())]
    NonFinite { step: u64, what: &'static str, slot: Option<(String, usize)> },
    // Transparent: the checkpoint error is the whole message (a `{0}` format plus `#[from]` printed it twice
    // in an error chain).
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("cannot resume: {0}")]
    Optim(#[from] OptimStateError),
    #[error("cannot resume from {}: {detail}", .path.display())]
    Resume { path: PathBuf, detail: String },
    #[error("cannot write {}: {source}; check that the directory is writable and has free space", .path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("invalid training setup: {0}")]
    Setup(String),
}

/// What a finished (or stopped) run returns.
#[derive(Clone, Debug)]
pub struct Outcome {
    pub steps_done: u64,
    pub log: Vec<LogRow>,
    /// The final validation loss (if there is a validation set).
    pub final_val: Option<f64>,
    /// Seconds of this process's training steps (forward, backward, reduction, update; not the validation
    /// passes or the checkpoints), over `steps_run` steps (fewer than `steps_done` after a resume).
    pub step_seconds: f64,
    pub steps_run: u64,
    /// Of those, seconds in the collective operations: waiting at the barrier before each step's reduction
    /// (for the slowest rank: load imbalance), and moving and adding the gradients and losses. 0 on one process.
    pub comm_wait_seconds: f64,
    pub comm_seconds: f64,
}

/// A shard's loss as it crosses processes: floats as bits (exact), term names owned.
#[derive(serde::Serialize, serde::Deserialize)]
struct ShardLoss {
    weight: u64,
    total: u64,
    terms: Vec<(String, u64)>,
}

/// What one rank sends the others after its shards of a pass: their losses and [`Model::update_state`]s.
#[derive(serde::Serialize, serde::Deserialize)]
struct ShardReport {
    losses: Vec<ShardLoss>,
    states: Vec<Vec<u32>>,
}

/// `Σ_i w_i loss_i` over `(w_i, total_i, terms_i)` term by term, in the given (shard) order.
fn weighted_sum_owned(parts: &[(f64, f64, Vec<(String, f64)>)]) -> (f64, Vec<(String, f64)>) {
    let mut terms: Vec<(String, f64)> =
        parts.first().map(|p| p.2.iter().map(|(n, _)| (n.clone(), 0.0)).collect()).unwrap_or_default();
    let mut total = 0.0;
    for (w, t, ts) in parts {
        total += w * t;
        for (o, (_, v)) in terms.iter_mut().zip(ts) {
            o.1 += w * v;
        }
    }
    (total, terms)
}

/// The losses of a pass's shards (this rank's, `local`, as `(weight, loss)`) summed in shard order over all
/// ranks, and every shard's update state (`local_states` are this rank's, in shard order) in shard order.
fn gather_pass(
    comm: &dyn Comm, local: &[(f64, Loss)], local_states: Vec<Vec<f32>>,
) -> ((f64, Vec<(String, f64)>), Vec<Vec<f32>>) {
    let own = |(w, l): &(f64, Loss)| (*w, l.total, owned_terms(l));
    if comm.size() == 1 {
        let parts: Vec<_> = local.iter().map(own).collect();
        return (weighted_sum_owned(&parts), local_states);
    }
    let report = ShardReport {
        losses: local
            .iter()
            .map(|(w, l)| ShardLoss {
                weight: w.to_bits(),
                total: l.total.to_bits(),
                terms: l.terms.iter().map(|&(n, v)| (n.to_string(), v.to_bits())).collect(),
            })
            .collect(),
        states: local_states.iter().map(|s| s.iter().map(|v| v.to_bits()).collect()).collect(),
    };
    let bytes = serde_json::to_vec(&report).expect("a shard report serialises");
    let mut parts = Vec::new();
    let mut states = Vec::new();
    for b in comm.all_gather_bytes(&bytes) {
        // Every rank runs this same build, so a report that does not parse is a bug, not user input.
        let r: ShardReport = serde_json::from_slice(&b).expect("another rank's shard report parses");
        for l in r.losses {
            let terms = l.terms.into_iter().map(|(n, v)| (n, f64::from_bits(v))).collect();
            parts.push((f64::from_bits(l.weight), f64::from_bits(l.total), terms));
        }
        states.extend(r.states.into_iter().map(|s| s.into_iter().map(f32::from_bits).collect::<Vec<f32>>()));
    }
    (weighted_sum_owned(&parts), states)
}

/// `total = Σ_k w_k g_k` over the pass's shards in shard order (`weights`, all of them), on every rank, from
/// this rank's shards' gradients `local` (contiguous, `counts[r]` shards on rank `r`). With several ranks:
/// rank `r` gets segment `r` of every shard's gradient (all-to-all), adds them in shard order with the same
/// kernel as one process (`axpy` is elementwise, so a segment's sum is bit for bit the whole one's), and every
/// rank gathers the segments. Each rank sends and receives about `(local shards + 1)` gradients' worth,
/// spread over the others, whatever the rank count.
fn reduce_grads(
    comm: &dyn Comm, weights: &[f64], local: &[&Grads], counts: &[usize], total: &mut Grads, buf: &mut Vec<f32>,
) {
    if comm.size() == 1 {
        total.zero();
        for (w, g) in weights.iter().zip(local) {
            phasewise_kernels::vec::axpy(*w as f32, g.as_slice(), total.as_mut_slice());
        }
        return;
    }
    let n = total.as_slice().len();
    let segs = split_ranges(n, comm.size());
    let me = &segs[comm.rank()];
    // Rank k's part is segment k of each local shard in shard order; with one local shard that is the
    // gradient itself (the segments are contiguous in rank order), so 12 MB are not copied for nothing.
    let packed: Vec<f32>;
    let send: &[f32] = if let [g] = local {
        g.as_slice()
    } else {
        packed =
            segs.iter().flat_map(|seg| local.iter().flat_map(move |g| &g.as_slice()[seg.clone()])).copied().collect();
        &packed
    };
    let send_counts: Vec<usize> = segs.iter().map(|s| s.len() * local.len()).collect();
    let recv_counts: Vec<usize> = counts.iter().map(|c| c * me.len()).collect();
    buf.resize(weights.len() * me.len(), 0.0);
    comm.all_to_all_f32(send, &send_counts, buf, &recv_counts);
    let mut mine = vec![0.0f32; me.len()];
    for (k, w) in weights.iter().enumerate() {
        phasewise_kernels::vec::axpy(*w as f32, &buf[k * me.len()..(k + 1) * me.len()], &mut mine);
    }
    let seg_counts: Vec<usize> = segs.iter().map(|s| s.len()).collect();
    comm.all_gather_f32(&mine, total.as_mut_slice(), &seg_counts);
}

/// The JSON stored as the checkpoint config: the model's own config plus the training config.
fn run_config_json(model_config: &serde_json::Value, cfg: &TrainConfig) -> String {
    serde_json::json!({ "model": model_config, "train": cfg }).to_string()
}

/// Whether two run configs differ only in `train.steps`, the new one larger: a finished run extended. Every
/// step-dependent setting (a cosine schedule's `t0`, a linear decay's `end`) is stored in the config as a
/// number and must still match, so an accepted extension continues exactly as a run started with the larger
/// `steps` and those settings (tested in `tests/train_resume.rs`).
fn same_run_longer(saved: &str, now: &str) -> bool {
    let (Ok(mut a), Ok(mut b)) = (serde_json::from_str::<serde_json::Value>(saved), serde_json::from_str(now)) else {
        return false;
    };
    let take_steps = |v: &mut serde_json::Value| v.get_mut("train")?.as_object_mut()?.remove("steps")?.as_u64();
    match (take_steps(&mut a), take_steps(&mut b)) {
        (Some(old), Some(new)) => new > old && a == b,
        _ => false,
    }
}

/// Whether two run configs differ only in the learning-rate schedule (and possibly `train.steps`):
/// a run continued on another schedule, e.g. a constant-rate run branched into a decay. Returns the saved
/// schedule, so [`train`] can check, once it knows the checkpoint's step, that both schedules gave the same
/// rate at every update already taken. Then the continued run equals a run started with the new schedule.
fn same_run_other_schedule(saved: &str, now: &str) -> Option<Schedule> {
    let mut a = serde_json::from_str::<serde_json::Value>(saved).ok()?;
    let mut b = serde_json::from_str::<serde_json::Value>(now).ok()?;
    let take = |v: &mut serde_json::Value| {
        let train = v.get_mut("train")?.as_object_mut()?;
        Some((train.remove("steps")?.as_u64()?, train.remove("schedule")?))
    };
    // `steps` may also shrink here: nothing but the end of the loop depends on it (train checks that it is
    // not before the checkpoint's step), and a branch into a decay usually ends earlier than the constant run.
    let ((_, old_schedule), (_, new_schedule)) = (take(&mut a)?, take(&mut b)?);
    (old_schedule != new_schedule && a == b).then_some(())?;
    serde_json::from_value(old_schedule).ok()
}

/// The first update `s < taken` at which `old` and `new` give different learning rates (compared bit for
/// bit), if any.
fn first_schedule_divergence(old: &Schedule, new: &Schedule, taken: u64) -> Option<u64> {
    (0..taken).find(|&s| old.lr(s).to_bits() != new.lr(s).to_bits())
}

/// The settings that differ between a checkpoint's run config and this run's, as `path: checkpoint X, this
/// run Y` (at most 6, then a count), with what to do. A config is kilobytes of JSON (the skeleton's offsets),
/// so the whole of both would bury the one option that changed.
fn resume_mismatch(saved: &str, now: &str) -> String {
    let (Ok(a), Ok(b)) = (serde_json::from_str::<serde_json::Value>(saved), serde_json::from_str(now)) else {
        return "the checkpoint's run config is not valid JSON; start a new run (without --resume) or use another \
                checkpoint"
            .into();
    };
    let mut diffs = Vec::new();
    json_diff("", &a, &b, &mut diffs);
    let only_steps_and_schedule = diffs.iter().all(|(p, _, _)| p == "train.steps" || p.starts_with("train.schedule"));
    let shown: Vec<String> =
        diffs.iter().take(6).map(|(p, x, y)| format!("{p}: checkpoint {x}, this run {y}")).collect();
    let more = if diffs.len() > 6 { format!(" (and {} more)", diffs.len() - 6) } else { String::new() };
    let steps_changed = diffs.iter().any(|(p, _, _)| p == "train.steps");
    let schedule_changed = diffs.iter().any(|(p, _, _)| p.starts_with("train.schedule"));
    let advice = if only_steps_and_schedule && steps_changed && schedule_changed {
        "this stage's learning-rate schedule is derived from --steps, so a run cannot be lengthened on resume: \
         resume with the original --steps, or start a new run"
    } else {
        "resume with the same options (only --steps may grow)"
    };
    format!("its run config differs: {}{more}; {advice}", shown.join("; "))
}

/// Leaf paths where `a` and `b` differ, with both values (`-` where one side lacks the key).
fn json_diff(path: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<(String, String, String)>) {
    use serde_json::Value;
    let join = |k: &str| if path.is_empty() { k.to_string() } else { format!("{path}.{k}") };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                match (x.get(k), y.get(k)) {
                    (Some(u), Some(v)) => json_diff(&join(k), u, v, out),
                    (u, v) => out.push((join(k), u.map_or("-".into(), short_json), v.map_or("-".into(), short_json))),
                }
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                json_diff(&join(&i.to_string()), u, v, out);
            }
        }
        _ if a != b => out.push((path.to_string(), short_json(a), short_json(b))),
        _ => {}
    }
}

fn short_json(v: &serde_json::Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 60 {
        format!("{}...", s.chars().take(57).collect::<String>())
    } else {
        s
    }
}

/// `n` items split into `parts` contiguous chunks whose sizes differ by at most one (the first get the extra).
pub fn split_ranges(n: usize, parts: usize) -> Vec<std::ops::Range<usize>> {
    let parts = parts.max(1);
    let (q, r) = (n / parts, n % parts);
    let mut out = Vec::with_capacity(parts);
    let mut start = 0;
    for i in 0..parts {
        let len = q + usize::from(i < r);
        out.push(start..start + len);
        start += len;
    }
    out
}

/// The data order of one epoch.
pub fn epoch_permutation(seed: u64, epoch: u64, n: usize) -> Vec<usize> {
    let mut perm: Vec<usize> = (0..n).collect();
    Rng::new(seed ^ EPOCH_SALT.wrapping_mul(epoch + 1)).shuffle(&mut perm);
    perm
}

/// `f(item)` for each item on its own scoped thread, results in item order (one item runs on the calling
/// thread). Workers never share state, so the results do not depend on scheduling.
///
/// Every worker flushes subnormals to zero (`fpenv`): a trained network's gradients hold enough of them that
/// a sampler step on the shipped model took 0.95 s without and 0.53 s with the flush (the same
/// checkpoint, 100 steps each, machine otherwise idle); random weights (the benchmarks) hardly have any.
fn par_map<T: Send, R: Send>(items: Vec<T>, f: impl Fn(T) -> R + Sync) -> Vec<R> {
    let _flush = FlushDenormals::new();
    if items.len() == 1 {
        return items.into_iter().map(f).collect();
    }
    std::thread::scope(|s| {
        let f = &f;
        let handles: Vec<_> = items
            .into_iter()
            .map(|it| {
                s.spawn(move || {
                    let _flush = FlushDenormals::new();
                    f(it)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("a training worker panicked")).collect()
    })
}

/// Validation loss over the first `val_items` held-out items (mean over items), split over the workers like a
/// batch. `None` when there is no validation set.
pub fn validation_loss<M: Model>(workers: &mut [M], p: &Params, val_items: usize) -> Option<Loss> {
    let n = workers.first()?.val_len().min(val_items);
    if n == 0 {
        return None;
    }
    let threads = workers.len().min(n);
    let items: Vec<usize> = (0..n).collect();
    let jobs: Vec<_> = workers[..threads].iter_mut().zip(split_ranges(n, threads)).collect();
    let parts = par_map(jobs, |(w, c)| (c.len() as f64 / n as f64, w.val_loss(p, &items[c])));
    Some(Loss::weighted_sum(&parts))
}

/// [`validation_loss`] with its shards dealt over the ranks of `comm` as a batch's are, summed in shard
/// order on every rank: `(total, terms)`.
fn validation_loss_with<M: Model>(
    comm: &dyn Comm, workers: &mut [M], p: &Params, val_items: usize,
) -> Option<(f64, Vec<(String, f64)>)> {
    let n = workers.first()?.val_len().min(val_items);
    if n == 0 {
        return None;
    }
    let threads = workers.len().min(n);
    let items: Vec<usize> = (0..n).collect();
    let ranges = split_ranges(n, threads);
    let mine = split_ranges(threads, comm.size())[comm.rank()].clone();
    let jobs: Vec<_> = workers[mine.clone()].iter_mut().zip(ranges[mine].iter().cloned()).collect();
    let parts = par_map(jobs, |(w, c)| (c.len() as f64 / n as f64, w.val_loss(p, &items[c])));
    Some(gather_pass(comm, &parts, Vec::new()).0)
}

/// Write the loss log as CSV (atomically): `step,epoch,lr,loss,grad_norm,val_loss,<terms>,val_<terms>`;
/// `val_*` cells are empty on rows without a validation pass.
pub fn write_loss_csv(path: &Path, log: &[LogRow]) -> Result<(), TrainError> {
    let names: Vec<&str> = log.first().map(|r| r.terms.iter().map(|t| t.0.as_str()).collect()).unwrap_or_default();
    let val_names: Vec<&str> = log
        .iter()
        .find(|r| r.val.is_some())
        .map(|r| r.val_terms.iter().map(|t| t.0.as_str()).collect())
        .unwrap_or_default();
    let mut s = String::from("step,epoch,lr,loss,grad_norm,val_loss");
    names.iter().for_each(|n| s.push_str(&format!(",{n}")));
    val_names.iter().for_each(|n| s.push_str(&format!(",val_{n}")));
    s.push('\n');
    for r in log {
        s.push_str(&format!("{},{},{:e},{:e},{:e},", r.step, r.epoch, r.lr, r.loss, r.grad_norm));
        if let Some(v) = r.val {
            s.push_str(&format!("{v:e}"));
        }
        r.terms.iter().for_each(|t| s.push_str(&format!(",{:e}", t.1)));
        for i in 0..val_names.len() {
            s.push(',');
            if let Some(t) = r.val_terms.get(i) {
                s.push_str(&format!("{:e}", t.1));
            }
        }
        s.push('\n');
    }
    checkpoint::write_atomic(path, s.as_bytes()).map_err(TrainError::from)
}

/// Plot a loss log (as read by [`read_loss_csv`]) to a PNG, atomically: the train loss per step (faint), its
/// running mean over 25 steps, and the validation loss, on a log scale. Written next to `loss.csv` at every
/// checkpoint so a long run can be watched; `phasewise train plot` redraws it from any CSV.
pub fn write_loss_png(path: &Path, title: &str, rows: &[(u64, f64, Option<f64>)]) -> Result<(), TrainError> {
    use crate::plot::Color;
    use crate::plot::{Chart, Series};
    const WINDOW: usize = 25;
    let steps: Vec<f64> = rows.iter().map(|r| r.0 as f64).collect();
    let loss: Vec<f64> = rows.iter().map(|r| r.1).collect();
    let mut mean = Vec::with_capacity(loss.len());
    let mut sum = 0.0;
    for (i, l) in loss.iter().enumerate() {
        sum += l;
        if i >= WINDOW {
            sum -= loss[i - WINDOW];
        }
        mean.push(sum / (i + 1).min(WINDOW) as f64);
    }
    let (vs, vl): (Vec<f64>, Vec<f64>) = rows.iter().filter_map(|r| r.2.map(|v| (r.0 as f64, v))).unzip();
    let chart = Chart::new(title)
        .x_label("step")
        .y_label("loss")
        .log_y(true)
        .add(Series::line("train (per step)", &steps, &loss).color(Color::rgb(200, 200, 215)).width(1.0))
        .add(Series::line(format!("train ({WINDOW}-step mean)"), &steps, &mean))
        .add(Series::line("validation", &vs, &vl));
    chart.write_png(path).map_err(|e| TrainError::Setup(format!("cannot write the loss plot {}: {e}", path.display())))
}

/// Read back `(step, loss, val_loss)` of a loss CSV written by [`write_loss_csv`] (for plots).
pub fn read_loss_csv(path: &Path) -> Result<Vec<(u64, f64, Option<f64>)>, TrainError> {
    let text = std::fs::read_to_string(path).map_err(|source| TrainError::Io { path: path.to_path_buf(), source })?;
    let mut out = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 6 {
            continue;
        }
        let (Ok(step), Ok(loss)) = (f[0].parse::<u64>(), f[3].parse::<f64>()) else {
            continue;
        };
        out.push((step, loss, f[5].parse::<f64>().ok()));
    }
    Ok(out)
}

/// A [`LogRow`] with every float as its bit pattern: the checkpoint header is JSON, and serde_json's default
/// float parser can be one ulp off (and the checkpoint's checksum is over the re-serialised header), so the log
/// goes in as integers, which JSON carries exactly.
#[derive(serde::Serialize, serde::Deserialize)]
struct LogRowBits {
    step: u64,
    epoch: u64,
    lr: u32,
    loss: u64,
    terms: Vec<(String, u64)>,
    grad_norm: u64,
    val: Option<u64>,
    val_terms: Vec<(String, u64)>,
}

impl From<&LogRow> for LogRowBits {
    fn from(r: &LogRow) -> Self {
        let bits = |t: &[(String, f64)]| t.iter().map(|(n, v)| (n.clone(), v.to_bits())).collect();
        LogRowBits {
            step: r.step,
            epoch: r.epoch,
            lr: r.lr.to_bits(),
            loss: r.loss.to_bits(),
            terms: bits(&r.terms),
            grad_norm: r.grad_norm.to_bits(),
            val: r.val.map(f64::to_bits),
            val_terms: bits(&r.val_terms),
        }
    }
}

impl From<LogRowBits> for LogRow {
    fn from(r: LogRowBits) -> Self {
        let floats = |t: Vec<(String, u64)>| t.into_iter().map(|(n, v)| (n, f64::from_bits(v))).collect();
        LogRow {
            step: r.step,
            epoch: r.epoch,
            lr: f32::from_bits(r.lr),
            loss: f64::from_bits(r.loss),
            terms: floats(r.terms),
            grad_norm: f64::from_bits(r.grad_norm),
            val: r.val.map(f64::from_bits),
            val_terms: floats(r.val_terms),
        }
    }
}

/// Everything a checkpoint carries besides the weights.
struct Position<'a> {
    optimizer: &'a Adam,
    master: &'a Rng,
    step: u64,
    epoch: u64,
    cursor: usize,
    log: &'a [LogRow],
}

fn save_checkpoint(
    path: &Path, csv: &Path, params: &Params, config_json: &str, pos: Position,
) -> Result<(), TrainError> {
    let mut st = TrainState::new(pos.step);
    st.optim = Some(pos.optimizer.state.clone());
    st.rngs = BTreeMap::from([("master".to_string(), pos.master.state())]);
    let rows: Vec<LogRowBits> = pos.log.iter().map(LogRowBits::from).collect();
    let log = serde_json::to_value(rows).map_err(|e| TrainError::Setup(format!("loss log does not serialise: {e}")))?;
    st.extra = serde_json::json!({ "epoch": pos.epoch, "cursor": pos.cursor, "log": log });
    checkpoint::save(path, params, config_json, Some(&st))?;
    write_loss_csv(csv, pos.log)?;
    let rows: Vec<(u64, f64, Option<f64>)> = pos.log.iter().map(|r| (r.step, r.loss, r.val)).collect();
    write_loss_png(&csv.with_extension("png"), "training loss", &rows)
}

/// Train `params` with `model` (cloned to `cfg.threads` workers). `model_config` is the model's own config
/// (saved, with `cfg`, in every checkpoint and the final model as `{"model": .., "train": ..}`).
/// `progress` is called after each step.
pub fn train<M: Model>(
    model: &M, params: &mut Params, model_config: &serde_json::Value, cfg: &TrainConfig, opts: &RunOptions,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Outcome, TrainError> {
    train_with(&SingleProcess, model, params, model_config, cfg, opts, progress)
}

/// [`train`] on every rank of `comm` (module docs, "Several processes"): each rank calls it with the same
/// arguments; `cfg.threads` is the total shard count, and this rank runs its share of the shards on as many
/// threads. `progress` is called on rank 0 only; the other ranks' `Outcome` has the same log.
pub fn train_with<M: Model>(
    comm: &dyn Comm, model: &M, params: &mut Params, model_config: &serde_json::Value, cfg: &TrainConfig,
    opts: &RunOptions, progress: &mut dyn FnMut(&Progress),
) -> Result<Outcome, TrainError> {
    if cfg.batch_size == 0 || cfg.threads == 0 {
        return Err(TrainError::Setup(format!(
            "batch size ({}) and threads ({}) must be at least 1",
            cfg.batch_size, cfg.threads
        )));
    }
    let n_train = model.train_len();
    if n_train < cfg.batch_size {
        return Err(TrainError::Setup(format!(
            "{n_train} training items, fewer than one batch of {}; lower the batch size or add data",
            cfg.batch_size
        )));
    }
    std::fs::create_dir_all(&opts.out_dir).map_err(|source| TrainError::Io { path: opts.out_dir.clone(), source })?;
    let config_json = run_config_json(model_config, cfg);
    let (ck_path, csv_path) = (opts.checkpoint_path(), opts.loss_csv_path());

    let mut optimizer = Adam::new(cfg.optim, params);
    let mut master = Rng::new(cfg.seed);
    let (mut step, mut epoch, mut cursor) = (0u64, 0u64, 0usize);
    let mut log: Vec<LogRow> = Vec::new();
    if opts.resume {
        let mut saved_schedule = None;
        let (_, state) = checkpoint::load(&ck_path, params, |saved| {
            if saved == config_json || same_run_longer(saved, &config_json) {
                Ok(())
            } else if let Some(old) = same_run_other_schedule(saved, &config_json) {
                saved_schedule = Some(old);
                Ok(())
            } else {
                Err(resume_mismatch(saved, &config_json))
            }
        })?;
        let bad = |d: &str| TrainError::Resume { path: ck_path.clone(), detail: d.to_string() };
        let state = state.ok_or_else(|| bad("it holds weights only, no training state"))?;
        if let Some(old) = saved_schedule {
            if cfg.steps < state.step {
                return Err(bad(&format!(
                    "the checkpoint is at step {}, after this run's last step {}; give --steps {} or more",
                    state.step, cfg.steps, state.step
                )));
            }
            if let Some(s) = first_schedule_divergence(&old, &cfg.schedule, state.step) {
                return Err(bad(&format!(
                    "the new learning-rate schedule changes update {s} (lr {:e} in the checkpoint's run, {:e} now), \
                     which the checkpoint (step {}) has already taken; a schedule may change only from the \
                     checkpoint's step on (e.g. start a decay at step {} or later; where a stage derives its \
                     schedule from --steps, keep the original --steps)",
                    old.lr(s),
                    cfg.schedule.lr(s),
                    state.step,
                    state.step
                )));
            }
        }
        optimizer = Adam::with_state(cfg.optim, params, state.optim.ok_or_else(|| bad("it has no optimizer state"))?)?;
        master = Rng::from_state(*state.rngs.get("master").ok_or_else(|| bad("it has no RNG state"))?);
        step = state.step;
        epoch = state.extra.get("epoch").and_then(|v| v.as_u64()).ok_or_else(|| bad("no data cursor (epoch)"))?;
        cursor = state.extra.get("cursor").and_then(|v| v.as_u64()).ok_or_else(|| bad("no data cursor (position)"))?
            as usize;
        let rows: Vec<LogRowBits> = serde_json::from_value(state.extra.get("log").cloned().unwrap_or_default())
            .map_err(|e| bad(&format!("its loss log is malformed ({e})")))?;
        log = rows.into_iter().map(LogRow::from).collect();
    }

    // The reduction, clipping and optimizer run on this thread: the moments of AMSGrad fill with subnormals
    // (v = β₂ v + (1 - β₂) g² of tiny gradients), and the update of the shipped sampler's 3 M parameters took
    // 46 ms of a 0.4 s step without the flush. The workers set their own (`par_map`).
    let _flush = FlushDenormals::new();
    let mut workers: Vec<M> = (0..cfg.threads).map(|_| model.clone()).collect();
    let mut total = params.new_grads();
    let mut perm = epoch_permutation(cfg.seed, epoch, n_train);
    let (start_step, t0) = (step, Instant::now());
    let end = opts.stop_at.map_or(cfg.steps, |s| s.min(cfg.steps));
    let mut last_val = log.iter().rev().find_map(|r| r.val);
    let threads = cfg.threads.min(cfg.batch_size);
    let chunks = split_ranges(cfg.batch_size, threads);
    let n = cfg.batch_size as f64;
    let weights: Vec<f64> = chunks.iter().map(|c| c.len() as f64 / n).collect();
    // This rank's shards of a step, and every rank's count (a contiguous run each, in rank order).
    let per_rank: Vec<usize> = split_ranges(threads, comm.size()).iter().map(|r| r.len()).collect();
    let mine = split_ranges(threads, comm.size())[comm.rank()].clone();
    let root = comm.rank() == 0;
    // Gradients of this rank's shards only (a stand-in worker of another rank's shard needs none).
    let mut grads: Vec<Grads> = mine.clone().map(|_| params.new_grads()).collect();
    let (mut comm_wait, mut comm_time, mut step_seconds) = (0.0f64, 0.0f64, 0.0f64);
    let mut buf = Vec::new();

    model.prepare_params(params);
    while step < end {
        if cursor + cfg.batch_size > n_train {
            epoch += 1;
            cursor = 0;
            perm = epoch_permutation(cfg.seed, epoch, n_train);
        }
        let t_step = Instant::now();
        let batch = &perm[cursor..cursor + cfg.batch_size];
        // Every shard's stream, on every rank, so that the master advances alike everywhere.
        let rngs: Vec<Rng> = (0..threads).map(|_| master.split()).collect();
        let p: &Params = params;
        let jobs: Vec<_> = workers[mine.clone()]
            .iter_mut()
            .zip(grads.iter_mut())
            .zip(mine.clone())
            .map(|((w, g), k)| (k, w, g, rngs[k].clone(), &batch[chunks[k].clone()]))
            .collect();
        let parts = par_map(jobs, |(k, w, g, mut rng, items)| {
            g.zero();
            let info = StepInfo { step, total_steps: cfg.steps, epoch, worker: k };
            (items.len() as f64 / n, w.batch_loss_and_grads(p, g, items, &mut rng, info))
        });
        let states: Vec<Vec<f32>> =
            if comm.size() > 1 { workers[mine.clone()].iter().map(M::update_state).collect() } else { Vec::new() };
        let t_wait = Instant::now();
        comm.barrier();
        let t_comm = Instant::now();
        let ((loss_total, loss_terms), states) = gather_pass(comm, &parts, states);
        let local: Vec<&Grads> = grads.iter().collect();
        reduce_grads(comm, &weights, &local, &per_rank, &mut total, &mut buf);
        if comm.size() > 1 {
            comm_wait += (t_comm - t_wait).as_secs_f64();
            comm_time += t_comm.elapsed().as_secs_f64();
            for (k, st) in states.iter().enumerate() {
                if !mine.contains(&k) {
                    workers[k].load_update_state(st);
                }
            }
        }
        if !loss_total.is_finite() {
            return Err(TrainError::NonFinite { step: step + 1, what: "loss", slot: None });
        }
        if let Some((slot, i)) = params.first_non_finite(total.as_slice()) {
            return Err(TrainError::NonFinite { step: step + 1, what: "gradient", slot: Some((slot.name.clone(), i)) });
        }
        let grad_norm = match cfg.clip_norm {
            Some(max) => total.clip_norm(max),
            None => total.norm(),
        };
        let lr = cfg.schedule.lr(step);
        optimizer.step(params, &total, lr);
        M::after_update(&workers[..threads], params);
        model.prepare_params(params);
        if let Some((slot, i)) = params.first_non_finite(params.as_slice()) {
            return Err(TrainError::NonFinite {
                step: step + 1,
                what: "parameter after the update",
                slot: Some((slot.name.clone(), i)),
            });
        }
        step_seconds += t_step.elapsed().as_secs_f64();
        cursor += cfg.batch_size;
        step += 1;
        let val = if (cfg.val_every > 0 && step % cfg.val_every == 0) || step == cfg.steps {
            validation_loss_with(comm, &mut workers, params, cfg.val_items)
        } else {
            None
        };
        if let Some(v) = &val {
            if !v.0.is_finite() {
                return Err(TrainError::NonFinite { step, what: "validation loss", slot: None });
            }
            last_val = Some(v.0);
        }
        log.push(LogRow {
            step,
            epoch,
            lr,
            loss: loss_total,
            terms: loss_terms,
            grad_norm,
            val: val.as_ref().map(|v| v.0),
            val_terms: val.map(|v| v.1).unwrap_or_default(),
        });
        let row = log.last().expect("just pushed");
        if root {
            progress(&Progress {
                step,
                total_steps: cfg.steps,
                start_step,
                row,
                last_val,
                elapsed: t0.elapsed().as_secs_f64(),
            });
        }
        if root && ((cfg.checkpoint_every > 0 && step % cfg.checkpoint_every == 0) || step == end) {
            let pos = Position { optimizer: &optimizer, master: &master, step, epoch, cursor, log: &log };
            save_checkpoint(&ck_path, &csv_path, params, &config_json, pos)?;
        }
    }
    if root && step == cfg.steps {
        checkpoint::save(&opts.model_path(), params, &config_json, None)?;
    }
    Ok(Outcome {
        steps_done: step,
        final_val: log.iter().rev().find_map(|r| r.val),
        log,
        step_seconds,
        steps_run: step - start_step,
        comm_wait_seconds: comm_wait,
        comm_seconds: comm_time,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A schedule derived from --steps (the BPMoE stage's linear decay) gets its own advice; an array of
    /// kilobytes that did not change is not printed.
    #[test]
    fn a_resume_mismatch_names_the_changed_settings() {
        let offsets: Vec<f64> = (0..500).map(f64::from).collect();
        let cfg = |steps: u64, lr: f64| {
            serde_json::json!({"model": {"offsets": offsets, "hidden": 256},
                "train": {"steps": steps, "schedule": {"LinearDecay": {"end": steps, "lr": lr}}}})
            .to_string()
        };
        let m = resume_mismatch(&cfg(2400, 1e-3), &cfg(3000, 1e-3));
        assert!(m.contains("train.schedule.LinearDecay.end: checkpoint 2400, this run 3000"), "{m}");
        assert!(m.contains("derived from --steps") && m.len() < 400, "{m}");
        let m = resume_mismatch(&cfg(2400, 1e-3), &cfg(2400, 5e-4));
        assert!(m.contains("train.schedule.LinearDecay.lr") && m.contains("same options"), "{m}");
        assert!(!m.contains("train.steps"), "{m}");
    }
}
