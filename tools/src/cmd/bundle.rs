//! `phasewise bundle --pae DIR [--context-phase DIR] --moe DIR --sampler DIR -o DIR`: pack the trained
//! networks into one model bundle (model.toml, profile.toml and weights-only checkpoints; `phasewise::api::bundle` documents the
//! layout and what loading checks). The bundle is loaded back before this command reports success.

use std::path::PathBuf;

use phasewise::api::{Bundle, Model};

#[derive(clap::Args)]
pub struct Args {
    /// The phase autoencoder (directory written by `phasewise train phase`, or its .safetensors file).
    #[arg(long)]
    pae: PathBuf,
    /// The context phase estimator (directory written by `phasewise train context-phase`): what gives the
    /// context frames' phases from those frames alone. Without it, online inference runs the PAE on the frames
    /// up to the last context frame, which is far less accurate.
    #[arg(long, value_name = "DIR")]
    context_phase: Option<PathBuf>,
    /// The BPMoE (directory written by `phasewise train moe`, or its .safetensors file).
    #[arg(long)]
    moe: PathBuf,
    /// The sampler (directory written by `phasewise train sampler`, or its .safetensors file).
    #[arg(long)]
    sampler: PathBuf,
    /// Output directory of the bundle (created if missing; its bundle files are replaced).
    #[arg(short, long)]
    output: PathBuf,
    /// Bundle name (default phasewise-<n>part, or phasewise-motion-style for the ablation).
    #[arg(long)]
    name: Option<String>,
    /// A note stored in model.toml (e.g. the training data's licence).
    #[arg(long)]
    note: Option<String>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let bundle = Bundle::from_training(
        &a.pae,
        a.context_phase.as_deref(),
        &a.moe,
        &a.sampler,
        a.name.as_deref(),
        a.note.clone(),
    )?;
    bundle.save(&a.output)?;
    let model = Model::load(&a.output)?;
    let m = model.manifest();
    println!(
        "wrote bundle {} to {}: profile {}, {} parts ({}) x {} phase channels, {} fps",
        m.name,
        a.output.display(),
        m.profile,
        m.parts,
        m.part_names.join(", "),
        m.channels,
        m.fps
    );
    for (what, t) in [("pae", &m.trained.pae), ("moe", &m.trained.moe), ("sampler", &m.trained.sampler)] {
        println!("  {what}: {t}");
    }
    Ok(())
}
