//! `phasewise train {phase,moe,sampler}`: one subcommand per training stage, each in its own file; `train plot`
//! redraws a run's loss PNG from its loss.csv.

use std::path::PathBuf;

use phasewise::train::common;

use super::common::World;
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

/// Every stage runs alone or as one rank of an MPI job ([`World`]); a rank's error ends the whole job.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Stage::Plot(a) = args.stage {
        return plot(a);
    }
    let world = World::start()?;
    let result = match args.stage {
        Stage::Phase(a) => train_phase::run(a, &world),
        Stage::Moe(a) => train_moe::run(a, &world),
        Stage::Sampler(a) => train_sampler::run(a, &world),
        Stage::ContextPhase(a) => train_context_phase::run(a, &world),
        Stage::Plot(_) => unreachable!("handled above"),
    };
    result.map_err(|e| world.fail(e))
}
