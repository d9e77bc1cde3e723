//! `phasewise train sampler`: stage 2, the motion sampler trained through the frozen BPMoE decoder.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{bail, Context};
use phasewise::data::phase_labels::PhaseLabels;
use phasewise::data::Dataset;
use phasewise::models::context_phase;
use phasewise::models::moe::{self, load_moe};
use phasewise::models::sampler::{macs, param_count};
use phasewise::models::style::StyleInput;
use phasewise::optim::Schedule;
use phasewise::train::common::{self, RunOptions};
use phasewise::train::sampler::{
    build_model, config_for, default_train_config, tta_cap_for, warm_start, with_style_input, ContextPhases,
    SamplerData, SamplerWorker, MAX_LEN, MAX_MAX_LEN, MIN_LEN,
};

use super::common::{note, print_outcome, progress_bar, World};

#[derive(clap::Args)]
pub struct Args {
    /// The dataset cache with phase labels (`phasewise train phase --label`).
    #[arg(long)]
    data: PathBuf,
    /// The trained BPMoE (directory written by `phasewise train moe`, or its .safetensors file).
    #[arg(long)]
    moe: PathBuf,
    /// Model size: small or paper.
    #[arg(long, default_value = "small")]
    config: String,
    /// What the style encoder reads: phase (the body-part phase sequence, the paper's method) or motion
    /// (RSMT's per-frame motion features of the style clip: the paper's Table 3 ablation).
    #[arg(long, default_value = "phase")]
    style_input: String,
    /// Output directory: checkpoint.safetensors, model.safetensors, loss.csv.
    #[arg(short, long)]
    output: PathBuf,
    /// Training steps. Default 2000.
    #[arg(long, default_value_t = 2000)]
    steps: u64,
    /// Windows per chunk (one style each); a step runs one chunk per shard (--threads x processes).
    #[arg(long, default_value_t = 16)]
    chunk: usize,
    /// Steps over which the curriculum's upper length grows from 20 to 40 (RSMT: 3 epochs).
    #[arg(long)]
    curriculum_steps: Option<u64>,
    /// Data-parallel threads of this process. Each batch is cut into threads x processes shards (processes: the
    /// ranks of `mpirun -np N` or `srun`, else 1), and the weights depend only on that product and the seed.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    #[arg(long, default_value_t = 3407)]
    seed: u64,
    #[arg(long, default_value_t = 100)]
    checkpoint_every: u64,
    /// Continue from <output>/checkpoint.safetensors with the same options; a larger --steps extends a
    /// finished run, and --decay-from at or after the checkpoint's step branches it into a decay.
    #[arg(long)]
    resume: bool,
    /// Hold the paper's constant learning rate 1e-3 until this update, then decay it linearly (a departure
    /// from the paper's constant rate, for a run that has stopped improving at 1e-3).
    #[arg(long, requires = "decay_until")]
    decay_from: Option<u64>,
    /// The update at which the linear decay reaches --final-lr (it stays there after).
    #[arg(long, requires = "decay_from")]
    decay_until: Option<u64>,
    /// The learning rate the decay ends at (default 1e-5; only with --decay-from and --decay-until).
    #[arg(long, requires = "decay_from")]
    final_lr: Option<f32>,
    /// The (initial) learning rate. Default 1e-3, the paper's; a fine-tune (--init-from) of a decayed run
    /// may want less.
    #[arg(long)]
    lr: Option<f32>,
    /// The curriculum's longest transition, in frames (default 40, RSMT's). Above 51 the train split is cut
    /// into stretches of 10 + N frames and cropped per chunk; the tta cap becomes 10 + N - 5 (RSMT's rule).
    /// For the long transitions of the paper's tables (120-160). A step costs about N / 40 times more.
    #[arg(long)]
    max_len: Option<usize>,
    /// With --max-len above 40: the share of chunks drawn from above 40 frames (the rest from RSMT's 20-40),
    /// e.g. 0.5. Default: every length in 20..=N equally often.
    #[arg(long, requires = "max_len")]
    long_share: Option<f32>,
    /// Start from the weights of an earlier sampler run (its output directory or checkpoint file) instead
    /// of a random initialisation: a fine-tune. The sampler settings must match it; the optimizer and the
    /// step count start afresh, and the earlier run is not changed.
    #[arg(long)]
    init_from: Option<PathBuf>,
    /// Weight of an extra L1 on the hip's rotation alone (default 0, the paper's losses). Without it the
    /// sampler uses the hip rotation it hands the BPMoE as a control input and lets the hip go about 20 degrees wrong
    /// on the first frame (docs/API.md, "The pelvis").
    #[arg(long, value_name = "W")]
    hip_rot_weight: Option<f32>,
    /// Pass no gradient from the frozen BPMoE's hip-rotation inputs back to the sampler, so the hip rotation
    /// is learned from its own targets and cannot serve as a control of the BPMoE (the cause of a pelvis that
    /// snaps at the first generated frame).
    #[arg(long)]
    detach_hip_rotation: bool,
    /// The context phase estimator (`phasewise train context-phase`): the context frames' phases are its
    /// estimate from the context frames alone, as inference computes them. Without it they are the labels',
    /// which read 30 frames past the context (the reference protocol).
    #[arg(long, value_name = "DIR")]
    context_phase: Option<PathBuf>,
    /// Weight of the last frame's position loss (default 1, RSMT's; its rotation loss gets half of it): how
    /// hard the network is pushed to land on the keyframe itself.
    #[arg(long, value_name = "W")]
    last_frame_weight: Option<f32>,
    /// Weight of an extra L1 on the hip's position alone, every frame (default 0, the paper's losses): the
    /// root's path, which decides the global error of long transitions.
    #[arg(long, value_name = "W")]
    root_weight: Option<f32>,
    /// Weight of an L1 on the hip rotation's change from frame to frame (default 0, the paper's losses): it
    /// prices a turn of the hips at the first generated frame as much as at any other, so the hips continue
    /// the context instead of jumping.
    #[arg(long, value_name = "W")]
    hip_turn_weight: Option<f32>,
    /// Weight of the first generated frame's own position and rotation L1s, the hip rotation's included
    /// (default 0, the paper's losses): the first frame continues the context, as `--last-frame-weight` pushes
    /// the last one onto the keyframe.
    #[arg(long, value_name = "W")]
    first_frame_weight: Option<f32>,
    /// Weight of an extra L1 on the hip's position at the last frame (default 0, the paper's losses): the
    /// landing's root, which the last frame's position loss weighs as one joint of many although a missed
    /// root moves every joint off the keyframe.
    #[arg(long, value_name = "W")]
    last_root_weight: Option<f32>,
    /// The standard deviation of the latent noise on the offset and target encodings (default 0.5, RSMT's).
    /// The noise is full while more than 30 frames remain and fades out over the 25 before the last 5, so it decides
    /// how much a long transition's early frames can rely on where the keyframe is; at 0.5 the network drifts
    /// ahead of or behind the ground truth's pace over 120-160 frames. Inference draws it only with a seed.
    #[arg(long, value_name = "S")]
    noise_std: Option<f32>,
    /// Also give the offset encoder the hip's ground-plane offset to the keyframe divided by the frames left:
    /// the mean velocity that arrives on time, which the paper's sampler has to work out from the offset and
    /// the time embedding. With --init-from a sampler without it, its weights start at zero, so the fine-tune
    /// starts from exactly the earlier network.
    #[arg(long)]
    pace_input: bool,
}

pub fn run(args: Args, world: &World) -> anyhow::Result<()> {
    if args.chunk == 0 || args.threads == 0 || args.steps == 0 {
        bail!("--chunk, --threads and --steps must be at least 1");
    }
    let lr = args.lr.unwrap_or(1e-3);
    if !(lr.is_finite() && lr > 0.0 && lr <= 1.0) {
        bail!("--lr must be a number in (0, 1]; got {lr}");
    }
    let max_len = args.max_len.unwrap_or(MAX_LEN);
    if !(MIN_LEN..=MAX_MAX_LEN).contains(&max_len) {
        bail!("--max-len must be {MIN_LEN} to {MAX_MAX_LEN} frames; got {max_len}");
    }
    if let Some(share) = args.long_share {
        if !(share.is_finite() && (0.0..=1.0).contains(&share)) || max_len <= MAX_LEN {
            bail!("--long-share must be a number in [0, 1], with --max-len above {MAX_LEN}; got {share} (--max-len {max_len})");
        }
    }
    let decay = match (args.decay_from, args.decay_until) {
        (Some(hold), Some(end)) => {
            if end <= hold {
                bail!("--decay-until ({end}) must be after --decay-from ({hold})");
            }
            let final_lr = args.final_lr.unwrap_or(1e-5);
            if !(final_lr.is_finite() && final_lr > 0.0 && final_lr <= lr) {
                bail!("--final-lr must be a number in (0, {lr:e}], the rate it decays from; got {final_lr}");
            }
            Some((hold, end, final_lr))
        }
        _ => None,
    };
    let style_input = match args.style_input.as_str() {
        "phase" => StyleInput::Phase,
        "motion" => StyleInput::Motion,
        other => bail!("unknown --style-input {other:?}; use phase or motion"),
    };
    let ds = Arc::new(
        Dataset::load(&args.data).with_context(|| format!("cannot load the dataset cache {}", args.data.display()))?,
    );
    let moe_file = moe::checkpoint_file(&args.moe).map_err(anyhow::Error::msg)?;
    let moe_ck = phasewise::io::checkpoint::Checkpoint::open(&moe_file).map_err(anyhow::Error::msg)?;
    let parts = moe::parse_checkpoint_config(&moe_file, moe_ck.config()).map_err(anyhow::Error::msg)?.parts;
    let (moe_model, moe_params, moe_cfg, pose) = load_moe(&args.moe).map_err(anyhow::Error::msg)?;
    let labels = PhaseLabels::load(&ds, parts).map_err(anyhow::Error::msg)?.with_context(|| {
        format!("{} has no phase labels of the {parts}-part scheme; run `phasewise train phase --parts {parts} --label --data {}` first", args.data.display(), args.data.display())
    })?;
    let part_channels = vec![labels.meta.channels; labels.meta.parts];
    if 2 * labels.width() != moe_cfg.phase_dim {
        bail!(
            "the BPMoE reads {} phase values but the labels have {} channels x 2; train the BPMoE on these labels",
            moe_cfg.phase_dim,
            labels.width()
        );
    }
    let Some(config) = config_for(&args.config, &pose, &part_channels, moe_cfg.z_dim, ds.settings.fps as f32) else {
        bail!("unknown --config {:?}; use small or paper", args.config);
    };
    let mut config = with_style_input(config, style_input, ds.joints());
    config.tta_cap = tta_cap_for(config.context, max_len);
    if args.pace_input {
        let hip = pose.hip_pos();
        // The ground plane is x and z (the data are Y-up).
        config.pace_from = vec![hip.start, hip.start + 2];
    }
    if let Some(s) = args.noise_std {
        if !(s.is_finite() && s >= 0.0) {
            bail!("--noise-std must be a finite number >= 0; got {s}");
        }
        config.noise_std = s;
    }
    let shards = args.threads * world.comm().size();
    note!(world, "collecting windows and style clips of {} ...", args.data.display());
    let data =
        SamplerData::build_long(Arc::clone(&ds), &pose, Arc::new(labels), args.chunk, args.seed, style_input, max_len)
            .map_err(anyhow::Error::msg)?;
    if data.train_chunks.len() < shards {
        bail!(
            "{} training chunks of {} windows, fewer than the {shards} shards of a step (--threads x processes); \
             lower --chunk",
            data.train_chunks.len(),
            args.chunk,
        );
    }
    let mut data = data;
    if let Some(dir) = &args.context_phase {
        let (estimator, params) = context_phase::load(dir).map_err(anyhow::Error::msg)?;
        let c = &estimator.config;
        if c.profile != ds.profile || c.parts != parts || c.phase_dim() != 2 * part_channels.iter().sum::<usize>() {
            bail!(
                "the context phase estimator is for {} parts x {} channels of profile {}, the BPMoE's labels are {parts} parts x {} of {}; train one on these labels",
                c.parts,
                c.channels,
                c.profile,
                part_channels[0],
                ds.profile
            );
        }
        if c.context != config.context {
            bail!(
                "the context phase estimator reads {} frames, the sampler {}; train one for {}",
                c.context,
                config.context,
                config.context
            );
        }
        data.context_phases = Some(ContextPhases { ds: Arc::clone(&ds), estimator, params });
    }
    let style_norm = data.style_norm.clone();
    let (sampler, mut params) = build_model(config.clone(), args.seed);
    let init = match &args.init_from {
        Some(path) => {
            let (file, step) = warm_start(&mut params, &config, path).map_err(anyhow::Error::msg)?;
            note!(
                world,
                "fine-tuning from {}{}",
                file.display(),
                step.map(|s| format!(" (step {s})")).unwrap_or_default()
            );
            Some(serde_json::json!({ "file": file.display().to_string(), "step": step }))
        }
        None => None,
    };
    let (per_frame, once) = macs(&config, data.style_frames);
    note!(
        world,
        "sampler {} ({style_input:?} style input, {} channels): {} parameters, {:.2} M MACs per frame (+ {:.1} M once per transition); {} train / {} validation chunks of {}; {} steps",
        args.config,
        config.style_channels,
        param_count(&params, "sampler."),
        per_frame as f64 / 1e6,
        once as f64 / 1e6,
        data.train_chunks.len(),
        data.val_chunks.len(),
        args.chunk,
        args.steps
    );
    let mut cfg = default_train_config(args.steps, args.seed);
    cfg.schedule = Schedule::Constant { lr };
    if let Some((hold, end, final_lr)) = decay {
        // From the constant rate, so updates before `hold` are those of a constant run.
        cfg.schedule = Schedule::LinearDecay { lr, hold, end, final_lr };
    }
    cfg.batch_size = shards;
    cfg.threads = shards;
    cfg.checkpoint_every = args.checkpoint_every;
    cfg.val_items = cfg.val_items.min(data.val_chunks.len());
    let curriculum = args.curriculum_steps.unwrap_or_else(|| 3 * (data.train_chunks.len() / shards).max(1) as u64);
    let mut worker = SamplerWorker::new(
        Arc::new(sampler),
        Arc::new(moe_model),
        Arc::new(moe_params),
        Arc::new(pose),
        Arc::new(data),
        curriculum,
    );
    worker.long_share = args.long_share;
    if let Some(w) = args.hip_rot_weight {
        if !(w.is_finite() && w >= 0.0) {
            bail!("--hip-rot-weight must be a finite number >= 0; got {w}");
        }
        worker.weights.hip_rot = w;
    }
    worker.hip_rotation_detached = args.detach_hip_rotation;
    if let Some(w) = args.root_weight {
        if !(w.is_finite() && w >= 0.0) {
            bail!("--root-weight must be a finite number >= 0; got {w}");
        }
        worker.weights.root_pos = w;
    }
    if let Some(w) = args.hip_turn_weight {
        if !(w.is_finite() && w >= 0.0) {
            bail!("--hip-turn-weight must be a finite number >= 0; got {w}");
        }
        worker.weights.hip_turn = w;
    }
    if let Some(w) = args.first_frame_weight {
        if !(w.is_finite() && w >= 0.0) {
            bail!("--first-frame-weight must be a finite number >= 0; got {w}");
        }
        worker.weights.first_frame = w;
    }
    if let Some(w) = args.last_root_weight {
        if !(w.is_finite() && w >= 0.0) {
            bail!("--last-root-weight must be a finite number >= 0; got {w}");
        }
        worker.weights.last_root = w;
    }
    if let Some(w) = args.last_frame_weight {
        if !(w.is_finite() && w >= 0.0) {
            bail!("--last-frame-weight must be a finite number >= 0; got {w}");
        }
        worker.weights.last_pos = w;
        worker.weights.last_rot = 0.5 * w;
    }
    if max_len > MAX_LEN {
        // Both workers on one length: lengths of 20-160 per chunk would idle a core (SamplerWorker docs).
        worker.length_per_step = Some(args.seed);
    }
    let bar = progress_bar(args.steps, world);
    let opts = RunOptions { out_dir: args.output.clone(), resume: args.resume, stop_at: None };
    let mut model_json = serde_json::json!({ "kind": "sampler", "config": config, "size": args.config, "parts": parts, "moe": args.moe.display().to_string() });
    // Only a departure from the defaults enters the run config, so the runs before these options resume.
    if max_len != MAX_LEN {
        model_json["max_len"] = max_len.into();
    }
    if worker.length_per_step.is_some() {
        model_json["length_per_step"] = true.into();
    }
    if let Some(share) = args.long_share {
        model_json["long_share"] = share.into();
    }
    if let Some(init) = init {
        model_json["init_from"] = init;
    }
    if let Some(w) = args.hip_rot_weight {
        model_json["hip_rot_weight"] = w.into();
    }
    if args.detach_hip_rotation {
        model_json["detach_hip_rotation"] = true.into();
    }
    if let Some(dir) = &args.context_phase {
        model_json["context_phase"] = dir.display().to_string().into();
    }
    if let Some(w) = args.root_weight {
        model_json["root_weight"] = w.into();
    }
    if let Some(w) = args.last_frame_weight {
        model_json["last_frame_weight"] = w.into();
    }
    if let Some(w) = args.hip_turn_weight {
        model_json["hip_turn_weight"] = w.into();
    }
    if let Some(w) = args.first_frame_weight {
        model_json["first_frame_weight"] = w.into();
    }
    if let Some(w) = args.last_root_weight {
        model_json["last_root_weight"] = w.into();
    }
    if let Some(norm) = &style_norm {
        // The motion input's z-score, needed to feed the style encoder at inference.
        model_json["style_norm"] = serde_json::to_value(norm).expect("the norm serialises");
    }
    let outcome = common::train_with(world.comm(), &worker, &mut params, &model_json, &cfg, &opts, &mut |pr| {
        bar.set_position(pr.step);
        let val = pr.last_val.map(|v| format!(" val {v:.4}")).unwrap_or_default();
        bar.set_message(format!("loss {:.4}{val}", pr.row.loss));
    });
    bar.finish_and_clear();
    let outcome = outcome?;
    print_outcome(&outcome, &args.output, world);
    Ok(())
}
