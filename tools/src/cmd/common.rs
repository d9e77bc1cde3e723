//! What the commands share: where the shipped assets are, the checks and the all-or-nothing writes of their
//! outputs, `FILE:FRAME` arguments, and the training commands' progress bar and last line. Every command
//! module may use this one; this one uses none of them, so the commands form no cycle.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use indicatif::{ProgressBar, ProgressStyle};
use phasewise::train::comm::{self, Comm, SingleProcess};
use phasewise::train::common;

/// The repository's `assets/` folder: beside this source tree when it is there (a build from a clone), else
/// the first `assets/` above the running binary (a copied `target/release` tree).
pub fn assets() -> PathBuf {
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("assets");
    if built.is_dir() {
        return built;
    }
    let exe = std::env::current_exe().ok();
    exe.as_deref()
        .and_then(|e| e.ancestors().skip(1).map(|d| d.join("assets")).find(|d| d.join("clips").is_dir()))
        .unwrap_or(built)
}

/// The shipped bundle, found as the demo finds the shipped clips.
pub const DEFAULT_BUNDLE: &str = "phasewise-2part";

/// A clip and a frame of it, from `FILE:FRAME`.
#[derive(Clone, Debug, PartialEq)]
pub struct ClipFrame {
    pub path: PathBuf,
    pub frame: usize,
}

/// Parses `FILE.bvh:FRAME` (the last `:` splits, so paths may hold colons).
pub fn parse_clip_frame(flag: &str, s: &str) -> anyhow::Result<ClipFrame> {
    let example = if flag == "--from" { "walk.bvh:100" } else { "run.bvh:40" };
    let Some((file, frame)) = s.rsplit_once(':') else {
        bail!("{flag} {s}: expected FILE.bvh:FRAME with a frame number, e.g. {flag} {example}");
    };
    if file.is_empty() {
        bail!("{flag} {s}: the file name before `:` is missing; expected FILE.bvh:FRAME, e.g. {flag} {example}");
    }
    let frame = frame.trim();
    let Ok(n) = frame.parse::<usize>() else {
        bail!("{flag} {s}: `{frame}` is not a frame number (0, 1, 2, ... counted from the first frame); e.g. {flag} {example}");
    };
    Ok(ClipFrame { path: PathBuf::from(file), frame: n })
}

/// The path as the file system resolves it; for a file that does not exist yet, its folder resolved plus its name.
fn resolved(p: &Path) -> Option<PathBuf> {
    if let Ok(c) = p.canonicalize() {
        return Some(c);
    }
    let parent = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    Some(parent.canonicalize().ok()?.join(p.file_name()?))
}

/// Refuses an output path that cannot be written before any work is done: a folder, a path whose folder is
/// missing or is a file, an input file, or the other output.
pub fn check_output(flag: &str, out: &Path, inputs: &[&Path]) -> anyhow::Result<()> {
    if out.file_name().is_none() || out.as_os_str().is_empty() {
        bail!("{flag} {}: not a file path; pass one such as out.bvh", out.display());
    }
    if out.is_dir() {
        bail!(
            "{flag} {}: this is a folder; pass a file path inside it such as {}",
            out.display(),
            out.join("out.bvh").display()
        );
    }
    let dir = out.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !dir.is_dir() {
        bail!("{flag} {}: the folder {} does not exist (or is a file); create it first", out.display(), dir.display());
    }
    let me = resolved(out);
    for i in inputs {
        if me.is_some() && resolved(i) == me {
            bail!(
                "{flag} {}: this path is already used (an input file or the other output); pass a different path so nothing is overwritten",
                out.display()
            );
        }
    }
    Ok(())
}

/// Writes every `(path, bytes)` atomically, or none: if a later write fails, the earlier files are put back as
/// they were (restored, or removed when they did not exist).
pub fn write_all_or_nothing(files: &[(&Path, &[u8])]) -> anyhow::Result<()> {
    let mut done: Vec<(&Path, Option<Vec<u8>>)> = Vec::new();
    for (path, bytes) in files {
        let before = std::fs::read(path).ok();
        if let Err(e) = phasewise::io::atomic::write(path, bytes) {
            for (p, old) in done.iter().rev() {
                match old {
                    Some(b) => {
                        let _ = phasewise::io::atomic::write(p, b);
                    }
                    None => {
                        let _ = std::fs::remove_file(p);
                    }
                }
            }
            return Err(e).with_context(|| {
                format!(
                    "cannot write {}; check that the folder exists and is writable (nothing was written)",
                    path.display()
                )
            });
        }
        done.push((path, before));
    }
    Ok(())
}

/// `--parts`: a body-part scheme, 1 (whole body), 2 or 5 parts (train phase, train moe).
pub fn parse_parts(s: &str) -> Result<usize, String> {
    match s {
        "1" | "2" | "5" => Ok(s.parse().expect("digit")),
        _ => Err(format!("`{s}` is not a part scheme; use 1, 2 or 5")),
    }
}

/// The progress bar of a training run of `steps` steps (train phase, train sampler); hidden on every
/// rank but 0 of a run over MPI.
pub fn progress_bar(steps: u64, world: &World) -> ProgressBar {
    if !world.is_root() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(steps);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {msg}  [{elapsed_precise}, ETA {eta_precise}]")
            .expect("static template"),
    );
    bar
}

/// The last line of a finished run: steps done, final train and validation losses, where it wrote (rank 0
/// only); over MPI also the time per step and how much of it the collective operations took.
pub fn print_outcome(outcome: &common::Outcome, out: &Path, world: &World) {
    if !world.is_root() {
        return;
    }
    let steps = outcome.steps_run.max(1) as f64;
    let per_step = outcome.step_seconds / steps;
    // A resumed run that had already finished timed no step: it prints only the outcome.
    if outcome.steps_run > 0 && world.comm().size() > 1 {
        eprintln!(
            "{} processes: {per_step:.4} s per step ({:.2} steps/s), of which {:.1} ms waiting for the slowest \
             rank and {:.1} ms moving and adding gradients and losses (rank 0)",
            world.comm().size(),
            1.0 / per_step,
            1e3 * outcome.comm_wait_seconds / steps,
            1e3 * outcome.comm_seconds / steps
        );
    } else if outcome.steps_run > 0 {
        eprintln!("{per_step:.4} s per step ({:.2} steps/s)", 1.0 / per_step);
    }
    eprintln!(
        "trained {} steps; final train loss {:.5}, validation loss {}; wrote {}",
        outcome.steps_done,
        outcome.log.last().map_or(f64::NAN, |r| r.loss),
        outcome.final_val.map_or("-".into(), |v| format!("{v:.5}")),
        out.display()
    );
}

/// The processes of a `phasewise train` run: this one alone, or the ranks of an MPI job (`mpirun`, `srun`)
/// when this build has the `mpi` feature and a launcher started it.
pub enum World {
    One(SingleProcess),
    #[cfg(feature = "mpi")]
    Mpi(comm::Mpi),
}

impl World {
    /// MPI when a launcher started this process and the build can speak it; one process otherwise. A build
    /// without MPI started as one of several ranks refuses: each rank would train alone and all would write
    /// the same files.
    pub fn start() -> anyhow::Result<World> {
        let launched = comm::launched_ranks();
        #[cfg(feature = "mpi")]
        if launched.is_some() {
            return Ok(World::Mpi(comm::Mpi::init().map_err(anyhow::Error::msg)?));
        }
        if let Some(n) = launched.filter(|&n| n > 1) {
            bail!(
                "this process is one of {n} that mpirun or srun started, but this phasewise was built without MPI; \
                 build it with `cargo build --release --features mpi -p phasewise-tools` (needs an MPI library and \
                 libclang, docs/TRAINING.md), or start one process without mpirun"
            );
        }
        Ok(World::One(SingleProcess))
    }

    pub fn comm(&self) -> &dyn Comm {
        match self {
            World::One(c) => c,
            #[cfg(feature = "mpi")]
            World::Mpi(c) => c,
        }
    }

    /// Rank 0: the one that prints and writes.
    pub fn is_root(&self) -> bool {
        self.comm().rank() == 0
    }

    /// A run that failed on this rank: with other ranks, print the error naming this rank and end the whole
    /// job (`MPI_Abort`), since the others would wait for this one in their next step for ever; alone, hand
    /// the error back to be printed as any other.
    pub fn fail(&self, e: anyhow::Error) -> anyhow::Error {
        #[cfg(feature = "mpi")]
        if let World::Mpi(m) = self {
            if m.size() > 1 {
                let text = format!("{e:#}");
                let line: Vec<&str> = text.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
                // One write per line: several ranks failing at once (a missing cache) would otherwise
                // interleave their messages mid-line in mpirun's output.
                let msg = format!(
                    "error: rank {} of {} (on {}): {}; stopping every rank of the job\n",
                    m.rank(),
                    m.size(),
                    m.host(),
                    line.join("; ")
                );
                use std::io::Write as _;
                let _ = std::io::stderr().write_all(msg.as_bytes());
                m.abort(1);
            }
        }
        e
    }
}

/// `eprintln!` on rank 0 only: every rank runs the same command, and one copy of each line is enough.
macro_rules! note {
    ($world:expr, $($arg:tt)*) => {
        if $world.is_root() {
            eprintln!($($arg)*);
        }
    };
}
pub(crate) use note;
