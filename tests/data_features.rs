//! Features: the facing frame, mirror equivariance of the features, and contact weights on a hand-made clip.

use nalgebra::Vector3;
use phasewise::data::build::{clip_frames, ClipFrames};
use phasewise::data::features::{self, ContactSettings, FrameLayout, PaeInput, SeqFrames};
use phasewise::data::Settings;
use phasewise::motion::profile::{builtin, Profile};
use phasewise::motion::{kinematics, Clip};

mod fixture_support;

use fixture_support::fixture;

fn bandai() -> Profile {
    builtin("bandai").expect("built-in bandai profile")
}

/// The 31-frame walk fixture played 4x slower (resampled to 120 fps, then called 30 fps): 121 frames, long
/// enough for several windows, and still real motion.
fn slow_walk() -> Clip {
    let mut c = kinematics::resample(&fixture("dataset-1_walk_normal_002.bvh"), 120.0);
    c.frame_time = 1.0 / 30.0;
    c
}

fn frames_of(c: &Clip) -> ClipFrames {
    clip_frames(c, &bandai(), &Settings::default()).unwrap()
}

#[test]
fn facing_frame_maps_the_chosen_frame_to_plus_x_and_centres_the_hips() {
    let cf = frames_of(&slow_walk());
    let seq = cf.view();
    let layout = FrameLayout { joints: seq.joints, feet: cf.rig.feet.len() };
    let len = 30;
    let mut checked = 0;
    for start in (0..seq.frames - len).step_by(7) {
        let facing = features::window_facing(&seq, &cf.rig, start, len, features::FACING_FRAME);
        let mut out = vec![0.0; len * layout.width()];
        features::window_features(&seq, &cf.rig, &cf.contacts, start, len, &facing, &mut out);
        let row = |t: usize| &out[t * layout.width()..(t + 1) * layout.width()];
        // Faced hips at the chosen frame: rel_pos + hip_pos gives the faced joint position.
        let at = row(features::FACING_FRAME);
        let faced = |j: usize| {
            let (r, h) = (layout.rel_pos().start + 3 * j, layout.hip_pos().start);
            Vector3::new((at[r] + at[h]) as f64, (at[r + 1] + at[h + 1]) as f64, (at[r + 2] + at[h + 2]) as f64)
        };
        let f = features::facing_direction(&faced(cf.rig.left_hip), &faced(cf.rig.right_hip)).unwrap();
        assert!((f - Vector3::x()).norm() < 1e-5, "window at {start}: faced facing direction {f:?}");
        let (mut mx, mut mz) = (0.0f64, 0.0f64);
        for t in 0..len {
            let h = &row(t)[layout.hip_pos()];
            mx += h[0] as f64;
            mz += h[2] as f64;
            // Y is kept absolute: the faced hip height is the world hip height.
            assert!((h[1] as f64 - seq.pos(start + t, cf.rig.root).y).abs() < 1e-4);
        }
        assert!((mx / len as f64).abs() < 1e-4 && (mz / len as f64).abs() < 1e-4, "hip XZ mean ({mx}, {mz}) / {len}");
        // The body faces +X, so a forward walk moves the hips towards +X.
        let (mut vx, mut vz) = (0.0f64, 0.0f64);
        for t in 0..len {
            let v = &row(t)[layout.hip_vel()];
            vx += v[0] as f64;
            vz += v[2] as f64;
        }
        assert!(vx > 3.0 * vz.abs(), "window at {start}: walked ({vx}, {vz}) cm, not towards +X");
        checked += 1;
    }
    assert!(checked >= 10);
}

/// S: the reflection z -> -z of the faced frame (facing is +X, up +Y, so Z is the lateral axis).
fn reflect(v: &[f32]) -> [f32; 3] {
    [v[0], v[1], -v[2]]
}

fn assert_close3(a: &[f32], b: [f32; 3], tol: f32, what: &str) {
    for i in 0..3 {
        assert!((a[i] - b[i]).abs() < tol, "{what}: {a:?} vs {b:?}");
    }
}

#[test]
fn features_of_a_mirrored_clip_equal_the_mirrored_features() {
    let profile = bandai();
    let clip = slow_walk();
    let orig = frames_of(&clip);
    let mirr = frames_of(&kinematics::mirror(&clip, &profile).unwrap());
    let names = &orig.skeleton.joints;
    let idx = |n: &str| names.iter().position(|x| x == n).unwrap();
    let mut partner: Vec<usize> = (0..names.len()).collect();
    for (l, r) in &profile.mirror_pairs {
        partner[idx(l)] = idx(r);
        partner[idx(r)] = idx(l);
    }
    let (so, sm) = (orig.view(), mirr.view());
    let layout = FrameLayout { joints: so.joints, feet: orig.rig.feet.len() };
    let d = layout.width();
    // Positions are f32 cm (~100): 1e-3 cm is ~100 ulps; the mirror itself is exact up to f64 IK rounding.
    let tol = 2e-3;
    for (start, len) in [(0usize, 61usize), (40, 61), (60, 40)] {
        let fo_facing = features::window_facing(&so, &orig.rig, start, len, features::FACING_FRAME);
        let fm_facing = features::window_facing(&sm, &mirr.rig, start, len, features::FACING_FRAME);
        let mut fo = vec![0.0; len * d];
        let mut fm = vec![0.0; len * d];
        features::window_features(&so, &orig.rig, &orig.contacts, start, len, &fo_facing, &mut fo);
        features::window_features(&sm, &mirr.rig, &mirr.contacts, start, len, &fm_facing, &mut fm);
        for t in 0..len {
            let (ro, rm) = (&fo[t * d..(t + 1) * d], &fm[t * d..(t + 1) * d]);
            for j in 0..layout.joints {
                let (p, q) = (3 * j, 3 * partner[j]);
                let rp = layout.rel_pos().start;
                let vp = layout.vel().start;
                assert_close3(
                    &rm[rp + q..rp + q + 3],
                    reflect(&ro[rp + p..rp + p + 3]),
                    tol,
                    &format!("rel_pos {} t {t}", names[j]),
                );
                assert_close3(
                    &rm[vp + q..vp + q + 3],
                    reflect(&ro[vp + p..vp + p + 3]),
                    tol,
                    &format!("vel {} t {t}", names[j]),
                );
            }
            assert_close3(&rm[layout.hip_pos()], reflect(&ro[layout.hip_pos()]), tol, "hip_pos");
            assert_close3(&rm[layout.hip_vel()], reflect(&ro[layout.hip_vel()]), tol, "hip_vel");
            for (k, &foot) in orig.rig.feet.iter().enumerate() {
                let km = mirr.rig.feet.iter().position(|&f| f == partner[foot]).unwrap();
                let (a, b) = (rm[layout.contacts().start + km], ro[layout.contacts().start + k]);
                assert!((a - b).abs() < 1e-3, "contact {} t {t}: {a} vs {b}", names[foot]);
            }
        }
    }
    // Phase-autoencoder inputs, per frame in its own facing: the mirrored left arm is the reflected right arm.
    let parts = &orig.parts["5"];
    let part = |n: &str| parts.iter().find(|p| p.name == n).unwrap();
    let (left, right) = (part("left_arm"), part("right_arm"));
    for (k, &j) in left.joints.iter().enumerate() {
        assert_eq!(partner[j], right.joints[k], "part joints pair up in order");
    }
    let (fo_t, fm_t) = (features::frame_facings(&so, &orig.rig), features::frame_facings(&sm, &mirr.rig));
    let t_n = so.frames;
    let mut po = vec![0.0; 3 * 4 * t_n];
    let mut pm = vec![0.0; 3 * 4 * t_n];
    features::part_inputs(&so, &orig.rig, &fo_t, &right.joints, PaeInput::Velocities, 0, t_n, &mut po);
    features::part_inputs(&sm, &mirr.rig, &fm_t, &left.joints, PaeInput::Velocities, 0, t_n, &mut pm);
    let mut moving = 0.0f32;
    for t in 0..t_n {
        for k in 0..4 {
            let o: Vec<f32> = (0..3).map(|i| po[(3 * k + i) * t_n + t]).collect();
            let m: Vec<f32> = (0..3).map(|i| pm[(3 * k + i) * t_n + t]).collect();
            assert_close3(&m, reflect(&o), tol, &format!("PAE velocity, right arm joint {k}, t {t}"));
            moving = moving.max(o[0].abs() + o[2].abs());
        }
    }
    assert!(moving > 0.05, "the arm moves (max horizontal speed {moving} cm/frame), so the check is not vacuous");
}

/// Positions (T, J, 3) from a per-frame function, identity rotations.
fn hand_made(frames: usize, joints: usize, at: impl Fn(usize, usize) -> [f32; 3]) -> (Vec<f32>, Vec<f32>) {
    let mut pos = Vec::new();
    let mut rot = Vec::new();
    for t in 0..frames {
        for j in 0..joints {
            pos.extend(at(t, j));
            rot.extend([1.0, 0.0, 0.0, 0.0]);
        }
    }
    (pos, rot)
}

#[test]
fn contact_weights_on_a_hand_made_clip() {
    // Joint 0 root; feet 1..=4:
    //   1 stands still 4.5 cm above the floor (as bandai's toes): speed 0, height 0 above its own floor -> 1.
    //   2 slides 3 cm/frame along X on the floor: speed >= 1 -> 0.
    //   3 slides 0.75 cm/frame: u = (0.75 - 0.5) / 0.5 = 0.5, 2u^3 - 3u^2 + 1 = 0.5 -> 0.5.
    //   4 stands on the floor for frames 0..30, then jumps to 10 cm and stays: its floor (5th percentile) is
    //     0, so frames 0..30 -> 1, frame 30 (a 10 cm step) -> 0, frames 31.. (10 cm up, above 5 cm) -> 0.
    let t_n = 40;
    let (pos, rot) = hand_made(t_n, 5, |t, j| match j {
        0 => [0.0, 90.0, 0.0],
        1 => [10.0, 4.5, 0.0],
        2 => [3.0 * t as f32, 0.0, 20.0],
        3 => [0.75 * t as f32, 0.0, 40.0],
        _ => [-10.0, if t < 30 { 0.0 } else { 10.0 }, 0.0],
    });
    let seq = SeqFrames::new(t_n, 5, &pos, &rot);
    let w = features::contact_weights(&seq, &[1, 2, 3, 4], &ContactSettings::default());
    for t in 0..t_n {
        let at = |k: usize| w[t * 4 + k];
        assert_eq!(at(0), 1.0, "standing foot, frame {t}");
        assert_eq!(at(1), 0.0, "sliding foot, frame {t}");
        assert!((at(2) - 0.5).abs() < 1e-5, "half-speed foot, frame {t}: {}", at(2));
        assert_eq!(at(3), if t < 30 { 1.0 } else { 0.0 }, "jumping foot, frame {t}");
    }
}
