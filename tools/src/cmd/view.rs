//! `phasewise view`: see the motion. Writes one self-contained HTML page that plays BVH clips in 3D (and,
//! with `--gif`, an animated GIF of them), so a transition can be judged by eye in any browser, offline.
//!
//! ```text
//! phasewise view A.bvh [B.bvh ...] -o view.html [--target T.bvh:FRAME] [--context N] [--labels a,b]
//!                [--gif view.gif] [--profile NAME|FILE] [--title TEXT]
//! ```
//!
//! - The clips are drawn in palette order, side by side or overlaid (a toggle on the page), each labelled
//!   (`--labels`, one per clip; default: the file names). Clips of another frame rate are resampled to the
//!   first clip's. A shorter clip holds its last pose.
//! - `--context N`: the first N frames of every clip are context, the rest generated; the page's timeline is
//!   coloured by segment. `--target T.bvh:FRAME`: the target keyframe, drawn as a ghost at its place; at the
//!   last frame the page gives each clip's distance to it (mean over joints, cm).
//! - Joint positions come from the project's forward kinematics on the file as the guarded reader loads it.
//!   Up axis and units come from the profile the skeleton fits (`--profile`, else the built-in one that fits,
//!   else Y up and cm, or metres for a figure under 5 units tall); a profile's static joints are not drawn.
//!
//! The page and picture builders are `phasewise::plot::viewer`; `demo` and `infill --html/--gif` use
//! [`transition_scene`] and [`gif_bytes`] from here. Every mistake is one `error: ...` line and nothing is
//! written.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use phasewise::motion::{bvh, kinematics, profile, Clip, Profile};
use phasewise::plot::viewer::{GifOptions, Scene, ViewClip, WorldFrame};

use super::common::{check_output, parse_clip_frame, write_all_or_nothing};
use super::inspect::print_out;

/// Most clips on one page (the palette has 8 colours).
pub const MAX_CLIPS: usize = 8;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The BVH clips to show (up to 8).
    #[arg(value_name = "A.bvh", required = true)]
    pub clips: Vec<PathBuf>,
    /// The HTML page to write.
    #[arg(short, long, value_name = "view.html")]
    pub output: Option<PathBuf>,
    /// The target keyframe, frame FRAME of T.bvh (counted from 0), drawn as a ghost at its place.
    #[arg(long, value_name = "T.bvh:FRAME")]
    pub target: Option<String>,
    /// The first N frames of every clip are context, the rest generated (0: no segments).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub context: usize,
    /// Labels of the clips, comma-separated, one per clip (default: the file names).
    #[arg(long, value_name = "a,b")]
    pub labels: Option<String>,
    /// Also write an animated GIF (a three-quarter view, the clips side by side).
    #[arg(long, value_name = "view.gif")]
    pub gif: Option<PathBuf>,
    /// Skeleton profile for the up axis, units and hidden joints (a built-in name or a .toml/.json file);
    /// default: the built-in one that fits.
    #[arg(long, value_name = "NAME|FILE")]
    pub profile: Option<String>,
    /// The page's title (default: the clips' names).
    #[arg(long)]
    pub title: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // The command line first, then the files, then the work; nothing is written until all of it succeeded.
    if args.output.is_none() && args.gif.is_none() {
        bail!("nothing to write; pass -o view.html (the page) and/or --gif view.gif (the picture)");
    }
    if args.clips.len() > MAX_CLIPS {
        bail!("{} clips given; at most {MAX_CLIPS} fit one page, so split them over several", args.clips.len());
    }
    let labels: Vec<String> = match &args.labels {
        Some(l) => {
            let v: Vec<String> = l.split(',').map(|s| s.trim().to_string()).collect();
            if v.len() != args.clips.len() {
                bail!(
                    "--labels {l}: {} labels for {} clips; give one label per clip, comma-separated (e.g. --labels {})",
                    v.len(),
                    args.clips.len(),
                    (1..=args.clips.len()).map(|i| format!("clip{i}")).collect::<Vec<_>>().join(",")
                );
            }
            v
        }
        None => args.clips.iter().map(|p| clip_name(p)).collect(),
    };
    let target = args.target.as_deref().map(|t| parse_clip_frame("--target", t)).transpose()?;
    let mut inputs: Vec<&Path> = args.clips.iter().map(PathBuf::as_path).collect();
    if let Some(t) = &target {
        inputs.push(&t.path);
    }
    if let Some(o) = &args.output {
        check_output("-o", o, &inputs)?;
        inputs.push(o);
    }
    if let Some(g) = &args.gif {
        check_output("--gif", g, &inputs)?;
    }
    let wanted =
        args.profile.as_deref().map(|p| profile::resolve(p).with_context(|| format!("--profile {p}"))).transpose()?;

    let mut clips = Vec::new();
    for p in &args.clips {
        clips.push(bvh::load(p)?);
    }
    let fps = clips[0].fps();
    for c in clips.iter_mut().skip(1) {
        if (c.fps() - fps).abs() > 1e-6 * fps {
            *c = kinematics::resample(c, fps);
        }
    }
    let shortest = clips.iter().map(Clip::frames).min().unwrap_or(0);
    if args.context > shortest {
        bail!(
            "--context {}: the shortest clip has {shortest} frames; pass at most {shortest} (0 for no context)",
            args.context
        );
    }
    let keyframe = match &target {
        Some(t) => {
            let clip = bvh::load(&t.path)?;
            if t.frame >= clip.frames() {
                bail!(
                    "--target {}:{}: {} has {} frames (0 to {}); pick a frame in that range",
                    t.path.display(),
                    t.frame,
                    t.path.display(),
                    clip.frames(),
                    clip.frames().saturating_sub(1)
                );
            }
            Some((clip, t.frame))
        }
        None => None,
    };

    let frame_of = |c: &Clip| -> anyhow::Result<(WorldFrame, Vec<usize>)> {
        let prof = match &wanted {
            Some(p) => {
                let bound = p.check(&c.skeleton).with_context(|| {
                    format!("{} does not fit --profile {} (`phasewise inspect` says which one it fits)", c.name, p.name)
                })?;
                Some((p.clone(), bound.static_joints))
            }
            None => profile::detect(&c.skeleton).map(|p| {
                let hidden = p.check(&c.skeleton).map(|b| b.static_joints).unwrap_or_default();
                (p, hidden)
            }),
        };
        Ok(match prof {
            Some((p, hidden)) => (WorldFrame::of_profile(&p), hidden),
            None => (WorldFrame::guess(c), Vec::new()),
        })
    };
    let mut view_clips = Vec::new();
    for (c, label) in clips.iter().zip(&labels) {
        let (world, hidden) = frame_of(c)?;
        view_clips.push(ViewClip::from_clip(label.clone(), c, world).with_hidden(&hidden));
    }
    let key = match &keyframe {
        Some((clip, f)) => {
            let (world, hidden) = frame_of(clip)?;
            let label =
                format!("keyframe ({}:{f})", clip_name(&target.as_ref().map(|t| t.path.clone()).unwrap_or_default()));
            Some(ViewClip::from_frame(label, clip, *f, world).with_hidden(&hidden))
        }
        None => None,
    };
    let title = args.title.clone().unwrap_or_else(|| labels.join(" | "));
    let scene = Scene { title, fps, clips: view_clips, context: args.context, keyframe: key };

    let html = args.output.as_ref().map(|_| scene.to_html());
    let gif = args.gif.as_ref().map(|_| gif_bytes(&scene));
    let mut files: Vec<(&Path, &[u8])> = Vec::new();
    if let (Some(p), Some(b)) = (&args.output, &html) {
        files.push((p, b.as_bytes()));
    }
    if let (Some(p), Some(b)) = (&args.gif, &gif) {
        files.push((p, b));
    }
    write_all_or_nothing(&files)?;
    let mut text = String::new();
    for (p, b) in &files {
        text += &format!("wrote {} ({} bytes)\n", p.display(), b.len());
    }
    text += &format!(
        "{} clip(s), {} frames at {fps:.0} fps{}{}\n",
        scene.clips.len(),
        scene.frame_count(),
        if args.context > 0 { format!(", {} context frames", args.context) } else { String::new() },
        if scene.keyframe.is_some() { ", target keyframe shown" } else { "" }
    );
    print_out(&text)
}

fn clip_name(p: &Path) -> String {
    p.file_stem().map_or_else(|| p.display().to_string(), |s| s.to_string_lossy().into_owned())
}

/// The viewer's scene of in-betweened transitions on a model's profile: each clip (label, clip, the API's own
/// distance of its last frame to the target) with `context` context frames, and frame `target.1` of clip
/// `target.0` as the keyframe.
pub fn transition_scene(
    title: &str, profile: &Profile, clips: &[(String, &Clip, f64)], context: usize, target: (&Clip, usize),
) -> anyhow::Result<Scene> {
    let world = WorldFrame::of_profile(profile);
    let mut view_clips = Vec::new();
    for (label, clip, miss) in clips {
        let hidden = profile.check(&clip.skeleton)?.static_joints;
        let mut v = ViewClip::from_clip(label.clone(), clip, world).with_hidden(&hidden);
        v.keyframe_distance_cm = Some(*miss);
        view_clips.push(v);
    }
    let hidden = profile.check(&target.0.skeleton)?.static_joints;
    let key = ViewClip::from_frame("target keyframe", target.0, target.1, world).with_hidden(&hidden);
    let fps = clips.first().map_or(30.0, |c| c.1.fps());
    Ok(Scene { title: title.to_string(), fps, clips: view_clips, context, keyframe: Some(key) })
}

/// Largest GIF size `gif_bytes` aims for; a longer scene skips frames to stay under it.
pub const GIF_BUDGET_BYTES: usize = 2 * 1024 * 1024;

/// Most frames a GIF holds; longer scenes show every 2nd, 3rd, ... frame.
pub const MAX_GIF_FRAMES: usize = 240;

/// The scene's GIF at the default size: every frame, or every 2nd, 3rd, ... when that is needed to stay
/// under [`GIF_BUDGET_BYTES`] (a long clip would otherwise make a picture too big to show).
pub fn gif_bytes(scene: &Scene) -> Vec<u8> {
    let mut opts = GifOptions { step: scene.frame_count().div_ceil(MAX_GIF_FRAMES).max(1), ..GifOptions::default() };
    // The first try's size per frame predicts the step needed, so at most two encodings are made.
    let bytes = scene.to_gif(&opts);
    if bytes.len() <= GIF_BUDGET_BYTES {
        return bytes;
    }
    opts.step *= bytes.len().div_ceil(GIF_BUDGET_BYTES * 9 / 10).max(2);
    scene.to_gif(&opts)
}
