//! `phasewise train moe`: stage 1, the BPMoE next-pose model (recipe in `phasewise::train::moe`).
//!
//! Writes to `-o DIR`: `checkpoint.safetensors` (resumable), `model.safetensors` (final), `loss.csv`
//! (train and held-out validation losses with their terms).

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{bail, Context};
use phasewise::data::Dataset;
use phasewise::models::moe::{Moe, MoeConfig, PoseLayout};
use phasewise::optim::{AdamConfig, Schedule};
use phasewise::params::Params;
use phasewise::rng::Rng;
use phasewise::train::common::{self, RunOptions, TrainConfig};
use phasewise::train::moe::{MoeData, MoeTrainer, PhaseSource, ROLLOUT_FRAMES};

use super::common::{note, parse_parts, print_outcome, World};

#[derive(clap::Args)]
pub struct Args {
    /// Dataset cache (`phasewise data build`), with phase labels (`phasewise train phase --label`).
    #[arg(long)]
    data: PathBuf,
    /// Body-part scheme whose phase labels feed the gate.
    #[arg(long, default_value_t = 2, value_parser = parse_parts)]
    parts: usize,
    /// Model size: `small` (experts 256 wide) or `paper` (512).
    #[arg(long, default_value = "small", value_parser = ["small", "paper", "tiny"])]
    config: String,
    /// Output directory.
    #[arg(short = 'o', long)]
    out: PathBuf,
    /// Continue from DIR/checkpoint.safetensors with the same options (the learning-rate decay is laid out over
    /// --steps, so a finished run cannot be lengthened: train a new one).
    #[arg(long)]
    resume: bool,
    /// Training length in epochs (one epoch = train windows / batch steps).
    #[arg(long, default_value_t = 30)]
    epochs: u64,
    /// Training length in steps (overrides --epochs).
    #[arg(long)]
    steps: Option<u64>,
    /// Stop after this many steps with a checkpoint, resumable to the end.
    #[arg(long)]
    stop_at: Option<u64>,
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Data-parallel threads of this process. Each batch is cut into threads x processes shards (processes: the
    /// ranks of `mpirun -np N` or `srun`, else 1), and the weights depend only on that product and the seed.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    #[arg(long, default_value_t = 3407)]
    seed: u64,
    #[arg(long, default_value_t = 1e-3)]
    lr: f32,
    /// Weight of the latent's KL term (the paper's 0.001). Larger squeezes the two-frame encoder's z, so the
    /// gate's phase has to carry more of the motion (what phase edits act through).
    #[arg(long, default_value_t = 1e-3, value_parser = parse_beta)]
    beta_kl: f32,
    #[arg(long, default_value_t = 200)]
    checkpoint_every: u64,
    #[arg(long, default_value_t = 50)]
    val_every: u64,
    /// Held-out windows per validation pass.
    #[arg(long, default_value_t = 64)]
    val_items: usize,
    /// Phase channels per part of the zero stand-in used when the cache has no labels for --parts.
    #[arg(long, default_value_t = 5)]
    standin_channels: usize,
    /// Allow training with the zero phase stand-in when the cache has no labels.
    #[arg(long)]
    allow_standin: bool,
}

pub fn run(a: Args, world: &World) -> anyhow::Result<()> {
    if a.batch == 0 || a.threads == 0 {
        bail!("--batch and --threads must be at least 1");
    }
    let ds = Dataset::load(&a.data).with_context(|| format!("cannot load the dataset cache {}", a.data.display()))?;
    let layout = PoseLayout::from_dataset(&ds).context("the dataset's skeleton does not fit the BPMoE")?;
    let phases = PhaseSource::from_dataset(&ds, a.parts, a.standin_channels).map_err(anyhow::Error::msg)?;
    if phases.is_standin() {
        if !a.allow_standin {
            bail!(
                "{} has no phase labels for --parts {}; label it with `phasewise train phase ... --label`, or pass --allow-standin to train with zero phases",
                a.data.display(),
                a.parts
            );
        }
        note!(world, "warning: no phase labels for --parts {} in the cache: the gate gets zeros (stand-in)", a.parts);
    }
    let cfg =
        MoeConfig { beta_kl: a.beta_kl, ..MoeConfig::by_name(&a.config, phases.dim()).expect("clap checked the name") };
    let data = Arc::new(MoeData::new(ds, layout, phases));
    if data.train.len() < a.batch {
        bail!(
            "{} train windows, fewer than one batch of {}; lower --batch or build a larger dataset",
            data.train.len(),
            a.batch
        );
    }
    let mut p = Params::new();
    let moe = Moe::new(&mut p, &data.layout, &cfg, &mut Rng::new(a.seed));
    data.fit_norm(&moe, &mut p, 512);
    let mut trainer = MoeTrainer::new(Arc::clone(&data), moe, cfg.clone(), a.seed, ROLLOUT_FRAMES);
    trainer.val_windows = a.val_items;
    let spe = (data.train.len() / a.batch) as u64;
    let steps = a.steps.unwrap_or(a.epochs * spe).max(1);
    // METHOD §4.2: lr held for 20 of 300 epochs, then linear to 1e-5; scaled to this run's length.
    let schedule = Schedule::LinearDecay { lr: a.lr, hold: steps * 20 / 300, end: steps, final_lr: 1e-5 };
    let tc = TrainConfig {
        steps,
        batch_size: a.batch,
        threads: a.threads * world.comm().size(),
        seed: a.seed,
        clip_norm: Some(1.0),
        optim: AdamConfig { weight_decay: 0.0, ..AdamConfig::paper() },
        schedule,
        checkpoint_every: a.checkpoint_every,
        val_every: a.val_every,
        val_items: a.val_items,
    };
    let model_cfg = serde_json::to_value(trainer.checkpoint_config(a.parts))?;
    let opts = RunOptions { out_dir: a.out.clone(), resume: a.resume, stop_at: a.stop_at };
    note!(
        world,
        "bpmoe {}: {} params, layout J={} J_p={}, {} train / {} held-out windows, {} styles, {} steps ({} per epoch), batch {} in {} shards ({} threads x {} processes)",
        a.config,
        p.slots().iter().filter(|s| s.trainable).map(|s| s.len).sum::<usize>(),
        data.layout.joints,
        data.layout.jp(),
        data.train.len(),
        data.val.len(),
        data.by_style.len(),
        steps,
        spe,
        a.batch,
        tc.threads,
        a.threads,
        world.comm().size()
    );
    let mut last_print = std::time::Instant::now();
    let out = common::train_with(world.comm(), &trainer, &mut p, &model_cfg, &tc, &opts, &mut |pr| {
        if pr.row.val.is_some() || last_print.elapsed().as_secs_f64() > 10.0 || pr.step == pr.total_steps {
            last_print = std::time::Instant::now();
            let per = pr.elapsed / (pr.step - pr.start_step).max(1) as f64;
            eprintln!(
                "step {}/{} epoch {} loss {:.5} {} val {} | {:.3} s/step, eta {:.0} s",
                pr.step,
                pr.total_steps,
                pr.row.epoch,
                pr.row.loss,
                pr.row.terms.iter().map(|(n, v)| format!("{n} {v:.4}")).collect::<Vec<_>>().join(" "),
                pr.last_val.map_or("-".into(), |v| format!("{v:.5}")),
                per,
                pr.eta_seconds()
            );
        }
    })?;
    print_outcome(&out, &a.out, world);
    Ok(())
}

fn parse_beta(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a KL weight; pass a finite number >= 0 (the paper's is 0.001)")),
    }
}
