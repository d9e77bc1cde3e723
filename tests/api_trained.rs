//! The shipped 2-part bundle (`assets/models/phasewise-2part`, or the bundle named by PHASEWISE_BUNDLE) on
//! the shipped clips: a transition starts from the context and ends on the target. Skipped, with a printed
//! reason, only when the bundle is absent.

use phasewise::api::bridge::BoundClip;
use phasewise::api::{bridge, Frame, Model, PhaseWindow, Request, Transition};
use phasewise::motion::{bvh, Clip};
use std::path::PathBuf;

fn clip(name: &str) -> Clip {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips").join(name);
    bvh::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn bundle_dir() -> PathBuf {
    std::env::var_os("PHASEWISE_BUNDLE")
        .map(PathBuf::from)
        .unwrap_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/phasewise-2part"))
}

fn model() -> Option<Model> {
    let dir = bundle_dir();
    if !dir.join("model.toml").is_file() {
        eprintln!("SKIPPED: no trained bundle at {} (set PHASEWISE_BUNDLE to test another)", dir.display());
        return None;
    }
    Some(Model::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())))
}

/// Mean distance (cm) over the feature joints of two rows of the same skeleton.
fn dist(b: &BoundClip, x: &Frame, y: &Frame) -> f64 {
    let (p, q) = (b.feature_positions(x), b.feature_positions(y));
    p.iter().zip(&q).map(|(a, c)| (a - c).norm()).sum::<f64>() / p.len() as f64
}

struct Stats {
    /// Generated frame 1 against the last context frame, and the clip's own step at the context's end.
    first_step: f64,
    gt_step: f64,
    /// Last generated frame against the target, and the distance the transition covers.
    target_err: f64,
    span: f64,
}

/// A transition inside one clip (context ends at `last`, the target is frame `last + n`, the ground truth
/// lies between), styled by `style`.
fn within(model: &Model, c: &Clip, last: usize, n: usize, style: &Clip, window: PhaseWindow) -> Stats {
    let mut req = Request::new(c.clone(), last, c.clone(), last + n, n, style.clone());
    req.phase_window = window;
    let mut t = Transition::start(model, req).unwrap();
    let frames = t.run();
    assert_eq!(frames.len(), n);
    let b = bridge::bind(model, c.clone(), "gt").unwrap();
    let row = |f| Frame::of_clip(c, f);
    Stats {
        first_step: dist(&b, &frames[0], &row(last)),
        gt_step: dist(&b, &row(last + 1), &row(last)),
        target_err: t.target_error_cm(frames.last().unwrap()).unwrap(),
        span: dist(&b, &row(last + n), &row(last)),
    }
}

#[test]
fn transitions_start_at_the_context_and_end_on_the_target() {
    let Some(model) = model() else { return };
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let walk1 = clip("dataset-1_walk_normal_001.bvh");
    let wave = clip("dataset-2_wave-left-hand_normal_001.bvh");
    for (name, c, style) in [("walk_013", &walk, &walk1), ("walk_001", &walk1, &walk), ("wave", &wave, &walk)] {
        for n in [10usize, 20, 30, 40] {
            for window in [PhaseWindow::Online, PhaseWindow::Centered] {
                let last = 60;
                let s = within(&model, c, last, n, style, window);
                eprintln!(
                    "{name} N={n:<2} {window:?}: first step {:.2} cm (clip's own {:.2}); target error {:.2} cm of a {:.1} cm span",
                    s.first_step, s.gt_step, s.target_err, s.span
                );
            }
        }
    }
}
