//! The shared training loop (`train::common`) on a toy model: exact resume, determinism, NaN stop, config
//! check on resume, and that it actually optimises.
//!
//! The toy model is linear regression `y = W x + b` onto a fixed random linear target, with the loop's
//! per-worker RNG used for input dropout (so a resume that restored the RNG wrongly would change the weights)
//! and a buffer slot updated in `after_update` from the workers' state (so that hook is covered). The loop's
//! ranks are checked here too, over a [`Comm`] of threads (the MPI one is `tools/tests/train_mpi.rs`).

use phasewise::io::checkpoint;
use phasewise::optim::Schedule;
use phasewise::params::{Grads, Init, ParamId, Params};
use phasewise::rng::Rng;
use phasewise::train::comm::Comm;
use phasewise::train::common::{train, train_with, Loss, Model, RunOptions, StepInfo, TrainConfig, TrainError};

const DIN: usize = 4;
const DOUT: usize = 3;

#[derive(Clone)]
struct Toy {
    w: ParamId,
    b: ParamId,
    seen: ParamId,
    xs: Vec<[f32; DIN]>,
    ys: Vec<[f32; DOUT]>,
    val: usize,
    /// Items of the last batch (after_update folds their count into `seen`).
    last_batch: usize,
    /// Step at which the gradient is poisoned with a NaN (NaN-stop test).
    poison_at: Option<u64>,
}

fn toy(p: &mut Params, n: usize, val: usize) -> Toy {
    let mut rng = Rng::new(11);
    let w = p.add("toy.w", &[DOUT, DIN], Init::KaimingUniform { fan_in: DIN }, &mut rng);
    let b = p.add("toy.b", &[DOUT], Init::Zeros, &mut rng);
    let seen = p.add_buffer("toy.seen", &[1], Init::Zeros, &mut rng);
    let target: Vec<f32> = (0..DOUT * DIN).map(|_| rng.range(-1.0, 1.0)).collect();
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for _ in 0..n + val {
        let x: [f32; DIN] = std::array::from_fn(|_| rng.normal());
        let y: [f32; DOUT] = std::array::from_fn(|o| (0..DIN).map(|i| target[o * DIN + i] * x[i]).sum::<f32>() + 0.5);
        xs.push(x);
        ys.push(y);
    }
    Toy { w, b, seen, xs, ys, val, last_batch: 0, poison_at: None }
}

impl Toy {
    fn item_loss(&self, p: &Params, i: usize, keep: [f32; DIN], g: Option<(&mut Grads, f32)>) -> f64 {
        let (w, b) = (p.value(self.w), p.value(self.b));
        let x: [f32; DIN] = std::array::from_fn(|k| self.xs[i][k] * keep[k]);
        let mut l = 0.0;
        let mut dy = [0.0f32; DOUT];
        for o in 0..DOUT {
            let y = (0..DIN).map(|k| w[o * DIN + k] * x[k]).sum::<f32>() + b[o];
            let d = y - self.ys[i][o];
            l += (d * d) as f64 / DOUT as f64;
            dy[o] = 2.0 * d / DOUT as f32;
        }
        if let Some((g, scale)) = g {
            for o in 0..DOUT {
                for k in 0..DIN {
                    g.get_mut(self.w)[o * DIN + k] += scale * dy[o] * x[k];
                }
                g.get_mut(self.b)[o] += scale * dy[o];
            }
        }
        l
    }
}

impl Model for Toy {
    fn train_len(&self) -> usize {
        self.xs.len() - self.val
    }
    fn val_len(&self) -> usize {
        self.val
    }
    fn batch_loss_and_grads(
        &mut self, p: &Params, g: &mut Grads, batch: &[usize], rng: &mut Rng, info: StepInfo,
    ) -> Loss {
        let scale = 1.0 / batch.len() as f32;
        let mut total = 0.0;
        for &i in batch {
            // Input dropout with p = 0.1, drawn from the loop's per-worker stream.
            let keep: [f32; DIN] = std::array::from_fn(|_| if rng.uniform() < 0.1 { 0.0 } else { 1.0 });
            total += self.item_loss(p, i, keep, Some((&mut *g, scale)));
        }
        if self.poison_at == Some(info.step + 1) {
            g.get_mut(self.b)[1] = f32::NAN;
        }
        self.last_batch = batch.len();
        let mean = total / batch.len() as f64;
        Loss { total: mean, terms: vec![("mse", mean)] }
    }
    fn val_loss(&mut self, p: &Params, items: &[usize]) -> Loss {
        let n = self.train_len();
        let total: f64 = items.iter().map(|&i| self.item_loss(p, n + i, [1.0; DIN], None)).sum();
        (total / items.len() as f64).into()
    }
    fn after_update(workers: &[Self], p: &mut Params) {
        let seen: usize = workers.iter().map(|w| w.last_batch).sum();
        p.value_mut(workers[0].seen)[0] += seen as f32;
    }
    fn update_state(&self) -> Vec<f32> {
        vec![self.last_batch as f32]
    }
    fn load_update_state(&mut self, state: &[f32]) {
        self.last_batch = state[0] as usize;
    }
}

fn config(steps: u64) -> TrainConfig {
    let mut cfg = TrainConfig::new(steps, 8, 5);
    cfg.checkpoint_every = 5;
    cfg.val_every = 4;
    cfg.val_items = 16;
    cfg.clip_norm = Some(10.0);
    cfg.schedule = phasewise::optim::Schedule::CosineRestarts { max: 1e-2, min: 1e-4, t0: 7, t_mult: 2 };
    cfg
}

fn run(
    dir: &std::path::Path, steps: u64, stop_at: Option<u64>, resume: bool, threads: usize,
) -> Result<(Params, Vec<f64>), TrainError> {
    run_on(dir, steps, None, stop_at, resume, threads)
}

/// [`run`] with another learning-rate schedule than [`config`]'s.
fn run_on(
    dir: &std::path::Path, steps: u64, schedule: Option<Schedule>, stop_at: Option<u64>, resume: bool, threads: usize,
) -> Result<(Params, Vec<f64>), TrainError> {
    let mut p = Params::new();
    let m = toy(&mut p, 37, 16);
    let mut cfg = config(steps);
    cfg.threads = threads;
    if let Some(schedule) = schedule {
        cfg.schedule = schedule;
    }
    let opts = RunOptions { out_dir: dir.to_path_buf(), resume, stop_at };
    let out = train(&m, &mut p, &serde_json::json!({"toy": 1}), &cfg, &opts, &mut |_| {})?;
    Ok((p, out.log.iter().map(|r| r.loss).collect()))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("phasewise-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn stopped_and_resumed_run_is_bit_identical_to_an_uninterrupted_one() {
    let (a, b) = (tmp("full"), tmp("split"));
    // 23 steps over 37 items with batch 8 crosses epoch boundaries (4 batches per epoch) and a cosine restart.
    let (full, full_log) = run(&a, 23, None, false, 2).unwrap();
    let (half, _) = run(&b, 23, Some(10), false, 2).unwrap();
    assert_ne!(half.as_slice(), full.as_slice(), "10 steps and 23 steps should differ");
    let (resumed, resumed_log) = run(&b, 23, None, true, 2).unwrap();
    let bits = |p: &Params| p.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&resumed), bits(&full), "resumed weights differ from the uninterrupted run");
    assert_eq!(resumed_log, full_log, "the restored loss log plus the new rows should equal the full log");
    // after_update ran once per step with the whole batch.
    let seen = resumed.value(resumed.id("toy.seen").unwrap())[0];
    assert_eq!(seen, (23 * 8) as f32);
    // The CSV has a header and one row per step.
    let csv = std::fs::read_to_string(b.join("loss.csv")).unwrap();
    assert_eq!(csv.lines().count(), 24);
    assert!(csv.lines().next().unwrap().starts_with("step,epoch,lr,loss,grad_norm,val_loss,mse"));
    assert!(b.join("model.safetensors").exists());
    // Same seed and thread count again: identical.
    let (again, _) = run(&tmp("again"), 23, None, false, 2).unwrap();
    assert_eq!(bits(&again), bits(&full));
}

#[test]
fn one_thread_also_resumes_exactly() {
    let (a, b) = (tmp("full1"), tmp("split1"));
    let (full, _) = run(&a, 12, None, false, 1).unwrap();
    run(&b, 12, Some(5), false, 1).unwrap();
    let (resumed, _) = run(&b, 12, None, true, 1).unwrap();
    assert_eq!(resumed.as_slice(), full.as_slice());
}

#[test]
fn non_finite_gradient_stops_naming_step_and_slot_and_keeps_the_last_checkpoint() {
    let dir = tmp("nan");
    let mut p = Params::new();
    let mut m = toy(&mut p, 37, 16);
    m.poison_at = Some(8);
    let opts = RunOptions::new(&dir);
    let err = train(&m, &mut p, &serde_json::json!({"toy": 1}), &config(20), &opts, &mut |_| {}).unwrap_err();
    match &err {
        TrainError::NonFinite { step, what, slot } => {
            assert_eq!(*step, 8);
            assert_eq!(*what, "gradient");
            assert_eq!(slot.as_ref().map(|(s, i)| (s.as_str(), *i)), Some(("toy.b", 1)));
        }
        e => panic!("expected NonFinite, got {e}"),
    }
    let msg = err.to_string();
    assert!(msg.contains("step 8") && msg.contains("toy.b[1]"), "{msg}");
    // The checkpoint on disk is the one of step 5 (checkpoint_every = 5), and it loads.
    let ck = checkpoint::Checkpoint::open(&dir.join("checkpoint.safetensors")).unwrap();
    assert_eq!(ck.step(), Some(5));
}

#[test]
fn a_finished_run_extended_with_more_steps_equals_the_longer_run() {
    // Only `steps` differs, and the schedule (t0 = 7) is fixed in steps: 12 steps, then resumed to 20, is
    // the 20-step run bit for bit.
    let (a, b) = (tmp("long"), tmp("extended"));
    let (full, full_log) = run(&a, 20, None, false, 2).unwrap();
    let (short, _) = run(&b, 12, None, false, 2).unwrap();
    assert_ne!(short.as_slice(), full.as_slice());
    let (extended, extended_log) = run(&b, 20, None, true, 2).unwrap();
    let bits = |p: &Params| p.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&extended), bits(&full), "the extended run's weights differ from the longer run's");
    assert_eq!(extended_log, full_log);
}

#[test]
fn a_run_branched_into_a_decay_equals_a_run_decayed_from_the_start() {
    // Constant for 12 steps, then resumed with a decay that starts at update 12: the same rates at every
    // update, so the same weights as a 20-step run on the decay schedule throughout.
    let constant = Schedule::Constant { lr: 1e-2 };
    let decay = Schedule::LinearDecay { lr: 1e-2, hold: 12, end: 18, final_lr: 1e-4 };
    let (a, b) = (tmp("decayed"), tmp("branched"));
    let (full, full_log) = run_on(&a, 20, Some(decay), None, false, 2).unwrap();
    // The constant run was meant to go to 30 steps; the branch ends earlier, at 20.
    let (constant_12, _) = run_on(&b, 30, Some(constant), Some(12), false, 2).unwrap();
    let (constant_20, _) = run_on(&tmp("constant20"), 20, Some(constant), None, false, 2).unwrap();
    assert_ne!(constant_20.as_slice(), full.as_slice(), "the decay should change the last 8 updates");
    assert_ne!(constant_12.as_slice(), full.as_slice());
    let (branched, branched_log) = run_on(&b, 20, Some(decay), None, true, 2).unwrap();
    let bits = |p: &Params| p.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&branched), bits(&full), "the branched run's weights differ from the decayed run's");
    assert_eq!(branched_log, full_log);
}

#[test]
fn a_schedule_that_rewrites_updates_already_taken_is_refused() {
    let dir = tmp("rewrite");
    run_on(&dir, 12, Some(Schedule::Constant { lr: 1e-2 }), None, false, 2).unwrap();
    // A decay from update 8 would have given updates 8..11 other rates than the checkpoint's run used.
    let early = Schedule::LinearDecay { lr: 1e-2, hold: 8, end: 18, final_lr: 1e-4 };
    let err = run_on(&dir, 20, Some(early), None, true, 2).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, TrainError::Resume { .. }), "{msg}");
    assert!(msg.contains("update 9") && msg.contains("step 12 or later"), "{msg}");
    // A branch cannot end before the checkpoint it starts from.
    let late = Schedule::LinearDecay { lr: 1e-2, hold: 12, end: 18, final_lr: 1e-4 };
    let err = run_on(&dir, 10, Some(late), None, true, 2).unwrap_err();
    assert!(err.to_string().contains("give --steps 12 or more"), "{err}");
    // A schedule change together with another option is still another run.
    let mut p = Params::new();
    let m = toy(&mut p, 37, 16);
    let mut cfg = config(20);
    cfg.schedule = Schedule::LinearDecay { lr: 1e-2, hold: 12, end: 18, final_lr: 1e-4 };
    cfg.threads = 1;
    let opts = RunOptions { out_dir: dir.clone(), resume: true, stop_at: None };
    let err = train(&m, &mut p, &serde_json::json!({"toy": 1}), &cfg, &opts, &mut |_| {}).unwrap_err();
    assert!(matches!(err, TrainError::Checkpoint(checkpoint::CheckpointError::ConfigMismatch(_))), "{err}");
}

#[test]
fn resume_with_other_options_is_refused() {
    let dir = tmp("cfg");
    run(&dir, 12, Some(5), false, 2).unwrap();
    // Another thread count, and fewer steps than the run was started with, are other runs.
    for (steps, threads, names) in [(12, 1, "train.threads: checkpoint 2, this run 1"), (11, 2, "train.steps")] {
        let err = run(&dir, steps, None, true, threads).unwrap_err();
        assert!(matches!(err, TrainError::Checkpoint(checkpoint::CheckpointError::ConfigMismatch(_))), "{err}");
        // The message names the option that changed, not two dumps of the whole config, and says it once.
        let msg = err.to_string();
        assert!(msg.contains(names) && msg.contains("same options"), "{msg}");
        assert!(msg.len() < 600 && msg.matches("config does not match").count() == 1, "{msg}");
    }
    let err = run(&tmp("nockpt"), 12, None, true, 2).unwrap_err();
    assert!(err.to_string().contains("does not exist"), "{err}");
}

#[test]
fn it_optimises() {
    let dir = tmp("opt");
    let mut p = Params::new();
    let m = toy(&mut p, 37, 16);
    let mut cfg = config(300);
    cfg.checkpoint_every = 0;
    cfg.val_every = 0;
    cfg.schedule = phasewise::optim::Schedule::Constant { lr: 3e-2 };
    cfg.optim = phasewise::optim::AdamConfig::adam();
    let out = train(&m, &mut p, &serde_json::json!({}), &cfg, &RunOptions::new(&dir), &mut |_| {}).unwrap();
    let first = out.log[0].loss;
    let val = out.final_val.unwrap();
    // The target is exactly linear; what remains is the dropout noise (10% of inputs zeroed in training,
    // none in validation), so the held-out loss falls far below the initial loss.
    assert!(val < first / 10.0, "initial {first}, final validation {val}");
}

/// Ranks as threads of one process, for testing the loop's collectives without MPI: every operation is a
/// deposit into a shared table, a barrier, a read of what the others deposited, and a barrier.
struct ThreadRanks {
    rank: usize,
    size: usize,
    table: std::sync::Arc<(std::sync::Barrier, std::sync::Mutex<Vec<Vec<u8>>>)>,
}

impl ThreadRanks {
    fn group(size: usize) -> Vec<ThreadRanks> {
        let table = std::sync::Arc::new((std::sync::Barrier::new(size), std::sync::Mutex::new(vec![Vec::new(); size])));
        (0..size).map(|rank| ThreadRanks { rank, size, table: table.clone() }).collect()
    }

    fn exchange(&self, bytes: Vec<u8>) -> Vec<Vec<u8>> {
        self.table.1.lock().unwrap()[self.rank] = bytes;
        self.table.0.wait();
        let all = self.table.1.lock().unwrap().clone();
        self.table.0.wait();
        all
    }
}

fn f32s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

fn bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

impl Comm for ThreadRanks {
    fn rank(&self) -> usize {
        self.rank
    }
    fn size(&self) -> usize {
        self.size
    }
    fn all_gather_bytes(&self, send: &[u8]) -> Vec<Vec<u8>> {
        self.exchange(send.to_vec())
    }
    fn all_to_all_f32(&self, send: &[f32], send_counts: &[usize], recv: &mut [f32], recv_counts: &[usize]) {
        // Each rank deposits its counts (one u64 per rank) and then its floats.
        let mut mine: Vec<u8> = send_counts.iter().flat_map(|&c| (c as u64).to_le_bytes()).collect();
        mine.extend(bytes(send));
        let all = self.exchange(mine);
        let mut at = 0;
        for (j, b) in all.iter().enumerate() {
            let (head, data) = b.split_at(8 * self.size);
            let counts: Vec<usize> =
                head.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap()) as usize).collect();
            assert_eq!(counts[self.rank], recv_counts[j], "rank {j} sends what rank {} expects", self.rank);
            let offset: usize = counts[..self.rank].iter().sum();
            let theirs = f32s(data);
            recv[at..at + recv_counts[j]].copy_from_slice(&theirs[offset..offset + recv_counts[j]]);
            at += recv_counts[j];
        }
    }
    fn all_gather_f32(&self, send: &[f32], recv: &mut [f32], counts: &[usize]) {
        let all = self.exchange(bytes(send));
        let mut at = 0;
        for (b, &c) in all.iter().zip(counts) {
            recv[at..at + c].copy_from_slice(&f32s(b));
            at += c;
        }
    }
    fn barrier(&self) {
        self.table.0.wait();
    }
}

/// `cfg.threads` shards trained on `ranks` thread-ranks (each rank running its share of the shards), in
/// `dir`: the weights and the loss log of rank 0, after checking that every rank ended with the same.
fn run_ranks(dir: &std::path::Path, steps: u64, shards: usize, ranks: usize) -> (Params, Vec<f64>) {
    let results: Vec<(Params, Vec<f64>)> = std::thread::scope(|s| {
        let handles: Vec<_> = ThreadRanks::group(ranks)
            .into_iter()
            .map(|comm| {
                s.spawn(move || {
                    let mut p = Params::new();
                    let m = toy(&mut p, 37, 16);
                    let mut cfg = config(steps);
                    cfg.threads = shards;
                    let opts = RunOptions::new(dir);
                    let out = train_with(&comm, &m, &mut p, &serde_json::json!({"toy": 1}), &cfg, &opts, &mut |_| {})
                        .unwrap();
                    (p, out.log.iter().map(|r| r.loss).collect())
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let bits = |p: &Params| p.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    for (r, (p, log)) in results.iter().enumerate() {
        assert_eq!(bits(p), bits(&results[0].0), "rank {r} ended with other weights than rank 0");
        assert_eq!(log, &results[0].1, "rank {r} logged other losses than rank 0");
    }
    results.into_iter().next().unwrap()
}

/// The shards, not the ranks, fix the result: 4 shards on 1, 2, 3 and 4 ranks (3 ranks get 2, 1 and 1
/// shards) give bit-identical weights, losses and `after_update` state, and rank 0's checkpoint; 2 shards
/// differ from 4 (another cut of the batch, other streams), so the equality is not vacuous.
#[test]
fn the_same_shards_on_any_number_of_ranks_give_the_same_weights() {
    let bits = |p: &Params| p.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let one = tmp("ranks-1");
    let (p1, log1) = run(&one, 11, None, false, 4).unwrap();
    for ranks in [1, 2, 3, 4] {
        let dir = tmp(&format!("ranks-{ranks}x"));
        let (p, log) = run_ranks(&dir, 11, 4, ranks);
        assert_eq!(bits(&p), bits(&p1), "4 shards on {ranks} ranks differ from 1 process of 4 threads");
        assert_eq!(log, log1, "4 shards on {ranks} ranks logged other losses");
        let a = std::fs::read(one.join(checkpoint::CHECKPOINT_FILE)).unwrap();
        let b = std::fs::read(dir.join(checkpoint::CHECKPOINT_FILE)).unwrap();
        assert!(a == b, "rank 0's checkpoint on {ranks} ranks is not byte for byte the one-process one");
        let _ = std::fs::remove_dir_all(&dir);
    }
    let seen = p1.value(p1.id("toy.seen").unwrap())[0];
    assert_eq!(seen, (11 * 8) as f32, "after_update saw every shard's batch");
    let (p2, _) = run(&tmp("ranks-2shards"), 11, None, false, 2).unwrap();
    assert_ne!(bits(&p2), bits(&p1), "2 and 4 shards should differ");
}
