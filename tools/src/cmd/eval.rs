//! `phasewise eval`: score in-betweeners with the paper's metrics on a dataset cache or a BVH folder and
//! write a report in the layout of the paper's tables (docs/EVALUATION.md).
//!
//! Methods are named as `phasewise::eval::method::specs` reads them: `--methods` lists kinds
//! (`zero_velocity`, `interpolation`, `phasewise`, `motion_style`), and each `phasewise` is crossed with
//! every `--parts` count (default 2) and every `--corrections` list (default `none`, the network alone), e.g.
//! `--methods interpolation,phasewise --parts 1,2,5 --corrections none,land,track+land`.

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use phasewise::data::window::WindowKind;
use phasewise::data::{Dataset, Split};
use phasewise::eval::method::{self, Inbetweener};
use phasewise::eval::protocol::{self, L2pNorm, StylePool, TestSet};
use phasewise::eval::report::{self, ReportMeta};
use phasewise::eval::run::{self, Row, GROUND_TRUTH};
use std::path::{Path, PathBuf};

const SETS: [&str; 5] = ["seen", "unseen", "mod_arms", "mod_left_arm", "mod_right_leg"];

#[derive(clap::Args)]
pub struct Args {
    /// Test data: a dataset cache (its test split; its unseen split when built with --holdout-style) or a
    /// folder of BVH files of --profile (all of it is test data).
    #[arg(long)]
    data: PathBuf,
    /// Skeleton profile of a BVH folder (--data, --style-data): bandai, 100style, cmu21 or a file.
    #[arg(long, default_value = "bandai")]
    profile: String,
    /// Where the style clips come from (cache or folder; every clip of it); default: the same split of --data.
    #[arg(long)]
    style_data: Option<PathBuf>,
    /// A dataset cache whose train split gives L2P's sigma (default: the train split of --data).
    #[arg(long)]
    l2p_stats: Option<PathBuf>,
    /// Transition lengths L (frames at 30 fps), comma separated.
    #[arg(long, value_delimiter = ',', default_value = "10,20,40,120,140,160")]
    lengths: Vec<usize>,
    /// Methods, comma separated, in report order: zero_velocity, interpolation, phasewise, motion_style.
    #[arg(long, value_delimiter = ',', default_value = "zero_velocity,interpolation")]
    methods: Vec<String>,
    /// Part counts of the phasewise bundles (`phasewise-<N>part`), comma separated; default 2 (the shipped
    /// bundle). Each `phasewise` runs once per count and corrections list.
    #[arg(long, value_delimiter = ',')]
    parts: Option<Vec<usize>>,
    /// Corrections lists of the models, comma separated: `none` (the network alone, the default) or names
    /// joined by + (no-ik, pelvis, steer, track, land, foot-lock), e.g. none,land,track+land.
    #[arg(long, value_delimiter = ',')]
    corrections: Option<Vec<String>>,
    /// Test sets, comma separated (seen, unseen, mod_arms, mod_left_arm, mod_right_leg); default: every one
    /// the data has.
    #[arg(long, value_delimiter = ',')]
    sets: Vec<String>,
    /// Trained models of the phasewise methods: a folder of model bundles, one per method (default: the
    /// shipped models).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Write the markdown report here (PNG plots beside it); without it the report goes to stdout unless --json.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Print one JSON object per (method, length, set) on stdout.
    #[arg(long)]
    json: bool,
    /// Seed of the style-clip pairing and of the methods.
    #[arg(long, default_value_t = 3407)]
    seed: u64,
    /// Worker threads: each method runs on this many instances in parallel over the windows.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Keep at most this many windows per length (evenly spaced), for quick runs.
    #[arg(long)]
    max_windows: Option<usize>,
    /// The phases of the context frames a model is given: `online` (the default: from the 10 context frames
    /// alone, as a user's inference computes them) or `centered` (the reference protocol's, RSMT's dataset
    /// phases: each context frame labelled from the window centred on it, which reads up to 30 frames after
    /// the context, for the phases only).
    #[arg(long, value_enum, default_value = "online")]
    context_phases: ContextPhasesArg,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum ContextPhasesArg {
    Centered,
    Online,
}

impl From<ContextPhasesArg> for protocol::ContextPhases {
    fn from(a: ContextPhasesArg) -> Self {
        match a {
            ContextPhasesArg::Centered => protocol::ContextPhases::Centered,
            ContextPhasesArg::Online => protocol::ContextPhases::Online,
        }
    }
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let b = ProgressBar::new(len);
    b.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} {what} [{{bar:30}}] {{pos}}/{{len}} {{elapsed}} (eta {{eta}})"
        ))
        .expect("progress template")
        .progress_chars("=> "),
    );
    b
}

fn load(path: &Path, profile: &str, what: &str) -> anyhow::Result<(Dataset, bool)> {
    let b = bar(0, &format!("building {what} from BVH files"));
    let r = protocol::load_data(path, profile, &|done, total| {
        b.set_length(total as u64);
        b.set_position(done as u64);
    });
    b.finish_and_clear();
    Ok(r.with_context(|| format!("{what} {}", path.display()))?)
}

fn host() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let n = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(String::from))
        .unwrap_or_else(|| "?".into());
    format!("{cpu}, {n} logical CPUs, load average {load} at start")
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.lengths.is_empty() || a.lengths.iter().any(|&l| l == 0 || l > 2000) {
        anyhow::bail!("--lengths must list transition lengths between 1 and 2000 frames, e.g. 10,20,40,120");
    }
    if a.threads == 0 {
        anyhow::bail!("--threads must be at least 1");
    }
    if let Some(dir) = a.report.as_ref().and_then(|p| p.parent()).filter(|d| !d.as_os_str().is_empty()) {
        // Fail before minutes of scoring, not after.
        if !dir.is_dir() {
            anyhow::bail!("--report: the folder {} does not exist; create it first", dir.display());
        }
    }
    let mut lengths = a.lengths.clone();
    lengths.sort_unstable();
    lengths.dedup();
    for s in &a.sets {
        if !SETS.contains(&s.as_str()) {
            anyhow::bail!("unknown test set `{s}`; sets: {}", SETS.join(", "));
        }
    }
    // One instance of each method per scoring thread: a learned model runs over the windows in parallel
    // (run::evaluate_workers), one level of parallelism.
    let mut methods: Vec<Vec<Box<dyn Inbetweener + Send>>> = Vec::new();
    for (i, name) in a.methods.iter().enumerate() {
        if a.methods[..i].contains(name) {
            anyhow::bail!("--methods lists `{name}` twice");
        }
    }
    let specs = method::specs(&a.methods, a.parts.as_deref(), a.corrections.as_deref())?;
    for spec in &specs {
        let instances = (0..a.threads)
            .map(|_| method::create(spec, a.model.as_deref()))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| match &a.model {
                Some(m) => anyhow::anyhow!("{e} (--model {})", m.display()),
                None => e.into(),
            })?;
        methods.push(instances);
    }
    rayon::ThreadPoolBuilder::new().num_threads(a.threads).build_global().ok();

    let (ds, from_folder) = load(&a.data, &a.profile, "--data")?;
    let style_ds = match &a.style_data {
        Some(p) => Some(load(p, &a.profile, "--style-data")?.0),
        None => None,
    };
    if let Some(s) = &style_ds {
        if s.skeleton.joints != ds.skeleton.joints {
            anyhow::bail!(
                "--style-data has other joints than --data ({} vs {}); pass data of the same profile",
                s.joints(),
                ds.joints()
            );
        }
    }
    let mut notes = Vec::new();
    let norm = match &a.l2p_stats {
        Some(p) => {
            let st = Dataset::load(p).with_context(|| format!("--l2p-stats {}", p.display()))?;
            if st.skeleton.joints != ds.skeleton.joints {
                anyhow::bail!(
                    "--l2p-stats {} has other joints than --data; pass a cache of the same profile",
                    p.display()
                );
            }
            L2pNorm::fit(&st, WindowKind::Manifold, Split::Train, &p.display().to_string())
                .with_context(|| format!("--l2p-stats {} has no train windows", p.display()))?
        }
        None => match L2pNorm::fit(&ds, WindowKind::Manifold, Split::Train, &a.data.display().to_string()) {
            Some(n) => n,
            None => {
                notes.push("L2P sigma comes from the test data itself (no train split given): pass --l2p-stats CACHE for numbers comparable with other runs.".into());
                L2pNorm::fit(&ds, WindowKind::Manifold, Split::Test, &a.data.display().to_string())
                    .context("--data has no window long enough to fit L2P's sigma; pass --l2p-stats CACHE")?
            }
        },
    };

    // Test sets.
    let wanted = |s: &str| a.sets.is_empty() || a.sets.iter().any(|x| x == s);
    let mut sets: Vec<TestSet> = Vec::new();
    let style_src = style_ds.as_ref().unwrap_or(&ds);
    let has = |split: Split| ds.clips.iter().any(|c| c.split == split);
    if wanted("seen") || SETS[2..].iter().any(|s| wanted(s)) {
        let mut pool = StylePool::new(style_src, style_ds.is_none().then_some(Split::Test));
        let seen = protocol::build_set(
            "seen",
            "test split (styles seen in training)",
            &ds,
            Split::Test,
            &lengths,
            &mut pool,
            a.seed,
            a.max_windows,
        );
        let mods: Vec<&str> = SETS[2..].iter().copied().filter(|s| wanted(s)).collect();
        if !mods.is_empty() {
            match ds.parts.get("5") {
                Some(p5) => sets.extend(
                    protocol::modified_sets(&seen, &mut pool, p5, a.seed)
                        .into_iter()
                        .filter(|s| mods.contains(&s.name.as_str())),
                ),
                None => notes.push("the data has no 5-part scheme: no part-modified sets".into()),
            }
        }
        if wanted("seen") {
            sets.insert(0, seen);
        }
    }
    if wanted("unseen") {
        if has(Split::Unseen) {
            let mut pool = StylePool::new(style_src, style_ds.is_none().then_some(Split::Unseen));
            let set = protocol::build_set(
                "unseen",
                "held-out style (split `unseen`)",
                &ds,
                Split::Unseen,
                &lengths,
                &mut pool,
                a.seed,
                a.max_windows,
            );
            let at = sets.iter().position(|s| s.name.starts_with("mod_")).unwrap_or(sets.len());
            sets.insert(at, set);
        } else if a.sets.iter().any(|s| s == "unseen") {
            anyhow::bail!("--sets unseen: {} has no unseen split; build the cache with `phasewise data build --holdout-style STYLE`", a.data.display());
        }
    }
    let total: usize = sets.iter().flat_map(|s| s.samples.values()).map(Vec::len).sum();
    for s in &mut sets {
        s.context_phases = a.context_phases.into();
    }
    if total == 0 {
        anyhow::bail!(
            "no test window: no test clip of {} is long enough for L = {:?} (10 + L + 10 frames)",
            a.data.display(),
            lengths
        );
    }

    // A trained model refuses another rig: ask each method about every sample's skeleton (and its style
    // clip's) now, so a wrong --data is a message before any scoring, not a failure in the middle of it.
    for instances in &methods {
        let m = &instances[0];
        for s in sets.iter().flat_map(|s| s.samples.values()).flatten() {
            m.check(&s.body, &ds.parts)
                .and_then(|_| m.check(&s.style_clip.body, &ds.parts))
                .map_err(|e| anyhow::anyhow!("`{}` cannot run on {} ({}): {e}", m.name(), a.data.display(), s.clip))?;
        }
    }
    let b = bar((total * (methods.len() + 1)) as u64, "scoring");
    let tick = || b.inc(1);
    let mut rows: Vec<Row> = run::evaluate(None, &sets, &ds.parts, &norm, a.seed, &tick);
    let mut timings = Vec::new();
    for instances in methods.iter_mut() {
        let mut workers: Vec<&mut (dyn Inbetweener + Send)> =
            instances.iter_mut().map(|m| m.as_mut() as &mut (dyn Inbetweener + Send)).collect();
        let name = workers[0].name();
        let t0 = std::time::Instant::now();
        rows.extend(run::evaluate_workers(&mut workers, &sets, &ds.parts, &norm, a.seed, &tick));
        timings.push((name, t0.elapsed().as_secs_f64()));
    }
    b.finish_and_clear();
    let frames: usize = sets.iter().flat_map(|s| s.samples.iter()).map(|(l, v)| l * v.len()).sum();
    let timing_lines: Vec<String> = timings
        .iter()
        .map(|(name, secs)| {
            format!(
                "`{name}`: {total} windows ({frames} generated frames) infilled and scored in {secs:.1} s wall with {} \
                 workers: {:.2} ms per window, {:.3} ms per frame",
                a.threads,
                1e3 * secs / total as f64,
                1e3 * secs / frames.max(1) as f64
            )
        })
        .collect();
    for l in &timing_lines {
        eprintln!("{l}");
    }

    if a.json {
        print!("{}", report::json_lines(&rows));
    }
    let mut names = vec![GROUND_TRUTH.to_string()];
    names.extend(methods.iter().map(|m| m[0].name()));
    let mut meta = ReportMeta {
        title: "phasewise evaluation".into(),
        lines: vec![
            format!("Command: `{}`", std::env::args().collect::<Vec<_>>().join(" ")),
            format!(
                "Data: `{}` ({}; {} clips, profile `{}`)",
                a.data.display(),
                if from_folder { "BVH folder, built without augmentation" } else { "dataset cache" },
                ds.clips.len(),
                ds.profile
            ),
            format!(
                "Style clips: {}",
                a.style_data.as_ref().map_or("the same split of the data".into(), |p| format!("`{}`", p.display()))
            ),
            format!("L2P sigma: {}", norm.source),
            format!("Machine: {} ({} scoring threads)", host(), a.threads),
        ],
        sets: sets
            .iter()
            .map(|s| {
                (
                    s.name.clone(),
                    s.description.clone(),
                    s.samples.iter().map(|(&l, v)| (l, v.len(), s.dropped.get(&l).copied().unwrap_or(0))).collect(),
                )
            })
            .collect(),
        plots: Vec::new(),
        notes,
    };
    meta.notes.push("Scored frames: the L frames strictly between the last context frame (9) and the target (10 + L), as Harvey et al.; positions and rotations faced at frame 9. Skating measures every foot joint against one ground plane per sample, the lowest foot joint's floor (docs/EVALUATION.md); the raw-|y| variant is RSMT's.".into());
    meta.notes.push(match protocol::ContextPhases::from(a.context_phases) {
        protocol::ContextPhases::Centered => "Context phases: `centered` (the reference protocol's, as RSMT's benchmark passes the dataset's phases): each context frame's phase is the PAE's label from the 61-frame window centred on it, which READS UP TO 30 FRAMES AFTER THE CONTEXT (for the phases only; the methods' poses are the context and the target). A user does not have those frames; the default `--context-phases online` reads the 10 context frames alone.".to_string(),
        protocol::ContextPhases::Online => "Context phases: `online` (what a user's inference does): each context frame's phase from the 10 context frames alone, by the bundle's context phase estimator (a bundle without one: the PAE with its windows reflected at the last context frame). Nothing after the last context frame is read.".to_string(),
    });
    meta.notes.extend(timing_lines.iter().map(|l| format!("Timing (the machine's load is in the header): {l}")));
    meta.notes.push("Style-blind methods (zero_velocity, interpolation) score the same on the part-modified sets as on `seen`: only the style clip changes there.".into());
    match &a.report {
        Some(path) => {
            // One PNG per plain set, beside the report.
            let stem = path.file_stem().map_or("report".into(), |s| s.to_string_lossy().into_owned());
            let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
            for s in sets.iter().filter(|s| !s.name.starts_with("mod_")) {
                let file = format!("{stem}_{}.png", s.name);
                report::plot_set(&rows, &names, &s.name, &dir.join(&file))?;
                meta.plots.push((
                    format!("set {}: NPSS, L2P, MPJPE-cm and skating against the transition length", s.name),
                    file,
                ));
            }
            let text = report::markdown(&meta, &rows, &names, &lengths);
            std::fs::write(path, text)
                .with_context(|| format!("cannot write the report {}; check the folder exists", path.display()))?;
            eprintln!("wrote {}", path.display());
        }
        None if !a.json => print!("{}", report::markdown(&meta, &rows, &names, &lengths)),
        None => {}
    }
    Ok(())
}
