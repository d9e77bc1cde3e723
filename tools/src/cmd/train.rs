//! `phasewise train {phase,moe,sampler}`: one subcommand per training stage, each in its own file; `train plot`
//! redraws a run's loss PNG from its loss.csv.

use std::path::{Path, PathBuf};

use indicatif::{ProgressBar, ProgressStyle};
use phasewise::train::common;

use super::{train_context_phase, train_moe, train_phase, train_sampler};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    stage: Stage,
}

#[derive(clap::Subcommand)]
enum Stage {
    /// Stage 0: the body-part phase autoencoder.
    Phase(train_phase::Args),
    /// Stage 1: the BPMoE next-pose model.
    Moe(train_moe::Args),
    /// Stage 2: the motion sampler (BPMoE frozen).
    Sampler(train_sampler::Args),
    /// The context phase estimator: the context frames' phases from those frames alone (what inference and
    /// the sampler's training read instead of the autoencoder's centred windows).
    ContextPhase(train_context_phase::Args),
    /// Redraw a run's loss plot (train and validation loss per step) from its loss.csv.
    Plot(PlotArgs),
}

#[derive(clap::Args)]
pub struct PlotArgs {
    /// A run's loss.csv (or the run directory holding it).
    log: PathBuf,
    /// Output PNG (default: loss.png next to the CSV).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Chart title.
    #[arg(long, default_value = "training loss")]
    title: String,
}

fn plot(a: PlotArgs) -> anyhow::Result<()> {
    let csv = if a.log.is_dir() { a.log.join("loss.csv") } else { a.log.clone() };
    let rows = common::read_loss_csv(&csv)?;
    if rows.is_empty() {
        anyhow::bail!("{} has no loss rows; give the loss.csv a training run wrote", csv.display());
    }
    let out = a.output.unwrap_or_else(|| csv.with_extension("png"));
    common::write_loss_png(&out, &a.title, &rows)?;
    println!("wrote {} ({} steps)", out.display(), rows.len());
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.stage {
        Stage::Phase(a) => train_phase::run(a),
        Stage::Moe(a) => train_moe::run(a),
        Stage::Sampler(a) => train_sampler::run(a),
        Stage::ContextPhase(a) => train_context_phase::run(a),
        Stage::Plot(a) => plot(a),
    }
}

/// `--parts`: a body-part scheme, 1 (whole body), 2 or 5 parts (train phase, train moe).
pub(super) fn parse_parts(s: &str) -> Result<usize, String> {
    match s {
        "1" | "2" | "5" => Ok(s.parse().expect("digit")),
        _ => Err(format!("`{s}` is not a part scheme; use 1, 2 or 5")),
    }
}

/// The progress bar of a training run of `steps` steps (train phase, train sampler).
pub(super) fn progress_bar(steps: u64) -> ProgressBar {
    let bar = ProgressBar::new(steps);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {msg}  [{elapsed_precise}, ETA {eta_precise}]")
            .expect("static template"),
    );
    bar
}

/// The last line of a finished run: steps done, final train and validation losses, where it wrote.
pub(super) fn print_outcome(outcome: &common::Outcome, out: &Path) {
    eprintln!(
        "trained {} steps; final train loss {:.5}, validation loss {}; wrote {}",
        outcome.steps_done,
        outcome.log.last().map_or(f64::NAN, |r| r.loss),
        outcome.final_val.map_or("-".into(), |v| format!("{v:.5}")),
        out.display()
    );
}
