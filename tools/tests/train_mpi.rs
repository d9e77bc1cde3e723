//! Training over MPI gives the weights of one process: every stage (phase, context-phase, moe, sampler) trained
//! a few steps on a tiny cache by 1 process of 2 threads and by `mpirun -np 2` of 1 thread each ends with the
//! same checkpoint, and a two-rank run resumes (after a stop, and after one rank was killed) to the weights of
//! an uninterrupted run.
//!
//! The bound is 0: `phasewise checkpoint diff --json --optim` must report `max_abs` 0 over every weight and
//! optimizer moment. Why exact, not "to float rounding": both runs cut each batch into the same 2 shards with
//! the same RNG streams (the shard count is threads x processes, and the streams are the shards'), a shard's
//! gradient is computed by the same code on the same inputs wherever it runs, and the gradients are added in
//! shard order by our own reduce-scatter with the same elementwise fused multiply-add (`vec::axpy`) as one
//! process uses, not by `MPI_Allreduce`, whose order the MPI library chooses. Any difference is therefore a
//! bug (a shard's stream, its items or the reduction order no longer the same), not rounding.
//!
//! The MPI binary is built by this test (`cargo build --release --features mpi -p phasewise-tools`) into its
//! own target folder, `target/mpi`: the feature changes the library's features, so building it into
//! `target/` would replace the binary the other tests run, and `cargo test` holds that folder's lock. The first
//! build takes about 5 minutes of CPU (its dependencies once); later ones only rebuild what changed.
//!
//! Without `mpirun`, or when the build fails (no MPI library or libclang), the test says why and passes
//! (skipped); with `CI` set it fails instead, since `.ci/run` installs Open MPI, so a failed install shows here.

#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("train-mpi-{tag}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Skip (print why, return None), or fail under CI.
fn unavailable(why: &str) -> Option<PathBuf> {
    if std::env::var_os("CI").is_some() {
        panic!("CI is set but {why}; .ci/run installs Open MPI (openmpi-bin libopenmpi-dev libclang-dev), so the install failed");
    }
    eprintln!("skipped: {why}; install Open MPI (Debian: openmpi-bin libopenmpi-dev libclang-dev) to run this test");
    None
}

/// The phasewise binary built with the `mpi` feature, or None (printed) when this machine cannot build or
/// run it.
fn mpi_binary() -> Option<PathBuf> {
    match Command::new("mpirun").arg("--version").output() {
        Ok(o) if o.status.success() => {}
        _ => return unavailable("`mpirun` is not on PATH"),
    }
    let target = Path::new(env!("CARGO_TARGET_TMPDIR")).parent().expect("target/tmp is inside target").join("mpi");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let t0 = Instant::now();
    let o = Command::new(cargo)
        .args(["build", "--release", "--locked", "--features", "mpi", "-p", "phasewise-tools"])
        .env("CARGO_TARGET_DIR", &target)
        .current_dir(repo())
        .output()
        .expect("cargo runs");
    if !o.status.success() {
        let err = String::from_utf8_lossy(&o.stderr);
        let tail: Vec<&str> = err.lines().rev().take(15).collect();
        let tail: Vec<&str> = tail.into_iter().rev().collect();
        return unavailable(&format!("the build with --features mpi failed:\n{}", tail.join("\n")));
    }
    eprintln!("built the MPI binary in {:.0} s", t0.elapsed().as_secs_f64());
    Some(target.join("release/phasewise"))
}

fn run(cmd: &mut Command) -> Output {
    let o = cmd.output().expect("the command starts");
    assert!(o.status.success(), "{cmd:?} failed: {}", String::from_utf8_lossy(&o.stderr));
    o
}

/// `mpirun -np 2` of the binary; root in containers and CI, and 2 ranks may exceed the slots Open MPI sees.
fn mpirun(bin: &Path) -> Command {
    let mut c = Command::new("mpirun");
    c.args(["--allow-run-as-root", "--oversubscribe", "-np", "2"]).arg(bin);
    c
}

/// The largest absolute difference over every slot and optimizer moment, from `checkpoint diff --json`.
fn max_abs(bin: &Path, a: &Path, b: &Path) -> f64 {
    let o = run(Command::new(bin).args(["checkpoint", "diff", "--json", "--optim"]).arg(a).arg(b));
    let text = String::from_utf8(o.stdout).unwrap();
    let last = text.lines().last().expect("diff prints a summary line");
    let v: serde_json::Value = serde_json::from_str(last).unwrap();
    assert!(v.get("slot").is_none(), "the last line is the summary over all slots: {last}");
    v["max_abs"].as_f64().expect("max_abs is a number")
}

/// Train `args` (a stage and its options, without --threads and -o) by 1 process of 2 threads and by 2
/// processes of 1 thread, and require the same checkpoint.
fn same_on_one_and_two(bin: &Path, root: &Path, stage: &str, args: &[&str]) -> PathBuf {
    let (one, two) = (root.join(format!("{stage}-1")), root.join(format!("{stage}-2")));
    run(Command::new(bin).arg("train").arg(stage).args(args).args(["--threads", "2", "-o"]).arg(&one));
    let o = run(mpirun(bin).arg("train").arg(stage).args(args).args(["--threads", "1", "-o"]).arg(&two));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("2 processes:"), "the two-rank run reports its communication: {err}");
    let d = max_abs(bin, &one.join("checkpoint.safetensors"), &two.join("checkpoint.safetensors"));
    assert_eq!(d, 0.0, "train {stage}: 1 x 2 threads and 2 x 1 thread differ by {d}");
    // And training moved the weights: equality is not of two untouched initialisations.
    let init = root.join(format!("{stage}-init"));
    let mut one_step: Vec<&str> = args.to_vec();
    let at = one_step.iter().position(|s| *s == "--steps").expect("the stage's args give --steps");
    one_step[at + 1] = "1";
    run(Command::new(bin).arg("train").arg(stage).args(&one_step).args(["--threads", "2", "-o"]).arg(&init));
    let moved = max_abs(bin, &one.join("model.safetensors"), &init.join("model.safetensors"));
    assert!(moved > 0.0, "train {stage}: the weights did not move");
    one
}

/// A dataset cache of the shipped clips in `root`, built by `bin`.
fn clips_cache(bin: &Path, root: &Path) -> PathBuf {
    let cache = root.join("clips.cache");
    run(Command::new(bin)
        .args(["data", "build", "--profile", "bandai"])
        .arg(repo().join("assets/clips"))
        .arg("-o")
        .arg(&cache));
    cache
}

#[test]
fn every_stage_trains_alike_on_one_and_two_ranks_and_resumes() {
    let Some(bin) = mpi_binary() else { return };
    let root = temp_dir("stages");
    let cache = clips_cache(&bin, &root);
    let c = cache.to_str().unwrap();

    let pae = same_on_one_and_two(
        &bin,
        &root,
        "phase",
        &["--parts", "2", "--data", c, "--steps", "8", "--batch", "8", "--seed", "5"],
    );
    run(Command::new(&bin).args(["train", "phase", "--label-only", "--data", c, "--model"]).arg(&pae));
    let p = pae.to_str().unwrap();
    same_on_one_and_two(
        &bin,
        &root,
        "context-phase",
        &["--data", c, "--pae", p, "--steps", "6", "--batch", "16", "--hidden", "32"],
    );
    let moe_args =
        ["--data", c, "--config", "tiny", "--steps", "12", "--batch", "4", "--seed", "7", "--val-every", "5"];
    let moe = same_on_one_and_two(&bin, &root, "moe", &moe_args);
    let m = moe.to_str().unwrap();
    same_on_one_and_two(
        &bin,
        &root,
        "sampler",
        &["--data", c, "--moe", m, "--steps", "3", "--chunk", "2", "--checkpoint-every", "2"],
    );

    // Stopped on 2 ranks at a checkpoint and resumed on 2 ranks: the weights of the straight run (moe-1).
    let stopped = root.join("moe-stopped");
    run(mpirun(&bin)
        .args(["train", "moe"])
        .args(moe_args)
        .args(["--threads", "1", "--stop-at", "8", "-o"])
        .arg(&stopped));
    run(mpirun(&bin).args(["train", "moe"]).args(moe_args).args(["--threads", "1", "--resume", "-o"]).arg(&stopped));
    assert_eq!(max_abs(&bin, &moe.join("checkpoint.safetensors"), &stopped.join("checkpoint.safetensors")), 0.0);
}

/// The pids of the processes whose parent is `parent` and whose environment names MPI rank `rank`.
fn rank_pid(parent: u32, rank: u32) -> Option<u32> {
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        // `pid (comm) state ppid ...`: the comm may hold spaces, so read after its closing parenthesis.
        let ppid = stat.rsplit_once(')').and_then(|(_, r)| r.split_whitespace().nth(1)?.parse::<u32>().ok());
        if ppid != Some(parent) {
            continue;
        }
        let env = std::fs::read(format!("/proc/{pid}/environ")).unwrap_or_default();
        let want = format!("OMPI_COMM_WORLD_RANK={rank}");
        if env.split(|&b| b == 0).any(|v| v == want.as_bytes()) {
            return Some(pid);
        }
    }
    None
}

#[test]
fn a_killed_rank_stops_the_job_and_a_resume_continues() {
    let Some(bin) = mpi_binary() else { return };
    let root = temp_dir("kill");
    let cache = clips_cache(&bin, &root);
    let c = cache.to_str().unwrap();
    let steps = "400";
    let args = [
        "--data",
        c,
        "--config",
        "tiny",
        "--allow-standin",
        "--steps",
        steps,
        "--batch",
        "4",
        "--seed",
        "9",
        "--checkpoint-every",
        "7",
        "--val-every",
        "50",
        "--val-items",
        "4",
    ];
    let straight = root.join("straight");
    run(Command::new(&bin).args(["train", "moe"]).args(args).args(["--threads", "2", "-o"]).arg(&straight));

    let killed = root.join("killed");
    let mut job = mpirun(&bin)
        .args(["train", "moe"])
        .args(args)
        .args(["--threads", "1", "-o"])
        .arg(&killed)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let log_rows =
        || std::fs::read_to_string(killed.join("loss.csv")).map_or(0, |s| s.lines().count().saturating_sub(1));
    while log_rows() < 20 {
        if let Some(status) = job.try_wait().unwrap() {
            panic!("the job ended ({status}) before the kill; raise the steps so the kill lands mid-way");
        }
        assert!(t0.elapsed() < Duration::from_secs(300), "the job logged no progress in 300 s");
        std::thread::sleep(Duration::from_millis(5));
    }
    let pid = rank_pid(job.id(), 1).expect("mpirun's child process of rank 1");
    // SIGKILL: the rank gets no chance to say anything; mpirun must notice and end the job.
    let _ = Command::new("kill").args(["-KILL", &pid.to_string()]).status();
    let t_kill = Instant::now();
    let out = job.wait_with_output().unwrap();
    assert!(t_kill.elapsed() < Duration::from_secs(60), "the job took {:?} to stop after the kill", t_kill.elapsed());
    assert!(!out.status.success(), "the job reported success after a rank was killed");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("signal 9") || err.contains("Killed"), "mpirun names the killed rank: {err}");
    assert!(!killed.join("model.safetensors").exists(), "the kill came after the run finished");

    run(mpirun(&bin).args(["train", "moe"]).args(args).args(["--threads", "1", "--resume", "-o"]).arg(&killed));
    assert_eq!(max_abs(&bin, &straight.join("checkpoint.safetensors"), &killed.join("checkpoint.safetensors")), 0.0);
}
