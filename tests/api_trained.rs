//! The shipped 2-part bundle (`assets/models/phasewise-2part`, or the bundle named by PHASEWISE_BUNDLE) on
//! the shipped clips: a transition starts from the context and ends on the target. A missing bundle fails
//! (it ships in the repository).
//!
//! The transitions are cut from inside one clip (context ending at frame 60, target = frame 60 + N of the
//! same clip, so the target is reachable and the ground truth lies between), N in the training range 20-40,
//! styled by another clip, seed 0, default (online) phase window.

use phasewise::api::bridge::BoundClip;
use phasewise::api::{bridge, Corrections, Frame, Model, Request, Transition};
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
        // The bundle is shipped in the repository; a checkout without it is broken, not exempt.
        panic!(
            "no trained bundle at {} (it ships in assets/models; set PHASEWISE_BUNDLE to test another)",
            dir.display()
        );
    }
    Some(Model::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())))
}

/// Mean distance (cm) over the feature joints of two rows of the same skeleton.
fn dist(b: &BoundClip, x: &Frame, y: &Frame) -> f64 {
    let (p, q) = (b.feature_positions(x), b.feature_positions(y));
    p.iter().zip(&q).map(|(a, c)| (a - c).norm()).sum::<f64>() / p.len() as f64
}

struct Case {
    name: &'static str,
    clip: Clip,
    style: Clip,
    /// Whether the character travels (the target is far from the last context frame).
    travels: bool,
}

#[test]
fn transitions_start_at_the_context_and_end_on_the_target() {
    let Some(model) = model() else { return };
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let walk1 = clip("dataset-1_walk_normal_001.bvh");
    let wave = clip("dataset-2_wave-left-hand_normal_001.bvh");
    let cases = [
        Case { name: "walk_013", clip: walk.clone(), style: walk1.clone(), travels: true },
        Case { name: "walk_001", clip: walk1, style: walk.clone(), travels: true },
        Case { name: "wave", clip: wave, style: walk, travels: false },
    ];
    let last = 60;
    let (mut worst_first, mut worst_target, mut worst_frac) = (0.0f64, 0.0f64, 0.0f64);
    for c in &cases {
        let b = bridge::bind(&model, c.clip.clone(), "gt").unwrap();
        let row = |f| Frame::of_clip(&c.clip, f);
        for n in [20usize, 30, 40] {
            let req = Request {
                corrections: Corrections::none(),
                ..Request::new(c.clip.clone(), last, c.clip.clone(), last + n, n, c.style.clone())
            };
            let mut t = Transition::start(&model, req).unwrap();
            let frames = t.run();
            assert_eq!(frames.len(), n);
            let first = dist(&b, &frames[0], &row(last));
            let own = dist(&b, &row(last + 1), &row(last));
            let target = t.target_error_cm(frames.last().unwrap()).unwrap();
            let span = dist(&b, &row(last + n), &row(last));
            eprintln!(
                "{} N={n}: first frame {first:.2} cm from the last context frame (the clip's own step {own:.2}); \
                 last frame {target:.2} cm from the target, which is {span:.1} cm from the last context frame",
                c.name
            );
            worst_first = worst_first.max(first);
            worst_target = worst_target.max(target);
            if c.travels {
                worst_frac = worst_frac.max(target / span);
            }
        }
    }
    eprintln!("worst: first frame {worst_first:.2} cm, target {worst_target:.2} cm, target / span {worst_frac:.3}");
    // Bounds, against what they must tell apart. Measured (`cargo test --test api_trained -- --nocapture`)
    // on the 2000-step `small` sampler's checkpoints of steps 1000 and 1300 (limb IK off / on at 1300):
    // worst first frame 6.3 cm (1000), 6.5 / 4.8 cm (1300) from the last context frame, while a walk moves
    // 4.3-5.1 cm a frame; worst last frame 31.2, 25.9 / 25.7 cm from the target; worst walk 0.19, 0.24 / 0.23
    // of the distance it covers. Holding the last context pose scores 1.0 there, a random-weight bundle 191 cm
    // and 1.2, and a frame-convention bug (a turned or shifted window frame) puts frames tens of cm off from
    // the first step on. The step-5000 checkpoint (limb IK on): worst first frame 7.4 cm, last frame 13.0 cm,
    // 0.078 of a walk's distance; the step-7000 one: 6.2 cm, 9.5 cm, 0.068; the step-16300 one: 5.6 cm,
    // 3.8 cm, 0.046; its fine-tune on 20-160 frames: 5.1 cm, 5.9 cm, 0.039; its fine-tune with
    // first-frame, last-frame and root-path losses: 4.5 cm, 5.1 cm, 0.030; the shipped one, that fine-tune
    // continued with the last-frame and root-path losses doubled: 4.5 cm, 4.4 cm, 0.026. The bounds are about
    // 1.5-2.5x the measured worst of those (a retrained bundle that lands worse than this fails).
    assert!(worst_first < FIRST_MAX_CM, "a first frame jumps {worst_first:.2} cm from the context");
    assert!(worst_target < TARGET_MAX_CM, "a last frame misses the target by {worst_target:.2} cm");
    assert!(worst_frac < TARGET_FRACTION, "a walk's last frame misses by {worst_frac:.3} of the distance covered");
}

const FIRST_MAX_CM: f64 = 12.0;
const TARGET_MAX_CM: f64 = 25.0;
const TARGET_FRACTION: f64 = 0.15;

/// Σ over generated frames of each foot joint's horizontal move (cm) while it is within 2.5 cm of the lowest
/// that joint reaches in the context (the skating the foot lock addresses), and the frames' count of such
/// entries.
fn low_foot_slide(b: &BoundClip, last: usize, frames: &[Frame]) -> (f64, usize) {
    let feet = &b.frames.rig.feet;
    let ctx: Vec<Vec<nalgebra::Vector3<f64>>> =
        (last - 9..=last).map(|f| b.feature_positions(&Frame::of_clip(&b.clip, f))).collect();
    let ground: Vec<f64> = feet.iter().map(|&j| ctx.iter().map(|p| p[j].y).fold(f64::INFINITY, f64::min)).collect();
    let mut prev = ctx.last().unwrap().clone();
    let (mut slide, mut n) = (0.0, 0);
    for fr in frames {
        let p = b.feature_positions(fr);
        for (&j, g) in feet.iter().zip(&ground) {
            if p[j].y - g < 2.5 {
                slide += ((p[j].x - prev[j].x).powi(2) + (p[j].z - prev[j].z).powi(2)).sqrt();
                n += 1;
            }
        }
        prev = p;
    }
    (slide, n)
}

#[test]
fn the_foot_lock_stops_low_feet_sliding_and_keeps_the_last_frame() {
    let Some(model) = model() else { return };
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let walk1 = clip("dataset-1_walk_normal_001.bvh");
    let last = 60;
    let (mut plain_sum, mut locked_sum) = (0.0, 0.0);
    for (c, style) in [(&walk, &walk1), (&walk1, &walk)] {
        let b = bridge::bind(&model, c.clone(), "gt").unwrap();
        for n in [20usize, 40] {
            let mut req = Request {
                corrections: Corrections::none(),
                ..Request::new(c.clone(), last, c.clone(), last + n, n, style.clone())
            };
            let plain = Transition::start(&model, req.clone()).unwrap().run();
            req.corrections.foot_lock = true;
            let locked = Transition::start(&model, req).unwrap().run();
            let (p, q) = (low_foot_slide(&b, last, &plain), low_foot_slide(&b, last, &locked));
            eprintln!(
                "N={n}: low-foot slide {:.1} cm over {} entries plain, {:.1} cm over {} locked",
                p.0, p.1, q.0, q.1
            );
            plain_sum += p.0;
            locked_sum += q.0;
            let (a, z) = (plain.last().unwrap(), locked.last().unwrap());
            let d = dist(&b, a, z);
            assert!(d < 1e-9, "N={n}: the foot lock moved the last frame by {d} cm");
        }
    }
    eprintln!("low-foot slide: {plain_sum:.1} cm plain, {locked_sum:.1} cm locked");
    // Measured on the step-5000 sampler: 642.4 cm plain, 581.3 locked (0.90); on the step-7000 one 558.3 and
    // 469.2 (0.84); on the step-16300 one 374.2 and 294.6 (0.79); on the shipped fine-tune of it 350.0 and
    // 282.0 (0.81); on the shipped fine-tune of that 382.0 and 310.1 (0.81). The lock zeroes the slide only on
    // the frames it holds; most of what is left is the network moving low feet faster than the contact speed
    // (a dragged swing, which no lock should pin) and feet the legs cannot reach once the hip has moved on.
    // The bound is what the lock must at least do on these clips: remove 5%.
    assert!(locked_sum < 0.95 * plain_sum, "the foot lock left {locked_sum:.1} of {plain_sum:.1} cm of sliding");
}

/// The pelvis option (`Corrections::pelvis_from_spine`, `api::bridge::LimbIk`, "The pelvis") on the shipped
/// model: the first generated frame of transitions cut from one clip lies nearer the clip's own next frame
/// than the network's (1.11 cm against 0.77 rebuilt on the shipped bundle; the hips there: the next test),
/// and the last frame still ends near the target (the relation is blended to the target's).
#[test]
fn rebuilding_the_pelvis_from_the_spine_brings_the_first_frame_nearer_the_ground_truth() {
    let Some(model) = model() else { return };
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let walk1 = clip("dataset-1_walk_normal_001.bvh");
    let wave = clip("dataset-2_wave-left-hand_normal_001.bvh");
    let last = 60;
    let (mut net, mut fixed, mut target_fixed) = (0.0f64, 0.0f64, 0.0f64);
    let mut n_cases = 0;
    for (c, style) in [(&walk, &walk1), (&walk1, &walk), (&wave, &walk)] {
        let b = bridge::bind(&model, c.clone(), "gt").unwrap();
        let gt_next = Frame::of_clip(c, last + 1);
        for n in [20usize, 40] {
            let req = Request {
                corrections: Corrections::none(),
                ..Request::new(c.clone(), last, c.clone(), last + n, n, style.clone())
            };
            let plain = Transition::start(&model, req.clone()).unwrap().run();
            let mut with = req;
            with.corrections.pelvis_from_spine = true;
            let mut t = Transition::start(&model, with).unwrap();
            let frames = t.run();
            net += dist(&b, &plain[0], &gt_next);
            fixed += dist(&b, &frames[0], &gt_next);
            target_fixed = target_fixed.max(t.target_error_cm(frames.last().unwrap()).unwrap());
            n_cases += 1;
        }
    }
    let (net, fixed) = (net / n_cases as f64, fixed / n_cases as f64);
    eprintln!("first frame from the clip's next frame: network {net:.2} cm, pelvis rebuilt {fixed:.2} cm; worst landing {target_fixed:.2} cm");
    assert!(fixed < 0.8 * net, "the rebuilt pelvis leaves the first frame {fixed:.2} cm off, the network {net:.2} cm");
    assert!(target_fixed < TARGET_MAX_CM, "with the pelvis rebuilt a last frame misses by {target_fixed:.2} cm");
}

/// The first generated frame continues the context: the network alone, on transitions cut from inside the
/// shipped clips (contexts ending at frames 40, 60 and 80, N = 20 and 40), puts the hips' world rotation
/// near the clip's own next frame's, and the whole pose near it. This is what a pelvis that snaps at the
/// first frame fails: the sampler handing the frozen BPMoE a hip rotation far from the context's as one
/// more control input.
#[test]
fn the_first_generated_frame_continues_the_context() {
    let Some(model) = model() else { return };
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let walk1 = clip("dataset-1_walk_normal_001.bvh");
    let wave = clip("dataset-2_wave-left-hand_normal_001.bvh");
    let (mut hip_deg, mut first_cm, mut own_cm) = (Vec::new(), Vec::new(), Vec::new());
    for (c, style) in [(&walk, &walk1), (&walk1, &walk), (&wave, &walk)] {
        let b = bridge::bind(&model, c.clone(), "gt").unwrap();
        for last in [40usize, 60, 80] {
            let gt_next = Frame::of_clip(c, last + 1);
            for n in [20usize, 40] {
                let req = Request {
                    corrections: Corrections::none(),
                    ..Request::new(c.clone(), last, c.clone(), last + n, n, style.clone())
                };
                let frames = Transition::start(&model, req).unwrap().run();
                let (hip, hip_gt) = (b.feature_rotations(&frames[0])[0], b.feature_rotations(&gt_next)[0]);
                hip_deg.push(hip.angle_to(&hip_gt).to_degrees());
                first_cm.push(dist(&b, &frames[0], &gt_next));
                own_cm.push(dist(&b, &gt_next, &Frame::of_clip(c, last)));
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (hip_med, first_mean, own_mean) = (median(&mut hip_deg), mean(&first_cm), mean(&own_cm));
    eprintln!(
        "first frame: hips {hip_med:.2} degrees off (median of {}), pose {first_mean:.2} cm from the clip's next \
         frame (mean; the clip itself moves {own_mean:.2} cm a frame)",
        hip_deg.len()
    );
    assert!(hip_med < HIP_FIRST_MAX_DEG, "the hips turn {hip_med:.2} degrees away at the first frame");
    assert!(first_mean < FIRST_NEXT_MAX_CM, "the first frame lies {first_mean:.2} cm from the clip's next frame");
}

// The shipped bundle (its sampler fine-tuned with the first-frame loss) measures 4.56 degrees and 0.88 cm
// here (`-- --nocapture`); the samplers before it 5.16 degrees and 0.98 cm, and 9.3 degrees and 1.77 cm. The bounds sit about 1.3x above
// the shipped figures, so a bundle whose pelvis snaps further fails. The network's aim is 3 degrees and 1 cm:
// with the predicted hip turn of the first frame set to zero, the sampler before this one scored 1.3 degrees
// and 1.2 cm on the test split (docs/API.md, "The pelvis"), so the rest of the first frame continued the
// context already.
const HIP_FIRST_MAX_DEG: f64 = 6.0;
const FIRST_NEXT_MAX_CM: f64 = 1.15;
