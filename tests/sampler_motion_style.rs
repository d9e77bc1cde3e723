//! The paper's Table 3 ablation: the style encoder reading RSMT's motion features of the style clip instead of
//! body-part phases. The features on a hand-built clip (values derived in the comments), their invariance to
//! where the clip stands and faces, the per-group z-score, and the training path end to end at tiny size:
//! the motion clips reach the style CNN, its weights get gradient, and the loss falls on a fixed batch.

use std::sync::Arc;

mod sampler_support;
use approx::assert_relative_eq;
use nalgebra::{UnitQuaternion, Vector3};
use phasewise::data::features::{Rig, SeqFrames};
use phasewise::models::moe::PoseLayout;
use phasewise::models::sampler::{Sampler, SamplerConfig};
use phasewise::models::style::{motion_channels, motion_features, MotionStyleNorm, StyleInput, MOTION_PER_JOINT};
use phasewise::optim::{Adam, AdamConfig};
use phasewise::params::Params;
use phasewise::rng::Rng;
use phasewise::train::common::{Model, StepInfo};
use phasewise::train::sampler::{with_style_input, SamplerData, SamplerWorker};
use sampler_support::{stand_in_labels, tiny_moe, walk_dataset};

/// A 3-joint body (root 0, left hip 1, right hip 2) whose root walks `speed` cm/frame along +X at 90 cm, the
/// hips 10 cm to either side along Z, every rotation `rot`; then the whole clip turned by `yaw` about +Y and
/// moved by `shift`. Returns (T, 3, 3) positions and (T, 3, 4) quaternions.
fn walker(frames: usize, speed: f64, rot: UnitQuaternion<f64>, yaw: f64, shift: Vector3<f64>) -> (Vec<f32>, Vec<f32>) {
    let turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw);
    let (mut pos, mut q) = (Vec::new(), Vec::new());
    for t in 0..frames {
        let root = Vector3::new(speed * t as f64, 90.0, 0.0);
        for p in [root, root + Vector3::new(0.0, 0.0, -10.0), root + Vector3::new(0.0, 0.0, 10.0)] {
            let p = turn * p + shift;
            pos.extend([p.x as f32, p.y as f32, p.z as f32]);
            let r = turn * rot;
            q.extend([r.w as f32, r.i as f32, r.j as f32, r.k as f32]);
        }
    }
    (pos, q)
}

fn rig() -> Rig {
    Rig { root: 0, left_hip: 1, right_hip: 2, feet: vec![] }
}

#[test]
fn motion_features_are_faced_per_frame_in_rsmt_layout() {
    // Facing f = up x (p_R - p_L) = Y x (0, 0, 20) = (20, 0, 0): the body faces +X, so every R_f is the
    // identity. Joint 1 (k = 0) at frame f: pos = p - (h_x, 0, h_z) = (0, 90, -10); vel = (1.5, 0, 0) cm per
    // frame; rotation identity -> 6D rows (1, 0, 0), (0, 1, 0). Joint 2 (k = 1): pos (0, 90, 10).
    let (t_n, speed) = (5, 1.5);
    let (pos, rot) = walker(t_n, speed, UnitQuaternion::identity(), 0.0, Vector3::zeros());
    let seq = SeqFrames::new(t_n, 3, &pos, &rot);
    let x = motion_features(&seq, &rig());
    assert_eq!(motion_channels(3), 24);
    assert_eq!(x.len(), 24 * (t_n - 1), "(12 (J-1), T-1)");
    let at = |c: usize, k: usize, i: usize| x[(c * 2 + k) * (t_n - 1) + i];
    for i in 0..t_n - 1 {
        for (k, z) in [(0, -10.0), (1, 10.0)] {
            let expect = [0.0, 90.0, z, speed, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
            for (c, e) in expect.iter().enumerate() {
                assert_relative_eq!(at(c, k, i), *e as f32, epsilon = 1e-4);
            }
        }
    }
}

#[test]
fn motion_features_do_not_depend_on_where_the_clip_stands_or_faces() {
    // Each frame is expressed in its own facing with the hip's XZ removed, so turning the whole clip by any yaw
    // and moving it on the ground leaves every feature unchanged (rotations included: R_f undoes the turn).
    let rot = UnitQuaternion::from_euler_angles(0.3, -0.2, 0.7);
    let (p0, q0) = walker(8, 2.0, rot, 0.0, Vector3::zeros());
    let (p1, q1) = walker(8, 2.0, rot, 1.1, Vector3::new(40.0, 0.0, -75.0));
    let a = motion_features(&SeqFrames::new(8, 3, &p0, &q0), &rig());
    let b = motion_features(&SeqFrames::new(8, 3, &p1, &q1), &rig());
    for (x, y) in a.iter().zip(&b) {
        assert_relative_eq!(x, y, epsilon = 2e-3);
    }
    // ... but a clip moving at another speed differs (the velocity channels see it).
    let (p2, q2) = walker(8, 3.0, rot, 0.0, Vector3::zeros());
    let c = motion_features(&SeqFrames::new(8, 3, &p2, &q2), &rig());
    assert!(a.iter().zip(&c).any(|(x, y)| (x - y).abs() > 0.5));
}

#[test]
fn the_norm_is_a_mean_per_channel_and_one_std_per_group() {
    // 12 channels (one joint), two clips of 2 frames. Channel c holds (c, c + 2) in clip 1 and (c + 4, c + 6)
    // in clip 2: mean c + 3, deviations -3, -1, 1, 3 -> each channel's variance is 5, so every group's pooled
    // std is sqrt 5 whatever the means; channel 0's normalised values are (-3, -1, 1, 3) / sqrt 5.
    let clip = |o: f32| -> Vec<f32> { (0..12).flat_map(|c| [c as f32 + o, c as f32 + o + 2.0]).collect() };
    let clips = vec![clip(0.0), clip(4.0)];
    let norm = MotionStyleNorm::fit(&clips, MOTION_PER_JOINT);
    for (c, m) in norm.mean.iter().enumerate() {
        assert_relative_eq!(*m, c as f32 + 3.0, epsilon = 1e-5);
    }
    for s in norm.std {
        assert_relative_eq!(s, 5f32.sqrt(), epsilon = 1e-5);
    }
    let mut x = clips[0].clone();
    norm.apply(&mut x);
    assert_relative_eq!(x[0], -3.0 / 5f32.sqrt(), epsilon = 1e-5);
    assert_relative_eq!(x[1], -1.0 / 5f32.sqrt(), epsilon = 1e-5);
    // A group without spread keeps std 1 instead of dividing by zero.
    let flat = vec![vec![1.0f32; 24]];
    assert_eq!(MotionStyleNorm::fit(&flat, 12).std, [1.0; 3]);
}

#[test]
fn the_motion_style_path_trains() {
    let root = std::env::temp_dir().join(format!("phasewise-motion-style-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let ds = walk_dataset(&root);
    let _ = std::fs::remove_dir_all(&root);
    let pose = PoseLayout::from_dataset(&ds).unwrap();
    let (parts, channels) = (2, 2);
    let labels = stand_in_labels(&ds, parts, channels);

    // The data: motion clips of 12 (J - 1) channels, normalised by a norm fitted on them; the phase build
    // still gives 2P-channel clips and no norm.
    let data = SamplerData::build_with_style(&ds, &pose, &labels, 2, 7, StyleInput::Motion).unwrap();
    let c_motion = motion_channels(ds.joints());
    assert_eq!(c_motion, 12 * (ds.joints() - 1));
    assert_eq!(data.style_input, StyleInput::Motion);
    let norm = data.style_norm.as_ref().expect("a motion build fits the norm");
    assert_eq!(norm.mean.len(), c_motion);
    let clips: Vec<&Vec<f32>> = data.style_clips.iter().flatten().collect();
    assert!(!clips.is_empty());
    assert!(clips.iter().all(|c| c.len() == c_motion * data.style_frames));
    // Normalised: every channel's mean over the train clips is ~0.
    let t = data.style_frames;
    for c in 0..c_motion {
        let m: f64 =
            clips.iter().map(|x| x[c * t..(c + 1) * t].iter().map(|&v| f64::from(v)).sum::<f64>()).sum::<f64>()
                / (clips.len() * t) as f64;
        assert!(m.abs() < 1e-3, "channel {c} mean {m}");
    }
    let phase = SamplerData::build(&ds, &pose, &labels, 2, 7).unwrap();
    assert!(phase.style_norm.is_none());
    assert!(phase.style_clips.iter().flatten().all(|c| c.len() == 2 * parts * channels * phase.style_frames));

    // The model: a tiny sampler whose style CNN reads the motion channels, through a frozen random BPMoE.
    let mut rng = Rng::new(5);
    let (mcfg, pd, moe) = tiny_moe(&pose, parts, channels, &mut rng);
    let base = SamplerConfig::tiny(pose.state_dim(), &[channels; 2], mcfg.z_dim, 1.0 / 30.0);
    let cfg = with_style_input(base.clone(), StyleInput::Motion, ds.joints());
    assert_eq!((cfg.style_input, cfg.style_channels), (StyleInput::Motion, c_motion));
    assert_eq!(with_style_input(cfg.clone(), StyleInput::Phase, ds.joints()), base, "phase config round-trips");
    let width = cfg.style_width;
    let mut p = Params::new();
    let sampler = Sampler::new(&mut p, cfg, &mut rng);
    let mut worker =
        SamplerWorker::new(Arc::new(sampler), Arc::new(moe), Arc::new(pd), Arc::new(pose), Arc::new(data), 0);

    // One fixed batch (the same chunk, length, offsets, clips and noise every step: the same rng seed).
    let info = StepInfo { step: 0, total_steps: 1, epoch: 0, worker: 0 };
    let mut adam = Adam::new(AdamConfig::paper(), &p);
    let mut losses = Vec::new();
    for step in 0..20 {
        let mut g = p.new_grads();
        let loss = worker.batch_loss_and_grads(&p, &mut g, &[0], &mut Rng::new(99), info);
        assert!(loss.total.is_finite());
        if step == 0 {
            // The style CNN's first convolution reads the motion channels and gets gradient.
            let w = p.id("sampler.style_encoder.conv1.w").expect("style conv slot");
            assert_eq!(p.slot(w).len, width * c_motion, "conv1 (k1) reads {c_motion} channels");
            assert!(g.get(w).iter().any(|v| *v != 0.0), "no gradient reached the style encoder");
        }
        losses.push(loss.total);
        adam.step(&mut p, &g, 1e-2);
    }
    // Adam on one fixed batch: the loss must fall by over 10% in 20 steps (measured: about 1-4% per step from a
    // random init, 142.6 -> 99.4 over 19 steps; the loss is large because the random BPMoE drifts far from the
    // data), and no step may raise it by more than 1%. An earlier version asked for a fall at EVERY step;
    // the balanced GEMM depth blocks of that session changed the products' rounding and the 20th step then
    // rose by 0.55% (99.44 -> 99.99): Adam at a fixed rate of 1e-2 overshooting where the loss bends, not a
    // gradient error. A wrong gradient (sign, scale, a missing path) raises the loss or stalls it at every
    // step, which both checks still catch (the step's sign flipped: a 1.0% rise at the first step, 163% later).
    let worst_rise = losses.windows(2).map(|w| w[1] / w[0] - 1.0).fold(f64::NEG_INFINITY, f64::max);
    assert!(worst_rise < 0.01, "a step raised the loss by {:.2}%: {losses:?}", 100.0 * worst_rise);
    assert!(losses[19] < 0.9 * losses[0], "the loss fell less than 10% in 20 steps: {losses:?}");
}
