//! `phasewise train context-phase`: the context phase estimator (the body-part phases of the context frames
//! from the context frames alone), trained on a cache labelled by the phase autoencoder it stands in for.
//! After training it prints the phase error on the test split, beside the autoencoder's own phases from the
//! same frames (its windows reflected at the last context frame).

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{bail, Context};
use phasewise::data::phase_labels::PhaseLabels;
use phasewise::data::{Dataset, Split};
use phasewise::models::pae;
use phasewise::train::common::{self, RunOptions};
use phasewise::train::context_phase::{
    build_model, default_train_config, pae_online_estimate, phase_error, stretches, ContextPhaseWorker,
};

use super::common::{note, print_outcome, progress_bar, World};

/// Context frames (the sampler's).
const CONTEXT: usize = 10;

#[derive(clap::Args)]
pub struct Args {
    /// The dataset cache, labelled by --pae (`phasewise train phase --label`, or `--label-only --model`).
    #[arg(long)]
    data: PathBuf,
    /// The phase autoencoder whose labels the estimator learns (its directory or model file).
    #[arg(long)]
    pae: PathBuf,
    /// Output directory: checkpoint.safetensors, model.safetensors, loss.csv.
    #[arg(short, long)]
    output: PathBuf,
    /// Training steps (batches of --batch stretches).
    #[arg(long, default_value_t = 6000)]
    steps: u64,
    #[arg(long, default_value_t = 256)]
    batch: usize,
    /// Width of the two hidden layers.
    #[arg(long, default_value_t = 256)]
    hidden: usize,
    /// Data-parallel threads of this process. Each batch is cut into threads x processes shards (processes: the
    /// ranks of `mpirun -np N` or `srun`, else 1), and the weights depend only on that product and the seed.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    #[arg(long, default_value_t = 3407)]
    seed: u64,
    /// Continue from <output>/checkpoint.safetensors with the same options.
    #[arg(long)]
    resume: bool,
}

pub fn run(args: Args, world: &World) -> anyhow::Result<()> {
    if args.batch == 0 || args.threads == 0 || args.steps == 0 || args.hidden == 0 {
        bail!("--batch, --threads, --steps and --hidden must be at least 1");
    }
    let ds = Arc::new(
        Dataset::load(&args.data).with_context(|| format!("cannot load the dataset cache {}", args.data.display()))?,
    );
    let pae_file = if args.pae.is_dir() { args.pae.join(common::MODEL_FILE) } else { args.pae.clone() };
    let (pae_model, pae_params) = pae::load(&pae_file).map_err(anyhow::Error::msg)?;
    let cfg = &pae_model.config;
    if cfg.profile != ds.profile {
        bail!(
            "the phase autoencoder is for profile {} but the cache is {}; use a cache of its profile",
            cfg.profile,
            ds.profile
        );
    }
    let labels = PhaseLabels::load(&ds, cfg.parts).map_err(anyhow::Error::msg)?.with_context(|| {
        format!(
            "{} has no {}-part phase labels; run `phasewise train phase --label-only --model {} --data {}` first",
            args.data.display(),
            cfg.parts,
            args.pae.display(),
            args.data.display()
        )
    })?;
    if labels.meta.channels != cfg.channels {
        bail!(
            "the cache's {}-part labels have {} channels per part, the autoencoder {}; relabel the cache with it",
            cfg.parts,
            labels.meta.channels,
            cfg.channels
        );
    }
    let (est, mut params) =
        build_model(&ds, &cfg.profile, cfg.parts, cfg.channels, &cfg.part_joints, CONTEXT, args.hidden, args.seed);
    let worker = ContextPhaseWorker::new(est.clone(), Arc::clone(&ds), Arc::new(labels.clone()));
    if worker.train.len() < args.batch {
        bail!(
            "the cache has {} training stretches, fewer than one batch of {}; lower --batch",
            worker.train.len(),
            args.batch
        );
    }
    note!(
        world,
        "context phase estimator: {} inputs, {} hidden, {} outputs, {} parameters; {} train / {} validation stretches; {} steps of {}",
        est.config.input_dim(),
        args.hidden,
        est.config.output_dim(),
        params.len(),
        worker.train.len(),
        worker.val.len(),
        args.steps,
        args.batch
    );
    let mut tc = default_train_config(args.steps, args.seed);
    tc.batch_size = args.batch;
    tc.threads = args.threads * world.comm().size();
    let bar = progress_bar(args.steps, world);
    let opts = RunOptions { out_dir: args.output.clone(), resume: args.resume, stop_at: None };
    let model_json =
        serde_json::json!({ "kind": "context_phase", "model": est.config, "pae": pae_file.display().to_string() });
    let outcome = common::train_with(world.comm(), &worker, &mut params, &model_json, &tc, &opts, &mut |pr| {
        bar.set_position(pr.step);
        let val = pr.last_val.map(|v| format!(" val {v:.4}")).unwrap_or_default();
        bar.set_message(format!("loss {:.4}{val} lr {:.1e}", pr.row.loss, pr.row.lr));
    });
    bar.finish_and_clear();
    let outcome = outcome?;
    print_outcome(&outcome, &args.output, world);
    if !world.is_root() {
        return Ok(());
    }
    // The figure that matters: the phase error of the context frames on the test split.
    let items: Vec<_> = stretches(&ds, Split::Test, CONTEXT, 7);
    let ours =
        phase_error(&ds, &labels, CONTEXT, &items, |st| est.estimate(&params, &ds.frames(st.seq), &ds.rig, st.start));
    let reflected =
        phase_error(&ds, &labels, CONTEXT, &items, |st| pae_online_estimate(&pae_model, &pae_params, &ds, CONTEXT, st));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    println!(
        "phase error on the test split ({} stretches; |estimate - label| / |label|): estimator {:.3} at the last context frame, {:.3} over the context; the autoencoder on the frames up to the last (reflected windows) {:.3} and {:.3}",
        items.len(),
        ours[CONTEXT - 1],
        mean(&ours),
        reflected[CONTEXT - 1],
        mean(&reflected)
    );
    Ok(())
}
