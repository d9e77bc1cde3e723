//! `phasewise infill`: the frames between a context and a target keyframe, in a style, with per-part edits.
//!
//! ```text
//! phasewise infill --from A.bvh:FRAME --to B.bvh:FRAME --frames N --style S.bvh
//!                  [--part NAME [--amp X] [--freq Y]]... [--swap PART=T.bvh]... [--seed K]
//!                  [--corrections LIST] -o out.bvh [--png sheet.png] [--html view.html] [--gif view.gif]
//!                  [--json] [--model DIR]
//! ```
//!
//! - Context: the 10 frames of A up to and including FRAME (so FRAME >= 9). Target: frame FRAME of B, as it
//!   stands in B's own coordinates. FRAME counts from 0.
//! - out.bvh holds the context frames followed by the N generated frames, the last of which lands on the
//!   target, on A's skeleton at A's frame time.
//! - `--part NAME` starts an edit of one body part; the `--amp X` (amplitude scale) and `--freq Y` (frequency
//!   scale) after it apply to that part, 1 = unchanged. `--swap PART=T.bvh` takes that part's phases from
//!   another clip (paper §4.3). Part names are the model's (`phasewise parts` lists a profile's).
//! - `--seed K` draws the latent noise (the same seed gives the same frames); 0, the default, is no noise.
//! - `--corrections LIST`: what runs on the network's frames, `none` or names joined by `+` (`track+land`;
//!   `api::Corrections`, the library's list form); default `api::Corrections::default()`. The switches
//!   `--land`, `--track`, `--steer`, `--foot-lock` and `--pelvis-from-spine` are hidden aliases that add one
//!   name each.
//! - `--png` writes a contact sheet; with edits it shows the unedited transition next to the edited one.
//!   `--html` writes the same clips as a 3D viewer page, the target as a ghost, and `--gif` as an animated GIF
//!   (`phasewise view`).
//! - `--json` prints a summary: frames written, target error in cm, the edits applied.
//!
//! Every mistake is one `error: ...` line and a non-zero exit, and nothing is written: the outputs are
//! produced in memory and only then written, each atomically, and a failure writing the second puts the
//! first back as it was.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use clap::{ArgMatches, FromArgMatches};
use phasewise::api::{Corrections, Edits, Model, Request, Steering, StyleSwap, Tracking, Transition};
use phasewise::motion::{bvh, kinematics, Clip};
use phasewise::plot::skeleton::{contact_sheet, part_colors, part_of_joint, points, SheetOptions, SheetRow, View};
use serde_json::json;

use super::common::{assets, check_output, parse_clip_frame, write_all_or_nothing, DEFAULT_BUNDLE};
use super::inspect::print_out;

/// Largest amplitude or frequency scale accepted: the library's bound (`api::MAX_EDIT_SCALE`).
pub const MAX_SCALE: f32 = phasewise::api::MAX_EDIT_SCALE;

/// The arguments as clap parses them; [`Args`] adds the `--part` groups, which need the order of the flags.
#[derive(clap::Args, Debug)]
pub struct RawArgs {
    /// Context: A.bvh:FRAME, the 10 frames of A up to and including FRAME (counted from 0).
    #[arg(long, value_name = "A.bvh:FRAME")]
    pub from: String,
    /// Target keyframe: B.bvh:FRAME, frame FRAME of B in B's own coordinates.
    #[arg(long, value_name = "B.bvh:FRAME")]
    pub to: String,
    /// Frames to generate; the last is generated to land on the target.
    #[arg(long, value_name = "N", allow_hyphen_values = true)]
    pub frames: String,
    /// The style clip, S.bvh or S.bvh:START (same skeleton; the style encoder reads 120 frames from START,
    /// default 0).
    #[arg(long, value_name = "S.bvh")]
    pub style: String,
    /// Start an edit of body part NAME; the --amp and --freq after it apply to it (repeatable).
    #[arg(long = "part", value_name = "NAME", action = clap::ArgAction::Append)]
    pub part: Vec<String>,
    /// Amplitude scale of the --part before it (1 = unchanged; 0.5 halves, 2.5 enlarges the motion).
    #[arg(long = "amp", value_name = "X", action = clap::ArgAction::Append, allow_hyphen_values = true)]
    pub amp: Vec<String>,
    /// Frequency scale of the --part before it (1 = unchanged; 2 turns its phase twice as fast: hands and knees cycle faster, a walk keeps the step rate its keyframes set).
    #[arg(long = "freq", value_name = "Y", action = clap::ArgAction::Append, allow_hyphen_values = true)]
    pub freq: Vec<String>,
    /// Take body part PART's phases from clip T.bvh (or T.bvh:START) instead of the style clip (repeatable).
    #[arg(long = "swap", value_name = "PART=T.bvh", action = clap::ArgAction::Append)]
    pub swap: Vec<String>,
    /// Seed of the latent noise: 0 = no noise (the mean behaviour); the same seed gives the same frames.
    #[arg(long, value_name = "K", default_value = "0", allow_hyphen_values = true)]
    pub seed: String,
    /// The BVH file to write: the context frames, then the generated ones.
    #[arg(short, long, value_name = "out.bvh")]
    pub output: PathBuf,
    /// Also write a PNG contact sheet (unedited next to edited when there are edits).
    #[arg(long, value_name = "sheet.png")]
    pub png: Option<PathBuf>,
    /// Also write a self-contained 3D viewer page of the result (unedited next to edited when there are edits).
    #[arg(long, value_name = "view.html")]
    pub html: Option<PathBuf>,
    /// Also write an animated GIF of the result (a three-quarter view, as the page shows it).
    #[arg(long, value_name = "view.gif")]
    pub gif: Option<PathBuf>,
    /// Print a JSON summary (frames written, target error in cm, edits applied) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Model bundle directory; default: the shipped assets/models/phasewise-2part.
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// Edits on the paper's single chain: the edited phases drive the whole body, so other parts may respond
    /// too. Default: isolated edits (the parts not edited keep exactly their unedited motion; twice the work
    /// per frame).
    #[arg(long)]
    pub coupled: bool,
    /// What runs on the network's frames: `none` (the network alone) or names joined by + (no-ik, pelvis,
    /// steer, track, land, foot-lock), e.g. track+land. land: the last frame onto the keyframe exactly (a warp
    /// over the whole transition); track: the root held near the straight line to the target (transitions
    /// over 40 frames, fully from 120); steer: the
    /// root steered toward the target; foot-lock: planted feet pinned; pelvis: the pelvis rebuilt from the
    /// spine; no-ik: FK of the predicted rotations alone. Default: the library's default corrections,
    /// track+land (the last frame on the keyframe); `none` gives the paper's method.
    #[arg(long, value_name = "LIST")]
    pub corrections: Option<String>,
    /// With steer in --corrections: the largest root correction of one frame, in cm (default 1).
    #[arg(long, value_name = "CM", allow_hyphen_values = true)]
    pub steer_max_cm: Option<f32>,
    /// Alias: adds `land` to --corrections.
    #[arg(long, hide = true)]
    pub land: bool,
    /// Alias: adds `track` to --corrections.
    #[arg(long, hide = true)]
    pub track: bool,
    /// Alias: adds `steer` to --corrections.
    #[arg(long, hide = true)]
    pub steer: bool,
    /// Alias: adds `foot-lock` to --corrections.
    #[arg(long, hide = true)]
    pub foot_lock: bool,
    /// Alias: adds `pelvis` to --corrections.
    #[arg(long, hide = true)]
    pub pelvis_from_spine: bool,
}

/// `phasewise infill`'s arguments: clap's parse plus the flags in command-line order, so each `--amp` and
/// `--freq` can be given to the `--part` before it.
#[derive(Debug)]
pub struct Args {
    pub raw: RawArgs,
    /// `(position, flag, value)` of every --part, --amp and --freq, in command-line order.
    pub ordered: Vec<(usize, Flag, String)>,
}

/// The three order-dependent flags.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flag {
    Part,
    Amp,
    Freq,
}

impl Flag {
    fn name(self) -> &'static str {
        match self {
            Flag::Part => "--part",
            Flag::Amp => "--amp",
            Flag::Freq => "--freq",
        }
    }
}

impl FromArgMatches for Args {
    fn from_arg_matches(m: &ArgMatches) -> Result<Self, clap::Error> {
        let raw = RawArgs::from_arg_matches(m)?;
        let mut ordered = Vec::new();
        for (id, flag) in [("part", Flag::Part), ("amp", Flag::Amp), ("freq", Flag::Freq)] {
            if let (Some(ix), Some(vals)) = (m.indices_of(id), m.get_many::<String>(id)) {
                ordered.extend(ix.zip(vals).map(|(i, v)| (i, flag, v.clone())));
            }
        }
        ordered.sort_by_key(|(i, _, _)| *i);
        Ok(Args { raw, ordered })
    }

    fn update_from_arg_matches(&mut self, m: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(m)?;
        Ok(())
    }
}

impl clap::Args for Args {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        RawArgs::augment_args(cmd)
    }
    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        RawArgs::augment_args_for_update(cmd)
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let r = &args.raw;
    // Everything the command line says is checked before any file is read.
    let from = parse_clip_frame("--from", &r.from)?;
    let to = parse_clip_frame("--to", &r.to)?;
    let frames = parse_frames(&r.frames, MAX_FRAMES)?;
    let edits = group_edits(&args.ordered)?;
    let swaps = r.swap.iter().map(|s| parse_swap(s)).collect::<anyhow::Result<Vec<_>>>()?;
    let seed = parse_seed(&r.seed)?;
    let corrections = parse_corrections(r)?;
    let (style_path, style_start) = parse_style(&r.style);
    let mut inputs: Vec<&Path> = vec![&from.path, &to.path, &style_path];
    inputs.extend(swaps.iter().map(|s| s.path.as_path()));
    check_output("-o", &r.output, &inputs)?;
    if let Some(png) = &r.png {
        inputs.push(&r.output);
        check_output("--png", png, &inputs)?;
    }
    inputs.push(&r.output);
    inputs.extend(r.png.as_deref());
    for (flag, p) in [("--html", &r.html), ("--gif", &r.gif)] {
        if let Some(p) = p {
            check_output(flag, p, &inputs)?;
            inputs.push(p);
        }
    }

    let model = load_model(r.model.as_deref())?;
    let load = |p: &Path| bvh::load(p);
    let context = load(&from.path)?;
    let target = if to.path == from.path { context.clone() } else { load(&to.path)? };
    let style = load(&style_path)?;
    let mut request = Request::new(context, from.frame, target, to.frame, frames, style);
    request.style_start = style_start;
    request.seed = seed;
    request.corrections = corrections;
    request.edits = to_edits(&edits).isolated(!r.coupled);
    for sw in &swaps {
        let clip = load(&sw.path)?;
        request.swaps.push(StyleSwap { part: sw.part.clone(), clip, start: sw.start });
    }
    let edited = !edits.is_empty() || !swaps.is_empty();
    // The unedited version is only needed for the picture's comparison row.
    let pictured = r.png.is_some() || r.html.is_some() || r.gif.is_some();
    let plain_request = (edited && pictured).then(|| {
        let mut q = request.clone();
        q.edits = Edits::none();
        q.swaps.clear();
        q
    });
    // With land, the network's own miss is reported next to the landed one.
    let keyframe = (r.html.is_some() || r.gif.is_some()).then(|| request.target.slice(to.frame, to.frame + 1));
    let network_miss = corrections
        .land
        .then(|| {
            let mut q = request.clone();
            q.corrections.land = false;
            generate(&model, q)
        })
        .transpose()?
        .map(|g| g.target_error_cm);
    let done = generate(&model, request)?;
    let plain = plain_request.map(|q| generate(&model, q)).transpose()?;

    let bvh_text = bvh::to_string(&done.clip);
    let png_bytes = match &r.png {
        Some(_) => {
            let mut rows: Vec<(String, &Clip)> = Vec::new();
            if let Some(p) = &plain {
                rows.push(("unedited".into(), &p.clip));
            }
            rows.push((if edited { edit_label(&edits, &swaps) } else { "in-between".into() }, &done.clip));
            let title = format!(
                "{} -> {}, {frames} frames ({})",
                clip_name(&from.path),
                clip_name(&to.path),
                model.manifest().name
            );
            Some(sheet_png(&model, &rows, &title, frames)?)
        }
        None => None,
    };
    let mut files: Vec<(&Path, &[u8])> = vec![(&r.output, bvh_text.as_bytes())];
    if let (Some(p), Some(b)) = (&r.png, &png_bytes) {
        files.push((p, b));
    }
    let (html, gif) = match &keyframe {
        Some(key) => {
            let mut shown = Vec::new();
            if let Some(p) = &plain {
                shown.push(("unedited".to_string(), &p.clip, p.target_error_cm));
            }
            let label = if edited { edit_label(&edits, &swaps) } else { "in-between".into() };
            shown.push((label, &done.clip, done.target_error_cm));
            let title = format!("{} -> {}, {frames} frames", clip_name(&from.path), clip_name(&to.path));
            let scene =
                super::view::transition_scene(&title, model.profile(), &shown, model.context_frames(), (key, 0))?;
            (r.html.as_ref().map(|_| scene.to_html()), r.gif.as_ref().map(|_| super::view::gif_bytes(&scene)))
        }
        None => (None, None),
    };
    if let (Some(p), Some(b)) = (&r.html, &html) {
        files.push((p, b.as_bytes()));
    }
    if let (Some(p), Some(b)) = (&r.gif, &gif) {
        files.push((p, b));
    }
    write_all_or_nothing(&files)?;

    let ctx = model.context_frames();
    if r.json {
        let summary = json!({
            "output": r.output.display().to_string(),
            "png": r.png.as_ref().map(|p| p.display().to_string()),
            "html": r.html.as_ref().map(|p| p.display().to_string()),
            "gif": r.gif.as_ref().map(|p| p.display().to_string()),
            "frames_written": done.clip.frames(),
            "context_frames": ctx,
            "generated_frames": frames,
            "fps": done.clip.fps(),
            "target_error_cm": done.target_error_cm,
            "seed": seed,
            "corrections": corrections.names(),
            "network_target_error_cm": network_miss,
            "edit_mode": if r.coupled { "coupled" } else { "isolated" },
            "model": model.manifest().name,
            "edits": edits.iter().map(|e| json!({
                "part": e.part, "amp": e.amp.unwrap_or(1.0), "freq": e.freq.unwrap_or(1.0)
            })).collect::<Vec<_>>(),
            "swaps": swaps.iter().map(|s| json!({ "part": s.part, "from": s.path.display().to_string() })).collect::<Vec<_>>(),
        });
        return print_out(&(serde_json::to_string_pretty(&summary)? + "\n"));
    }
    let mut text = format!(
        "wrote {} ({ctx} context + {frames} generated frames at {:.0} fps); the last frame is {:.2} cm from the target (mean over joints)\n",
        r.output.display(),
        done.clip.fps(),
        done.target_error_cm
    );
    if let Some(miss) = network_miss {
        text += &format!(
            "landed: the frames were warped onto the target; the network's own last frame was {miss:.2} cm from it\n"
        );
    }
    if let Some(p) = &r.png {
        text +=
            &format!("wrote {} (contact sheet{})\n", p.display(), if edited { ": unedited above edited" } else { "" });
    }
    for p in r.html.iter().chain(&r.gif) {
        text += &format!("wrote {} (3D view{})\n", p.display(), if edited { ": unedited beside edited" } else { "" });
    }
    if edited {
        text += &format!("edits: {}\n", edit_label(&edits, &swaps));
    }
    print_out(&text)
}

/// Longest `--frames` (the model was trained on 20 to 40; its time-to-arrival code saturates at 45).
pub const MAX_FRAMES: usize = 1000;

/// `--model DIR`, or the shipped bundle; one line saying what to do when it is missing.
pub fn load_model(dir: Option<&Path>) -> anyhow::Result<Model> {
    let (dir, shipped) = match dir {
        Some(d) => (d.to_path_buf(), false),
        None => (assets().join("models").join(DEFAULT_BUNDLE), true),
    };
    if shipped && !dir.join(phasewise::api::bundle::MANIFEST_FILE).is_file() {
        bail!(
            "the shipped model {} is missing; pass --model DIR (a bundle written by `phasewise bundle`), or restore assets/models from the repository",
            dir.display()
        );
    }
    Ok(Model::load(&dir)?)
}

/// `S.bvh` or `S.bvh:START` (the first of the style frames).
pub fn parse_style(s: &str) -> (PathBuf, usize) {
    match s.rsplit_once(':') {
        Some((file, start)) if !file.is_empty() && start.parse::<usize>().is_ok() => {
            (PathBuf::from(file), start.parse().unwrap_or(0))
        }
        _ => (PathBuf::from(s), 0),
    }
}

fn to_edits(specs: &[PartEditSpec]) -> Edits {
    let mut e = Edits::none();
    for s in specs {
        e = e.amplitude(&s.part, s.amp.unwrap_or(1.0)).frequency(&s.part, s.freq.unwrap_or(1.0));
    }
    e
}

/// "arms amp x2.5 freq x2, rest swapped from wave.bvh".
pub fn edit_label(edits: &[PartEditSpec], swaps: &[SwapSpec]) -> String {
    let mut parts: Vec<String> = edits
        .iter()
        .map(|e| {
            let mut s = e.part.clone();
            if let Some(a) = e.amp {
                s += &format!(" amp x{a}");
            }
            if let Some(f) = e.freq {
                s += &format!(" freq x{f}");
            }
            s
        })
        .collect();
    parts.extend(swaps.iter().map(|s| format!("{} from {}", s.part, clip_name(&s.path))));
    parts.join(", ")
}

fn clip_name(p: &Path) -> String {
    p.file_stem().map_or_else(|| p.display().to_string(), |s| s.to_string_lossy().into_owned())
}

/// A generated transition as a clip (context frames, then the generated ones) and how far its last frame is
/// from the target keyframe.
pub struct Generated {
    pub clip: Clip,
    pub target_error_cm: f64,
}

/// The whole transition of `request`, with its corrections (landing included: [`Transition::run`]).
pub fn generate(model: &Model, request: Request) -> anyhow::Result<Generated> {
    let mut t = Transition::start(model, request)?;
    let frames = t.run();
    let last = frames.last().context("the transition produced no frame")?;
    let target_error_cm = t.target_error_cm(last)?;
    Ok(Generated { clip: t.to_clip(&frames, true)?, target_error_cm })
}

/// A contact sheet of `rows` (each a clip of context + `frames` generated frames), every 5th frame, body parts
/// coloured by the model's part scheme, context tinted and the target outlined.
pub fn sheet_png(model: &Model, rows: &[(String, &Clip)], title: &str, frames: usize) -> anyhow::Result<Vec<u8>> {
    let first = rows.first().context("a contact sheet needs a row")?.1;
    let bound = model.profile().check(&first.skeleton)?;
    let ctx = model.context_frames();
    let pos: Vec<Vec<[f64; 3]>> = rows.iter().map(|(_, c)| points(&kinematics::forward_all(c).1)).collect();
    let parents: Vec<Option<usize>> = first.skeleton.joints.iter().map(|j| j.parent).collect();
    let mut opts = SheetOptions::new(parents);
    opts.colors = part_colors(&part_of_joint(bound.parts(model.manifest().parts).unwrap_or(&[]), first.joints()));
    opts.hidden = bound.static_joints.clone();
    opts.root = bound.root;
    opts.title = title.to_string();
    opts.view = View::Front;
    let sheet: Vec<SheetRow> = rows
        .iter()
        .zip(&pos)
        .map(|((label, _), p)| SheetRow::new(label.clone(), p).with_transition(ctx, ctx + frames - 1))
        .collect();
    Ok(contact_sheet(&sheet, &opts).to_png_bytes())
}

/// One body part's edit as given on the command line.
#[derive(Clone, Debug, PartialEq)]
pub struct PartEditSpec {
    pub part: String,
    pub amp: Option<f32>,
    pub freq: Option<f32>,
}

/// A scale factor: a finite number in `[0, MAX_SCALE]`.
pub fn parse_scale(flag: Flag, part: &str, s: &str) -> anyhow::Result<f32> {
    let v: f32 = s.trim().parse().map_err(|_| {
        anyhow::anyhow!(
            "{} {s} (part {part}): not a number; pass a scale such as 0.5 or 2.5 (1 = unchanged)",
            flag.name()
        )
    })?;
    if !(v.is_finite() && (0.0..=MAX_SCALE).contains(&v)) {
        bail!(
            "{} {s} (part {part}): the scale must be a finite number from 0 to {MAX_SCALE} (1 = unchanged)",
            flag.name()
        );
    }
    Ok(v)
}

/// Groups `--part NAME --amp X --freq Y` in command-line order: each --amp/--freq belongs to the --part before
/// it. Refuses an --amp/--freq before any --part, a value given twice for one part, a part named twice, and a
/// --part with neither value.
pub fn group_edits(ordered: &[(usize, Flag, String)]) -> anyhow::Result<Vec<PartEditSpec>> {
    let mut out: Vec<PartEditSpec> = Vec::new();
    for (_, flag, value) in ordered {
        match flag {
            Flag::Part => {
                let name = value.trim();
                if name.is_empty() {
                    bail!("--part needs a body-part name; `phasewise parts` lists them");
                }
                if out.iter().any(|e| e.part == name) {
                    bail!("--part {name} is given twice; give each part once, with its --amp and --freq after it");
                }
                out.push(PartEditSpec { part: name.to_string(), amp: None, freq: None });
            }
            Flag::Amp | Flag::Freq => {
                let Some(cur) = out.last_mut() else {
                    bail!(
                        "{} {value} comes before any --part; write --part NAME {} {value} (`phasewise parts` lists the names)",
                        flag.name(),
                        flag.name()
                    );
                };
                let v = parse_scale(*flag, &cur.part, value)?;
                let slot = if *flag == Flag::Amp { &mut cur.amp } else { &mut cur.freq };
                if slot.is_some() {
                    bail!("{} is given twice for part {}; give it once", flag.name(), cur.part);
                }
                *slot = Some(v);
            }
        }
    }
    if let Some(e) = out.iter().find(|e| e.amp.is_none() && e.freq.is_none()) {
        bail!("--part {} has no --amp or --freq after it; add one (e.g. --part {} --amp 2.5)", e.part, e.part);
    }
    Ok(out)
}

/// `--swap PART=T.bvh[:START]`.
#[derive(Clone, Debug, PartialEq)]
pub struct SwapSpec {
    pub part: String,
    pub path: PathBuf,
    /// First of the 120 frames read from T.
    pub start: usize,
}

pub fn parse_swap(s: &str) -> anyhow::Result<SwapSpec> {
    let Some((part, file)) = s.split_once('=') else {
        bail!("--swap {s}: expected PART=FILE.bvh (or PART=FILE.bvh:START), e.g. --swap arms=wave.bvh (`phasewise parts` lists the parts)");
    };
    let (part, file) = (part.trim(), file.trim());
    if part.is_empty() || file.is_empty() {
        bail!("--swap {s}: both the part and the file are needed, as PART=FILE.bvh, e.g. --swap arms=wave.bvh");
    }
    let (path, start) = parse_style(file);
    Ok(SwapSpec { part: part.to_string(), path, start })
}

/// `--corrections LIST` (default `Corrections::default()`), plus one name per alias switch, and
/// `--steer-max-cm`, which needs steering.
pub fn parse_corrections(r: &RawArgs) -> anyhow::Result<Corrections> {
    let mut c = match &r.corrections {
        Some(list) => Corrections::parse(list).map_err(|e| anyhow::anyhow!("--corrections: {e}"))?,
        None => Corrections::default(),
    };
    c.land |= r.land;
    c.foot_lock |= r.foot_lock;
    c.pelvis_from_spine |= r.pelvis_from_spine;
    if r.track && c.tracking.is_none() {
        c.tracking = Some(Tracking::default());
    }
    if r.steer && c.steering.is_none() {
        c.steering = Some(Steering::default());
    }
    if let Some(cm) = r.steer_max_cm {
        let Some(st) = &mut c.steering else {
            bail!("--steer-max-cm {cm} needs steering; add steer to --corrections (e.g. --corrections steer)");
        };
        st.max_cm_per_frame = cm;
    }
    Ok(c)
}

/// `--frames N`: a whole number from 1 to `max`.
pub fn parse_frames(s: &str, max: usize) -> anyhow::Result<usize> {
    match s.trim().parse::<usize>() {
        Ok(0) => bail!("--frames 0: the transition needs at least 1 frame (the last lands on the target)"),
        Ok(n) if n <= max => Ok(n),
        Ok(n) => bail!("--frames {n}: at most {max} frames; the model was trained on transitions of 20 to 40"),
        Err(_) => bail!("--frames {s}: not a whole number of frames; pass e.g. --frames 30"),
    }
}

/// `--seed K`: a whole number from 0 to 2^64 - 1.
pub fn parse_seed(s: &str) -> anyhow::Result<u64> {
    s.trim()
        .parse::<u64>()
        .map_err(|_| anyhow::anyhow!("--seed {s}: not a whole number from 0 to 2^64-1; pass e.g. --seed 7"))
}

#[cfg(test)]
mod tests {
    use super::super::common::ClipFrame;
    use super::*;

    fn ordered(flags: &[(Flag, &str)]) -> Vec<(usize, Flag, String)> {
        flags.iter().enumerate().map(|(i, (f, v))| (2 * i + 1, *f, v.to_string())).collect()
    }

    #[test]
    fn clip_frame_splits_at_the_last_colon() {
        assert_eq!(parse_clip_frame("--from", "a.bvh:12").unwrap(), ClipFrame { path: "a.bvh".into(), frame: 12 });
        assert_eq!(
            parse_clip_frame("--to", "C:/x/b.bvh:0").unwrap(),
            ClipFrame { path: "C:/x/b.bvh".into(), frame: 0 }
        );
        for bad in ["a.bvh", "a.bvh:", "a.bvh:-1", "a.bvh:1.5", ":3", "a.bvh:x"] {
            let e = parse_clip_frame("--from", bad).unwrap_err().to_string();
            assert!(e.contains("--from") && e.contains("FILE.bvh:FRAME") || e.contains("frame number"), "{bad}: {e}");
        }
    }

    #[test]
    fn amp_and_freq_belong_to_the_part_before_them() {
        let g = group_edits(&ordered(&[
            (Flag::Part, "rest"),
            (Flag::Amp, "2.5"),
            (Flag::Part, "arms"),
            (Flag::Freq, "2"),
            (Flag::Amp, "0.5"),
        ]))
        .unwrap();
        assert_eq!(
            g,
            vec![
                PartEditSpec { part: "rest".into(), amp: Some(2.5), freq: None },
                PartEditSpec { part: "arms".into(), amp: Some(0.5), freq: Some(2.0) },
            ]
        );
        assert!(group_edits(&[]).unwrap().is_empty());
    }

    #[test]
    fn edit_mistakes_are_refused_with_what_to_do() {
        let cases: &[(&[(Flag, &str)], &str)] = &[
            (&[(Flag::Amp, "2")], "before any --part"),
            (&[(Flag::Part, "arms")], "no --amp or --freq"),
            (&[(Flag::Part, "arms"), (Flag::Amp, "2"), (Flag::Amp, "3")], "given twice"),
            (&[(Flag::Part, "arms"), (Flag::Amp, "2"), (Flag::Part, "arms"), (Flag::Freq, "2")], "given twice"),
            (&[(Flag::Part, "arms"), (Flag::Amp, "nan")], "finite"),
            (&[(Flag::Part, "arms"), (Flag::Amp, "inf")], "finite"),
            (&[(Flag::Part, "arms"), (Flag::Freq, "-1")], "from 0 to"),
            (&[(Flag::Part, "arms"), (Flag::Freq, "11")], "from 0 to"),
            (&[(Flag::Part, "arms"), (Flag::Amp, "two")], "not a number"),
        ];
        for (flags, want) in cases {
            let e = group_edits(&ordered(flags)).unwrap_err().to_string();
            assert!(e.contains(want), "{flags:?}: {e}");
        }
    }

    #[test]
    fn frames_seed_and_swap_parse_or_say_why_not() {
        assert_eq!(parse_frames("30", 100).unwrap(), 30);
        assert!(parse_frames("0", 100).unwrap_err().to_string().contains("at least 1"));
        assert!(parse_frames("101", 100).unwrap_err().to_string().contains("at most 100"));
        assert!(parse_frames("-3", 100).unwrap_err().to_string().contains("whole number"));
        assert_eq!(parse_seed("7").unwrap(), 7);
        assert!(parse_seed("-1").is_err());
        assert_eq!(parse_swap("arms=w.bvh").unwrap(), SwapSpec { part: "arms".into(), path: "w.bvh".into(), start: 0 });
        assert_eq!(
            parse_swap("arms=w.bvh:30").unwrap(),
            SwapSpec { part: "arms".into(), path: "w.bvh".into(), start: 30 }
        );
        assert_eq!(parse_style("C:/s.bvh"), (PathBuf::from("C:/s.bvh"), 0));
        assert_eq!(parse_style("s.bvh:7"), (PathBuf::from("s.bvh"), 7));
        assert!(parse_swap("arms").is_err() && parse_swap("=w.bvh").is_err() && parse_swap("arms=").is_err());
    }

    #[test]
    fn a_failed_second_write_puts_the_first_file_back() {
        let d = std::env::temp_dir().join(format!("phasewise-infill-aon-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let (a, b) = (d.join("a.bvh"), d.join("no-such-folder").join("b.png"));
        // A new file is removed again.
        assert!(write_all_or_nothing(&[(&a, b"new"), (&b, b"png")]).is_err());
        assert!(!a.exists());
        // An existing file gets its old bytes back.
        std::fs::write(&a, b"old").unwrap();
        assert!(write_all_or_nothing(&[(&a, b"new"), (&b, b"png")]).is_err());
        assert_eq!(std::fs::read(&a).unwrap(), b"old");
        let names: Vec<_> = std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1, "no temporary left behind: {names:?}");
        std::fs::remove_dir_all(&d).ok();
    }
}
