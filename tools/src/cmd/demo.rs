//! `phasewise demo`: the main job on the shipped model and clips, in seconds, with no arguments.
//!
//! Ten context frames of a walk, then N generated frames (default 30) that end on a keyframe of a run, in the
//! style of another walk, by the shipped bundle `assets/models/phasewise-2part`, reading nothing of the walk
//! after its last context frame. Writes, in `out/demo/`:
//!
//! - `inbetween.bvh`: the transition as the network alone makes it (`Corrections::none`),
//! - `edited.bvh`: the same transition with one body part edited ([`EDIT_PART`] amplitude x[`EDIT_AMP`]),
//! - `inbetween.png`: a contact sheet, the unedited transition above the edited one,
//! - `edit.png`: what the edit changes over the transition (the plot of `plot::edits`),
//! - `landed.bvh`: the unedited transition with the default corrections (`Corrections::default`: the root
//!   held near the line to the keyframe, then the landing warp of `api::landing`): its last frame is the
//!   run's keyframe exactly, where the network's own ends some cm away,
//! - `view.html`: a page that plays the unedited, edited and landed transitions side by side in 3D, the
//!   target keyframe as a ghost (`phasewise view`); `--gif PATH` adds the same as an animated GIF.
//!
//! If the shipped bundle is missing (a partial checkout), it says so and falls back to the **interpolation
//! baseline** (root translation lerped, local rotations slerped from the last context frame to the target),
//! writing `inbetween.bvh`, `inbetween.png` and `view.html` only, so the user path (BVH loading, profile binding, the
//! transition layout, BVH export on the source skeleton, the contact sheet) still runs.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use phasewise::api::{Corrections, Edits, Model, Request};
use phasewise::motion::{bvh, kinematics, profile, Clip};
use phasewise::plot::edits::{edit_chart, edit_figure, Curve, Landmarks, Measures, Quantity};
use phasewise::plot::skeleton::{contact_sheet, part_colors, part_of_joint, points, SheetOptions, SheetRow, View};

use super::common::{assets, check_output, write_all_or_nothing, DEFAULT_BUNDLE};
use super::infill::{generate, sheet_png};
use super::inspect::print_out;
use super::view::{gif_bytes, transition_scene};

/// Context frames of the interpolation baseline (the model's own count is in its bundle: 10 too).
const CONTEXT: usize = 10;
/// The shipped clips the demo reads, and the frames it joins: the context ends at frame 100 of the walk, the
/// target is frame 60 of the run, its hips 2.8 m ahead of the walk's at frame 100. Over the 30 frames that is
/// 9.3 cm a frame on average, what speeding up from the walk's 4.3 to the run's 13 cm a frame covers, so the
/// target is consistent with its own running velocity (frame 48, 1.2 m ahead, asks for a run pose and speed
/// at a walker's distance; the shipped model overshoots it by 1 m).
const FROM: (&str, usize) = ("dataset-2_walk_normal_013.bvh", 100);
/// The style clip: another take of a normal walk, so that nothing of the context's own take after its context
/// frame is read, not even as style (the context clip is also cut at its context frame).
const STYLE: &str = "dataset-1_walk_normal_001.bvh";
const TO: (&str, usize) = ("dataset-2_run_normal_001.bvh", 60);
/// The demo's edit: the arms' phase amplitude x2.5 (the paper's Flapping example, Fig. 4 (f)).
pub const EDIT_PART: &str = "arms";
pub const EDIT_AMP: f32 = 2.5;

#[derive(clap::Args)]
pub struct Args {
    /// Folder for the outputs (created if missing).
    #[arg(short, long, default_value = "out/demo")]
    out: PathBuf,
    /// Frames to generate; the last one lands on the target keyframe.
    #[arg(long, default_value_t = 30)]
    frames: usize,
    /// Model bundle directory; default: the shipped assets/models/phasewise-2part.
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,
    /// Also write an animated GIF of the transitions (a three-quarter view, as the page shows them).
    #[arg(long, value_name = "demo.gif")]
    gif: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (dir, explicit) = match &args.model {
        Some(d) => (d.clone(), true),
        None => (assets().join("models").join(DEFAULT_BUNDLE), false),
    };
    run_with(&args, &dir, explicit).map(|_| ())
}

/// What one demo run wrote (for the tests).
#[derive(Debug)]
pub struct Written {
    pub files: Vec<PathBuf>,
    /// Mean distance (cm) of the last generated frame to the target keyframe, unedited and edited (`None` for
    /// the baseline, which lands on the target exactly). Printed by the run; read here by the tests.
    #[cfg_attr(not(test), allow(dead_code))]
    pub target_error_cm: Option<(f64, f64)>,
    /// What was made, printed before the file list.
    pub summary: String,
}

fn run_with(args: &Args, model_dir: &Path, explicit: bool) -> anyhow::Result<Written> {
    if args.frames == 0 || args.frames > 1000 {
        bail!("--frames must be between 1 and 1000 (got {})", args.frames);
    }
    let clips = assets().join("clips");
    let missing = "the shipped sample clips are missing; run from a complete clone of the repository";
    let from = bvh::load(&clips.join(FROM.0)).context(missing)?;
    let to = bvh::load(&clips.join(TO.0)).context(missing)?;
    let style = bvh::load(&clips.join(STYLE)).context(missing)?;
    if FROM.1 + 1 < CONTEXT || FROM.1 >= from.frames() || TO.1 >= to.frames() {
        bail!("the shipped sample clips are shorter than the demo expects; restore assets/clips from the repository");
    }
    let have_model = model_dir.join(phasewise::api::bundle::MANIFEST_FILE).is_file();
    if !have_model && explicit {
        bail!("{} is not a model bundle (no model.toml in it); pass a bundle directory, or leave out --model for the shipped one", model_dir.display());
    }
    if let Some(g) = args.gif.as_deref().filter(|g| g.parent() != Some(args.out.as_path())) {
        check_output("--gif", g, &[])?;
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create the output folder {}", args.out.display()))?;
    let (written, mut text) = if have_model {
        (with_model(args, &Model::load(model_dir)?, from, to, style)?, String::new())
    } else {
        let note = format!(
            "note: the shipped model {} is missing, so these frames come from the interpolation baseline\n",
            model_dir.display()
        );
        (baseline(args, &from, &to)?, note)
    };
    text += &written.summary;
    for f in &written.files {
        text += &format!("wrote {}\n", f.display());
    }
    print_out(&text)?;
    Ok(written)
}

fn with_model(args: &Args, model: &Model, from: Clip, to: Clip, style: Clip) -> anyhow::Result<Written> {
    let n = args.frames;
    let keyframe = to.clone();
    // The context clip ends at its context frame: what a user in an engine has. The first two files are
    // the network alone (the paper's method, so the edit shows as the network makes it); `landed.bvh` has
    // the default corrections, what `infill` and the API give.
    let defaults = Request::new(from.slice(0, FROM.1 + 1), FROM.1, to, TO.1, n, style);
    let request = Request { corrections: Corrections::none(), ..defaults.clone() };
    let mut edited_request = request.clone();
    edited_request.edits = Edits::none().amplitude(EDIT_PART, EDIT_AMP);
    let landed_request = defaults;
    let landed = generate(model, landed_request)?;
    let plain = generate(model, request)?;
    let edited = generate(model, edited_request)?;
    let label = format!("{EDIT_PART} amp x{EDIT_AMP}");

    let title = format!("walk -> run, {n} frames, style another walk ({})", model.manifest().name);
    let sheet = sheet_png(model, &[("unedited".into(), &plain.clip), (label.clone(), &edited.clip)], &title, n)?;
    let lm = Landmarks::from_profile(model.profile(), &plain.clip.skeleton).map_err(anyhow::Error::msg)?;
    let measure = |c: &Clip| Measures::of(&points(&kinematics::forward_all(c).1), c.joints(), &lm);
    let (mp, me) = (measure(&plain.clip), measure(&edited.clip));
    let ctx = model.context_frames();
    let curves = [Curve { label: "unedited", measures: &mp }, Curve { label: &label, measures: &me }];
    let charts = [Quantity::HandHeight, Quantity::HandDistance, Quantity::LegLift]
        .map(|q| edit_chart(q.title(), q, &curves, ctx, ctx + n - 1))
        .to_vec();
    let chart = edit_figure(&format!("what {label} changes over the transition"), charts).render().to_png_bytes();

    let shown = [
        ("unedited".to_string(), &plain.clip, plain.target_error_cm),
        (label.clone(), &edited.clip, edited.target_error_cm),
        ("landed".to_string(), &landed.clip, landed.target_error_cm),
    ];
    let scene = transition_scene(&title, model.profile(), &shown, ctx, (&keyframe, TO.1))?;

    let out = &args.out;
    let mut paths = vec![
        out.join("inbetween.bvh"),
        out.join("edited.bvh"),
        out.join("inbetween.png"),
        out.join("edit.png"),
        out.join("landed.bvh"),
        out.join("view.html"),
    ];
    let (a, b, c) = (bvh::to_string(&plain.clip), bvh::to_string(&edited.clip), bvh::to_string(&landed.clip));
    let (html, gif) = (scene.to_html(), args.gif.as_ref().map(|_| gif_bytes(&scene)));
    paths.extend(args.gif.clone());
    let mut files: Vec<(&Path, &[u8])> = vec![
        (&paths[0], a.as_bytes()),
        (&paths[1], b.as_bytes()),
        (&paths[2], &sheet),
        (&paths[3], &chart),
        (&paths[4], c.as_bytes()),
        (&paths[5], html.as_bytes()),
    ];
    if let Some(g) = &gif {
        files.push((&paths[6], g));
    }
    write_all_or_nothing(&files)?;
    let summary = format!(
        "walk -> run: {ctx} context + {n} generated frames at {:.0} fps; last frame {:.2} cm from the target \
         (edited: {:.2} cm; landed.bvh, with the default corrections: {:.2} cm), mean over joints\n",
        plain.clip.fps(),
        plain.target_error_cm,
        edited.target_error_cm,
        landed.target_error_cm
    );
    Ok(Written { files: paths, target_error_cm: Some((plain.target_error_cm, edited.target_error_cm)), summary })
}

fn baseline(args: &Args, from: &Clip, to: &Clip) -> anyhow::Result<Written> {
    let prof = profile::builtin("bandai").context("built-in profile `bandai` is missing")?;
    let bound = prof.check(&from.skeleton)?;
    prof.check(&to.skeleton)?;
    let context = from.slice(FROM.1 + 1 - CONTEXT, FROM.1 + 1);
    let out = interpolate(&context, to, TO.1, args.frames, bound.root);

    // The picture: every 5th frame of the transition, context tinted and the target outlined.
    let (_, pos) = kinematics::forward_all(&out);
    let pos = points(&pos);
    let parents: Vec<Option<usize>> = out.skeleton.joints.iter().map(|j| j.parent).collect();
    let mut opts = SheetOptions::new(parents);
    opts.colors = part_colors(&part_of_joint(bound.parts(5).unwrap_or(&[]), out.joints()));
    opts.hidden = bound.static_joints.clone();
    opts.root = bound.root;
    opts.title = format!("walk -> run, {} frames: interpolation baseline", args.frames);
    opts.view = View::Front;
    let rows = [SheetRow::new("interpolation", &pos).with_transition(CONTEXT, CONTEXT + args.frames - 1)];
    let sheet = contact_sheet(&rows, &opts).to_png_bytes();
    let shown = [("interpolation".to_string(), &out, 0.0)];
    let scene = transition_scene(&opts.title, &prof, &shown, CONTEXT, (to, TO.1))?;
    let (html, gif) = (scene.to_html(), args.gif.as_ref().map(|_| gif_bytes(&scene)));
    let mut paths = vec![args.out.join("inbetween.bvh"), args.out.join("inbetween.png"), args.out.join("view.html")];
    paths.extend(args.gif.clone());
    let text = bvh::to_string(&out);
    let mut files: Vec<(&Path, &[u8])> =
        vec![(&paths[0], text.as_bytes()), (&paths[1], &sheet), (&paths[2], html.as_bytes())];
    if let Some(g) = &gif {
        files.push((&paths[3], g));
    }
    write_all_or_nothing(&files)?;
    let summary = format!(
        "{CONTEXT} context + {} generated frames at {:.0} fps (interpolation baseline)\n",
        args.frames,
        out.fps()
    );
    Ok(Written { files: paths, target_error_cm: None, summary })
}

/// The context frames followed by `frames` frames that go linearly (root translation) and by slerp (local
/// rotations) from the last context frame to `target`'s frame `at`; the last generated frame is the target.
/// Joints other than the root (and its ancestors) keep the context's translations, so bone lengths stay
/// those of the context's skeleton.
fn interpolate(context: &Clip, target: &Clip, at: usize, frames: usize, root: usize) -> Clip {
    let j = context.joints();
    let last = context.frames() - 1;
    let mut moves_translation = vec![false; j];
    let mut k = Some(root);
    while let Some(i) = k {
        moves_translation[i] = true;
        k = context.skeleton.joints[i].parent;
    }
    let mut out = context.clone();
    for f in 1..=frames {
        let w = f as f64 / frames as f64;
        for i in 0..j {
            let (q0, q1) = (context.rotation(last, i), target.rotation(at, i));
            out.rotations.push(q0.slerp(&q1, w));
            let t0 = context.translation(last, i);
            let t = if moves_translation[i] { t0.lerp(&target.translation(at, i), w) } else { t0 };
            out.translations.push(t);
        }
    }
    out.name = format!("{}_to_{}", context.name, target.name);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("phasewise-demo-test-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// Without a bundle the demo says so and writes the baseline: context + generated frames at the source
    /// frame time, starting with the walk's context, its last frame the run's target frame.
    #[test]
    fn without_a_bundle_the_demo_falls_back_to_the_baseline_that_lands_on_the_target() {
        let out = temp("baseline");
        let args = Args { out: out.clone(), frames: 12, model: None, gif: None };
        let w = run_with(&args, &out.join("no-such-bundle"), false).unwrap();
        assert_eq!(w.files.len(), 3);
        assert!(w.target_error_cm.is_none());
        let got = bvh::load(&out.join("inbetween.bvh")).unwrap();
        let walk = bvh::load(&assets().join("clips").join(FROM.0)).unwrap();
        let runc = bvh::load(&assets().join("clips").join(TO.0)).unwrap();
        assert_eq!(got.frames(), CONTEXT + 12);
        assert!((got.frame_time - walk.frame_time).abs() < 1e-9);
        let hips = got.skeleton.index("Hips").unwrap();
        for j in 0..got.joints() {
            // BVH text keeps 6 decimals of degrees, so compare angles to ~1e-4 rad.
            assert!(got.rotation(0, j).angle_to(&walk.rotation(FROM.1 + 1 - CONTEXT, j)) < 1e-4, "joint {j} context");
            assert!(got.rotation(CONTEXT + 11, j).angle_to(&runc.rotation(TO.1, j)) < 1e-4, "joint {j} target");
        }
        assert!((got.translation(CONTEXT + 11, hips) - runc.translation(TO.1, hips)).norm() < 1e-3);
        assert!(std::fs::metadata(out.join("inbetween.png")).unwrap().len() > 1000);
        std::fs::remove_dir_all(&out).ok();
    }

    /// With the shipped bundle: five files; the BVHs reload with context + generated frames at the model's
    /// frame rate and start with the walk's context. Skipped (printed) when the bundle is not in this checkout.
    #[test]
    fn with_the_shipped_bundle_the_demo_writes_both_transitions_the_sheet_and_the_plot() {
        let dir = assets().join("models").join(DEFAULT_BUNDLE);
        if !dir.join(phasewise::api::bundle::MANIFEST_FILE).is_file() {
            eprintln!("SKIPPED: no shipped bundle at {}", dir.display());
            return;
        }
        let out = temp("model");
        let args = Args { out: out.clone(), frames: 30, model: None, gif: Some(out.join("demo.gif")) };
        let w = run_with(&args, &dir, false).unwrap();
        assert_eq!(w.files.len(), 7);
        let (plain, edited) = w.target_error_cm.unwrap();
        eprintln!("demo: last frame {plain:.2} cm from the target, edited {edited:.2} cm");
        let walk = bvh::load(&assets().join("clips").join(FROM.0)).unwrap();
        for f in &w.files[..2] {
            let got = bvh::load(f).unwrap();
            assert_eq!(got.frames(), CONTEXT + 30, "{}", f.display());
            assert!((got.frame_time - 1.0 / 30.0).abs() < 1e-9);
            for j in 0..got.joints() {
                assert!(got.rotation(9, j).angle_to(&walk.rotation(FROM.1, j)) < 1e-4, "joint {j}");
            }
        }
        assert_ne!(
            std::fs::read(&w.files[0]).unwrap(),
            std::fs::read(&w.files[1]).unwrap(),
            "the edit changes nothing"
        );
        // inbetween.bvh is the network alone, landed.bvh the default corrections: two different files.
        assert_ne!(
            std::fs::read(&w.files[0]).unwrap(),
            std::fs::read(&w.files[4]).unwrap(),
            "landed.bvh is inbetween.bvh"
        );
        for f in &w.files[2..4] {
            assert!(std::fs::metadata(f).unwrap().len() > 1000, "{}", f.display());
        }
        // landed.bvh: the same context, and its last frame the run's keyframe (rotations and hips).
        let landed = bvh::load(&w.files[4]).unwrap();
        let runc = bvh::load(&assets().join("clips").join(TO.0)).unwrap();
        assert_eq!(landed.frames(), CONTEXT + 30);
        let last = CONTEXT + 29;
        for j in 0..landed.joints() {
            assert!(landed.rotation(9, j).angle_to(&walk.rotation(FROM.1, j)) < 1e-4, "joint {j} context");
            assert!(landed.rotation(last, j).angle_to(&runc.rotation(TO.1, j)) < 1e-4, "joint {j} not landed");
        }
        // view.html plays the three transitions with the keyframe; demo.gif stays small enough for a README.
        let html = std::fs::read_to_string(&w.files[5]).unwrap();
        assert!(html.contains("\"landed\"") && html.contains("target keyframe"), "view.html's scene");
        let gif = std::fs::metadata(&w.files[6]).unwrap().len();
        assert!(gif > 10_000 && gif <= 2 * 1024 * 1024, "demo.gif is {gif} bytes");
        std::fs::remove_dir_all(&out).ok();
    }

    #[test]
    fn an_explicit_model_that_is_not_a_bundle_is_an_error_not_a_fallback() {
        let out = temp("explicit");
        let args = Args { out: out.clone(), frames: 12, model: Some(out.join("nope")), gif: None };
        let err = run_with(&args, &out.join("nope"), true).unwrap_err().to_string();
        assert!(err.contains("not a model bundle"), "{err}");
        assert!(!out.exists(), "nothing is created for a mistake");
    }

    #[test]
    fn demo_refuses_a_zero_length() {
        let err =
            run(Args { out: std::env::temp_dir().join("phasewise-demo-never"), frames: 0, model: None, gif: None })
                .unwrap_err();
        assert!(err.to_string().contains("--frames"));
    }
}
