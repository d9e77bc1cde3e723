//! A real training run killed with SIGKILL and restarted with `--resume` ends with exactly the weights of an
//! uninterrupted run (same seed, same thread count), and the checkpoint it left behind is always a readable,
//! whole checkpoint (the atomic save), wherever the kill landed.
//!
//! The run is the `phasewise train moe` binary on a dataset built by `phasewise data build` from the shipped
//! Bandai clips (`assets/clips`), with the BPMoE's `tiny` config (so the whole test takes seconds) and the
//! zero phase stand-in (the cache is not labelled). The kill is placed by watching the run's own loss log: it
//! lands after the run has written several checkpoints and before it finishes, at a moment that depends on
//! scheduling, so over many CI runs it lands inside a step, between steps and inside a checkpoint save. The test
//! fails if the kill came too late (the run had already finished) rather than silently passing.

#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use phasewise::io::checkpoint::Checkpoint;
use phasewise::models::moe::load_moe;

const BIN: &str = env!("CARGO_BIN_EXE_phasewise");
const STEPS: u64 = 600;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("train-sigkill-{tag}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn train_args(cache: &Path, out: &Path) -> Vec<String> {
    [
        "train",
        "moe",
        "--data",
        cache.to_str().unwrap(),
        "--config",
        "tiny",
        "--allow-standin",
        "-o",
        out.to_str().unwrap(),
        "--steps",
        &STEPS.to_string(),
        "--batch",
        "4",
        "--threads",
        "2",
        "--seed",
        "77",
        "--checkpoint-every",
        "7",
        "--val-every",
        "50",
        "--val-items",
        "4",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn run_to_end(args: &[String]) {
    let o = Command::new(BIN).args(args).output().expect("the phasewise binary runs");
    assert!(o.status.success(), "`phasewise {}` failed: {}", args.join(" "), String::from_utf8_lossy(&o.stderr));
}

/// Rows of the loss log written so far (the header excluded).
fn logged_steps(out: &Path) -> usize {
    std::fs::read_to_string(out.join("loss.csv")).map_or(0, |s| s.lines().count().saturating_sub(1))
}

fn weights(dir: &Path) -> Vec<f32> {
    let (_, params, _, _) = load_moe(dir).unwrap_or_else(|e| panic!("loading {}: {e}", dir.display()));
    params.as_slice().to_vec()
}

#[test]
fn sigkill_then_resume_gives_the_uninterrupted_weights() {
    let root = temp_dir("run");
    let cache = root.join("clips.cache");
    let o = Command::new(BIN)
        .args(["data", "build", "--profile", "bandai"])
        .arg(repo().join("assets/clips"))
        .arg("-o")
        .arg(&cache)
        .output()
        .unwrap();
    assert!(o.status.success(), "data build: {}", String::from_utf8_lossy(&o.stderr));

    let straight = root.join("straight");
    run_to_end(&train_args(&cache, &straight));

    // The interrupted run: killed once at least three checkpoints exist, long before the end.
    let killed = root.join("killed");
    let args = train_args(&cache, &killed);
    let mut child = Command::new(BIN).args(&args).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let t0 = Instant::now();
    loop {
        if logged_steps(&killed) >= 25 {
            break;
        }
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before the kill; raise STEPS so the kill lands mid-way");
        }
        assert!(t0.elapsed() < Duration::from_secs(300), "the run logged no progress in 300 s");
        std::thread::sleep(Duration::from_millis(5));
    }
    // SIGKILL: no handler, no flush, no cleanup.
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!killed.join("model.safetensors").exists(), "the kill came after the run finished");

    // What the kill left is a whole checkpoint of some step before the end.
    let ck = Checkpoint::open(&killed.join("checkpoint.safetensors")).expect("the checkpoint left by the kill opens");
    let at = ck.step().expect("a training checkpoint records its step");
    assert!(at > 0 && at < STEPS, "checkpoint at step {at} of {STEPS}");
    eprintln!("killed after checkpoint step {at} (log had {} rows)", logged_steps(&killed));

    let mut resume = args.clone();
    resume.push("--resume".into());
    run_to_end(&resume);

    let (a, b) = (weights(&straight), weights(&killed));
    assert_eq!(a.len(), b.len());
    let differ = a.iter().zip(&b).filter(|(x, y)| x.to_bits() != y.to_bits()).count();
    assert_eq!(differ, 0, "{differ} of {} weights differ after kill + resume", a.len());
    // And the weights did move from the initialisation, so equality is not two untouched arenas.
    let init = {
        let fresh = root.join("fresh");
        let mut one = train_args(&cache, &fresh);
        let at = one.iter().position(|s| s == "--steps").unwrap();
        one[at + 1] = "1".into();
        run_to_end(&one);
        weights(&fresh)
    };
    let moved = a.iter().zip(&init).filter(|(x, y)| x != y).count();
    assert!(moved > a.len() / 2, "training changed only {moved} of {} weights", a.len());
}
