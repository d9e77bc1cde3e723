//! `phasewise train phase`: train the body-part phase autoencoder on a dataset cache and (with `--label`)
//! store per-frame phase labels in that cache; `--label-only --model DIR` labels with an existing model.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{bail, Context};
use phasewise::data::Dataset;
use phasewise::models::pae::{self, default_channels};
use phasewise::train::common::{self, RunOptions};
use phasewise::train::pae::{build_model, config_for, dataset_inputs, default_train_config, label_dataset, PaeWorker};

use super::common::{note, parse_parts, print_outcome, progress_bar, World};

#[derive(clap::Args)]
pub struct Args {
    /// Body-part scheme: 1 (whole body), 2 or 5 parts.
    #[arg(long, default_value_t = 2, value_parser = parse_parts)]
    parts: usize,
    /// The dataset cache (`phasewise data build ... -o <cache>`).
    #[arg(long)]
    data: PathBuf,
    /// Output directory: checkpoint.safetensors, model.safetensors, loss.csv.
    #[arg(short, long, required_unless_present = "label_only")]
    output: Option<PathBuf>,
    /// Training steps (batches). Default 3000.
    #[arg(long, conflicts_with = "epochs")]
    steps: Option<u64>,
    /// Training length in epochs over the train windows (instead of --steps).
    #[arg(long)]
    epochs: Option<u64>,
    /// Phase channels per part (default max(2, 10 / parts): about 10 channels in total).
    #[arg(long)]
    channels: Option<usize>,
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Data-parallel threads of this process. Each batch is cut into threads x processes shards (processes: the
    /// ranks of `mpirun -np N` or `srun`, else 1), and the weights depend only on that product and the seed.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    #[arg(long, default_value_t = 3407)]
    seed: u64,
    /// Checkpoint every this many steps.
    #[arg(long, default_value_t = 200)]
    checkpoint_every: u64,
    /// Continue from <output>/checkpoint.safetensors with the same options (the cosine restarts are laid out
    /// over --steps, so a finished run cannot be lengthened: train a new one).
    #[arg(long)]
    resume: bool,
    /// After training, label every frame of the cache with the model and save the labels into it.
    #[arg(long)]
    label: bool,
    /// Only label the cache with the model in --model (no training).
    #[arg(long, requires = "model")]
    label_only: bool,
    /// The model directory (or .safetensors file) for --label-only.
    #[arg(long)]
    model: Option<PathBuf>,
}

pub fn run(args: Args, world: &World) -> anyhow::Result<()> {
    let mut ds =
        Dataset::load(&args.data).with_context(|| format!("cannot load the dataset cache {}", args.data.display()))?;
    if args.label_only {
        let model = args.model.clone().expect("clap requires --model");
        let file = if model.is_dir() { model.join(common::MODEL_FILE) } else { model.clone() };
        let (pae, p) = pae::load(&file).map_err(anyhow::Error::msg)?;
        if !world.is_root() {
            return Ok(());
        }
        return label(&mut ds, &args.data, &pae, &p, &file.display().to_string());
    }
    let out = args.output.clone().expect("clap requires --output");
    if args.batch == 0 || args.threads == 0 {
        bail!("--batch and --threads must be at least 1");
    }
    let channels = args.channels.unwrap_or_else(|| default_channels(args.parts));
    if channels == 0 {
        bail!("--channels must be at least 1");
    }
    let config = config_for(&ds, args.parts, channels).map_err(anyhow::Error::msg)?;
    note!(world, "computing the phase-autoencoder inputs of {} ...", args.data.display());
    let (train, val) = dataset_inputs(&ds, &config);
    if train.windows < args.batch {
        bail!(
            "the cache has {} training windows, fewer than one batch of {}; lower --batch or add data",
            train.windows,
            args.batch
        );
    }
    let steps = match (args.steps, args.epochs) {
        (Some(s), _) => s,
        (None, Some(e)) => e * (train.windows / args.batch) as u64,
        (None, None) => 3000,
    };
    if steps == 0 {
        bail!("--steps (or --epochs) must be at least 1");
    }
    let mut cfg = default_train_config(steps, args.seed);
    cfg.batch_size = args.batch;
    cfg.threads = args.threads * world.comm().size();
    cfg.checkpoint_every = args.checkpoint_every;
    let (pae, mut params) = build_model(config.clone(), args.seed);
    note!(
        world,
        "{} parts x {} channels, {} parameters; {} train / {} validation windows; {steps} steps of {} in {} shards",
        config.parts,
        channels,
        params.len(),
        train.windows,
        val.windows,
        args.batch,
        cfg.threads
    );
    let pae = Arc::new(pae);
    let worker = PaeWorker::new(Arc::clone(&pae), Arc::new(train), Arc::new(val));
    let bar = progress_bar(steps, world);
    let opts = RunOptions { out_dir: out.clone(), resume: args.resume, stop_at: None };
    let model_json = serde_json::to_value(&config).expect("config serialises");
    let outcome = common::train_with(world.comm(), &worker, &mut params, &model_json, &cfg, &opts, &mut |pr| {
        bar.set_position(pr.step);
        let val = pr.last_val.map(|v| format!(" val {v:.4}")).unwrap_or_default();
        bar.set_message(format!("loss {:.4}{val} lr {:.1e}", pr.row.loss, pr.row.lr));
    });
    bar.finish_and_clear();
    let outcome = outcome?;
    print_outcome(&outcome, &out, world);
    // Rank 0 alone writes the labels into the cache; the others are done.
    if args.label && world.is_root() {
        label(&mut ds, &args.data, &pae, &params, &opts.model_path().display().to_string())?;
    }
    Ok(())
}

fn label(
    ds: &mut Dataset, path: &std::path::Path, pae: &pae::Pae, p: &phasewise::params::Params, desc: &str,
) -> anyhow::Result<()> {
    if pae.config.profile != ds.profile {
        bail!(
            "the model is for profile {} but the cache is {}; label a cache of the model's profile",
            pae.config.profile,
            ds.profile
        );
    }
    if pae.config.input != ds.settings.pae_input {
        bail!(
            "the model reads {:?} but the cache was built with {:?}; rebuild the cache with the model's --pae-input",
            pae.config.input,
            ds.settings.pae_input
        );
    }
    let (labels, short) = label_dataset(pae, p, ds, desc);
    for s in &short {
        let seq = &ds.sequences[*s];
        eprintln!(
            "note: sequence {s} ({} frames, clip {}) is shorter than a {}-frame window; its labels come from reflected windows",
            seq.frames, ds.clips[seq.clip].name, pae.config.window
        );
    }
    labels.store(ds);
    ds.save(path).with_context(|| format!("cannot write the labels into {}", path.display()))?;
    eprintln!(
        "labelled {} frames ({} parts x {} channels) into {}",
        labels.meta.frames,
        labels.meta.parts,
        labels.meta.channels,
        path.display()
    );
    Ok(())
}
