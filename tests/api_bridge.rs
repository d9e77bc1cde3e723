//! The world <-> state bridge keeps the trainers' conventions: a ground-truth window round-trips
//! state -> pose -> state and pose -> state -> pose, and the states it builds are the dataset's own features.

use phasewise::api::bridge::{self, Frame};
use phasewise::api::{testing, Model};
use phasewise::data::features;
use phasewise::motion::{bvh, rotation::angle_between, Clip};

fn clip(name: &str) -> Clip {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips").join(name);
    bvh::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn model() -> (Model, Clip) {
    let walk = clip("dataset-2_walk_normal_013.bvh");
    let b = testing::tiny_bundle("bandai", &walk, 2, 3).expect("tiny bundle");
    (Model::from_bundle(b).expect("tiny model"), walk)
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// The window of the test: 10 context frames ending at `last`, then `len` frames.
const LAST: usize = 100;
const LEN: usize = 30;

#[test]
fn state_pose_state_and_pose_state_pose_round_trip() {
    let (model, walk) = model();
    let b = bridge::bind(&model, walk.clone(), "context").unwrap();
    let m = b.motion();
    let pose = model.pose_layout();
    let facing = bridge::window_frame(&m, LAST, 10, &m.hip(LAST + LEN), LEN);
    // Frames LAST-9 ..= LAST+LEN: the GT window.
    let (start, n) = (LAST - 9, 10 + LEN);
    let gt = bridge::states(&m, start, n, &facing, pose);
    let s = pose.state_dim();

    // pose -> state -> pose: every GT state back to a row of the source skeleton equals the source row.
    let mut frames = Vec::new();
    let (mut worst_rot, mut worst_root) = (0.0f64, 0.0f64);
    for t in 0..n {
        let (root, rots) = bridge::state_to_world(&gt[t * s..(t + 1) * s], pose, &facing);
        let f = b.frame_from_world(LAST, &root, &rots);
        let src = Frame::of_clip(&walk, start + t);
        for j in 0..walk.joints() {
            worst_rot = worst_rot.max(angle_between(&f.rotations[j], &src.rotations[j]));
            worst_root = worst_root.max((f.translations[j] - src.translations[j]).norm());
        }
        frames.push(f);
    }
    // The states hold f32 6D rotations and cm positions: 1e-6 relative per entry, so a few 1e-6 rad of
    // rotation and ~1e-4 cm at positions of a few hundred cm after the un-facing (f64 from there on).
    assert!(worst_rot < 2e-5, "rotations differ by up to {worst_rot} rad");
    assert!(worst_root < 1e-3, "translations differ by up to {worst_root} file units");

    // state -> pose -> state: the rebuilt frames, featurised again in the same window frame, give the states.
    // Frame `start` has no previous frame in the rebuilt clip (its velocity is a forward difference), so the
    // comparison starts one frame later.
    let rebuilt = bridge::frames_to_clip(&walk.skeleton, walk.frame_time, "rebuilt", &frames);
    let rb = bridge::bind(&model, rebuilt, "rebuilt").unwrap();
    let again = bridge::states(&rb.motion(), 1, n - 1, &facing, pose);
    let d = max_abs(&again, &gt[s..]);
    // Positions (up to ~300 cm) and velocities come from FK through f32 states: ~1e-4 cm of rounding.
    assert!(d < 2e-3, "states differ by {d} after a round trip");
}

#[test]
fn states_are_the_dataset_features_of_the_window() {
    let (model, walk) = model();
    let b = bridge::bind(&model, walk, "context").unwrap();
    let m = b.motion();
    let pose = model.pose_layout();
    // With the facing and centre of the trainers' window (frame 9 of a window starting at LAST-9), the
    // bridge's states are exactly PoseLayout::state_from_frame of data::features::window_features.
    let w = features::window_facing(&m.seq, m.rig, LAST - 9, 61, 9);
    let got = bridge::states(&m, LAST - 9, 61, &w, pose);
    let fl = features::FrameLayout { joints: m.seq.joints, feet: m.rig.feet.len() };
    let mut feats = vec![0.0f32; 61 * fl.width()];
    features::window_features(&m.seq, m.rig, m.contacts, LAST - 9, 61, &w, &mut feats);
    let s = pose.state_dim();
    let mut want = vec![0.0f32; 61 * s];
    for t in 0..61 {
        pose.state_from_frame(&feats[t * fl.width()..(t + 1) * fl.width()], &fl, &mut want[t * s..(t + 1) * s]);
    }
    assert_eq!(got, want);
    // The bridge's own window frame faces the last context frame: the facing direction there maps to +X.
    let f = bridge::window_frame(&m, LAST, 10, &m.hip(LAST + LEN), LEN);
    let dir = features::facing_direction(&m.seq.pos(LAST, m.rig.left_hip), &m.seq.pos(LAST, m.rig.right_hip)).unwrap();
    let faced = f.yaw * dir;
    assert!((faced.x - 1.0).abs() < 1e-9 && faced.z.abs() < 1e-9, "facing of the last context frame -> {faced:?}");
}

#[test]
fn online_context_phases_read_nothing_after_the_context() {
    let (model, walk) = model();
    let b = bridge::bind(&model, walk.clone(), "context").unwrap();
    let online = bridge::context_phases(&model, &b.motion(), LAST, 10, bridge::PhaseWindow::Online);
    let centred = bridge::context_phases(&model, &b.motion(), LAST, 10, bridge::PhaseWindow::Centered);
    // The same clip cut right after the last context frame gives the same online phases ...
    let cut = bridge::bind(&model, walk.slice(0, LAST + 1), "cut").unwrap();
    let online_cut = bridge::context_phases(&model, &cut.motion(), LAST, 10, bridge::PhaseWindow::Online);
    assert_eq!(online, online_cut);
    // ... while the centred window does read the frames after it.
    assert!(max_abs(&online, &centred) > 1e-4, "centred and online phases agree: the window reads nothing after");
    assert!(online.iter().all(|v| v.is_finite()));
}

#[test]
fn labelling_some_frames_gives_their_labels_of_the_whole_sequence() {
    // Pae::label_frames (what the bridge labels: only the frames it reads) against Pae::label_sequence (what
    // the dataset's labels are), on the shipped 2-part PAE.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/pae-2part/model.safetensors");
    let (pae, p) = phasewise::models::pae::load(&dir).unwrap();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips/dataset-2_walk_normal_013.bvh");
    let ph = phasewise::train::pae::clip_phases(&pae, &p, &path).unwrap();
    let m = pae.config.channels;
    for centres in [0..10, 50..70, 100..171, 200..210] {
        let sub = pae.label_frames(&p, &ph.inputs, ph.frames, centres.clone(), &mut Vec::new());
        for k in 0..pae.parts.len() {
            let r = centres.start * m..centres.end * m;
            for (got, want) in [(&sub.amp[k], &ph.labels.amp[k]), (&sub.shift[k], &ph.labels.shift[k])] {
                let d = max_abs(got, &want[r.clone()]);
                // The same windows through the same layers; only the batch composition differs.
                assert!(d < 1e-5, "centres {centres:?}, part {k}: labels differ by {d}");
            }
        }
    }
}
