//! The metrics on tiny hand-computed cases; each expected value is derived in the comment beside it.

use approx::assert_relative_eq;
use phasewise::eval::metrics::{self, MetricSums};
use phasewise::eval::run;
use std::f64::consts::PI;

/// (T, D) signal: feature f at frame t = gen(f, t).
fn signal(t_n: usize, d: usize, gen: impl Fn(usize, usize) -> f64) -> Vec<f64> {
    (0..t_n).flat_map(|t| (0..d).map(move |f| (t, f))).map(|(t, f)| gen(f, t)).collect()
}

fn tone(k: usize, t_n: usize, amp: f64) -> impl Fn(usize, usize) -> f64 {
    move |_, t| amp * (2.0 * PI * (k * t) as f64 / t_n as f64).cos()
}

fn npss_value(pred: &[f64], gt: &[f64], t_n: usize, d: usize) -> f64 {
    let (s, w) = metrics::npss(pred, gt, t_n, d, &metrics::cos_table(t_n));
    s / w
}

#[test]
fn identical_motion_scores_zero() {
    // 3 frames, 2 joints of arbitrary positions; quaternion-like features of 8 dims over 12 frames.
    let pos: Vec<f64> = (0..18).map(|i| (i as f64 * 0.7).sin() * 10.0).collect();
    let inv_std = vec![0.5; 6];
    assert_eq!(metrics::l2p(&pos, &pos, &inv_std), (0.0, 3));
    assert_eq!(metrics::mpjpe(&pos, &pos), (0.0, 6));
    let q = signal(12, 8, |f, t| ((f + 1) as f64 * 0.3 * t as f64).cos() + 0.1 * f as f64);
    assert_eq!(npss_value(&q, &q, 12, 8), 0.0);
}

#[test]
fn a_constant_offset_gives_known_mpjpe_and_l2p() {
    // Every joint of every frame shifted by d cm along X: each joint's error is d, so MPJPE = d; per frame
    // the normalised vector has d / sigma_jx in each X slot and 0 elsewhere, so L2P = d sqrt(Σ_j 1/sigma_jx^2).
    let (t_n, j_n, d) = (4, 3, 2.5);
    let sigma = [[2.0, 1.0, 3.0], [4.0, 0.5, 5.0], [8.0, 2.0, 1.0]];
    let inv_std: Vec<f64> = sigma.iter().flatten().map(|s| 1.0 / s).collect();
    let gt: Vec<f64> = (0..t_n * j_n * 3).map(|i| i as f64 * 1.3 - 7.0).collect();
    let pred: Vec<f64> = gt.iter().enumerate().map(|(i, v)| if i % 3 == 0 { v + d } else { *v }).collect();
    let (m, n) = metrics::mpjpe(&pred, &gt);
    assert_relative_eq!(m / n as f64, d, epsilon = 1e-12);
    let (l, frames) = metrics::l2p(&pred, &gt, &inv_std);
    assert_eq!(frames, t_n);
    let expect = d * (1.0f64 / 4.0 + 1.0 / 16.0 + 1.0 / 64.0).sqrt();
    assert_relative_eq!(l / frames as f64, expect, epsilon = 1e-12);
}

#[test]
fn real_power_is_the_squared_real_part_of_the_dft() {
    // x = [1, 2, 3, 4], T = 4: Re X_k = Σ_t x_t cos(pi k t / 2):
    //   k=0: 10;  k=1: 1 - 3 = -2;  k=2: 1 - 2 + 3 - 4 = -2;  k=3: 1 - 3 = -2 (cos(3 pi t / 2) = 1, 0, -1, 0).
    let p = metrics::real_power(&[1.0, 2.0, 3.0, 4.0], 4, 1, &metrics::cos_table(4));
    let expect = [100.0, 4.0, 4.0, 4.0];
    for (a, b) in p.iter().zip(expect) {
        assert_relative_eq!(*a, b, epsilon = 1e-9);
    }
}

#[test]
fn npss_of_tones_is_the_hand_computed_emd() {
    // A cosine of frequency k0 over T frames has Re X = T/2 at bins k0 and T - k0, 0 elsewhere: normalised
    // power 1/2 at each, so its cumulative sum is 0 below k0, 1/2 on [k0, T - k0), 1 from T - k0. Against
    // frequency k1 > k0 (both < T/2) the cumulative sums differ by 1/2 on [k0, k1) and on [T - k1, T - k0):
    // EMD = 2 (k1 - k0) / 2 = k1 - k0. One feature, so the weighted mean is the EMD itself.
    for (t_n, k0, k1) in [(40, 3, 5), (41, 2, 9), (120, 1, 2)] {
        let gt = signal(t_n, 1, tone(k0, t_n, 1.0));
        assert_relative_eq!(npss_value(&gt, &gt, t_n, 1), 0.0, epsilon = 1e-9);
        let pred = signal(t_n, 1, tone(k1, t_n, 0.7));
        assert_relative_eq!(npss_value(&pred, &gt, t_n, 1), (k1 - k0) as f64, epsilon = 1e-9);
    }
}

#[test]
fn npss_weights_features_by_gt_power_and_ignores_imaginary_parts() {
    // Feature 0: GT tone k0 amplitude a, prediction at k1 -> EMD k1 - k0, GT total power 2 (a T / 2)^2.
    // Feature 1: identical tones amplitude b -> EMD 0, power 2 (b T / 2)^2.
    // NPSS = (k1 - k0) a^2 / (a^2 + b^2).
    let (t_n, k0, k1, a, b) = (32, 2, 6, 1.5, 0.5);
    let gt = signal(t_n, 2, |f, t| if f == 0 { tone(k0, t_n, a)(f, t) } else { tone(3, t_n, b)(f, t) });
    let pred = signal(t_n, 2, |f, t| if f == 0 { tone(k1, t_n, a)(f, t) } else { tone(3, t_n, b)(f, t) });
    assert_relative_eq!(npss_value(&pred, &gt, t_n, 2), (k1 - k0) as f64 * a * a / (a * a + b * b), epsilon = 1e-9);
    // A sine has a purely imaginary DFT: with the reference's real-part power its total is 0, so a sine GT
    // feature gets weight 0 (to rounding: ~1e-28 here), whatever the prediction does.
    let sine = |k: usize| move |_: usize, t: usize| (2.0 * PI * (k * t) as f64 / t_n as f64).sin();
    let gt2 = signal(t_n, 2, |f, t| if f == 0 { tone(k0, t_n, a)(f, t) } else { sine(3)(f, t) });
    let pred2 = signal(t_n, 2, |f, t| if f == 0 { tone(k1, t_n, a)(f, t) } else { sine(7)(f, t) * 5.0 });
    let (s, w) = metrics::npss(&pred2, &gt2, t_n, 2, &metrics::cos_table(t_n));
    assert_relative_eq!(w, 2.0 * (a * t_n as f64 / 2.0).powi(2), epsilon = 1e-6);
    assert_relative_eq!(s / w, (k1 - k0) as f64, epsilon = 1e-9);
}

#[test]
fn quaternions_are_made_continuous_from_the_reference() {
    // Reference (1, 0, 0, 0); frames q, -q, q: the first flips to agree with the reference's sign if needed,
    // each next one with its predecessor.
    let r = [1.0, 0.0, 0.0, 0.0];
    let q = [0.8, 0.6, 0.0, 0.0];
    let mut seq: Vec<f64> = [q.map(|v| -v), q, q.map(|v| -v)].concat();
    metrics::continuous_from(&r, &mut seq);
    assert_eq!(seq, [q, q, q].concat());
}

/// (T, 1, 3) positions of one foot sliding `speed` cm per frame along X at height y.
fn sliding(t_n: usize, speed: f64, y: impl Fn(usize) -> f64) -> Vec<f64> {
    (0..t_n).flat_map(|t| [speed * t as f64, y(t), 0.0]).collect()
}

#[test]
fn skating_of_a_sliding_foot() {
    // At height 0: w = 2 - 2^0 = 1 for every one of the T - 1 velocities of 1 cm: Σ v w / #(w > 0) = 1.
    let (s, n) = metrics::skating(&sliding(11, 1.0, |_| 0.0), 1, &[0], &[0.0], 2.5);
    assert_eq!(n, 10);
    assert_relative_eq!(s / n as f64, 1.0, epsilon = 1e-12);
    // At 2.5 cm or above, w = clamp(2 - 2^(h/2.5)) = 0: no entry counts, and the set has no value.
    for h in [2.5, 3.0, 40.0] {
        assert_eq!(metrics::skating(&sliding(11, 1.0, |_| h), 1, &[0], &[0.0], 2.5), (0.0, 0));
    }
    let none = MetricSums { samples: 1, ..MetricSums::default() }.finish();
    assert_eq!(none.skating, None);
    // At h = 1.25 = H / 2, w = 2 - sqrt(2) per entry; v = 2 cm per frame: score 2 (2 - sqrt 2).
    let (s, n) = metrics::skating(&sliding(5, 2.0, |_| 1.25), 1, &[0], &[0.0], 2.5);
    assert_relative_eq!(s / n as f64, 2.0 * (2.0 - 2f64.sqrt()), epsilon = 1e-12);
    // Heights are taken against the joint's own floor: a toe planted at 4.5 cm with floor 4.5 scores as at 0.
    let (s, n) = metrics::skating(&sliding(11, 1.0, |_| 4.5), 1, &[0], &[4.5], 2.5);
    assert_relative_eq!(s / n as f64, 1.0, epsilon = 1e-12);
    // The denominator counts entries with w > 0, not the sum of weights: alternate heights 0 and 1.25 with
    // 1 cm/frame along X: each step also moves 1.25 cm vertically, so v = sqrt(1 + 1.25^2) for all 10
    // entries, and Σ v w = v (5 (1) + 5 (2 - sqrt 2)) (heights at the later frame t = 1..10).
    let (s, n) = metrics::skating(&sliding(11, 1.0, |t| if t % 2 == 0 { 0.0 } else { 1.25 }), 1, &[0], &[0.0], 2.5);
    assert_eq!(n, 10);
    let v = (1.0f64 + 1.25 * 1.25).sqrt();
    assert_relative_eq!(s, v * (5.0 + 5.0 * (2.0 - 2f64.sqrt())), epsilon = 1e-12);
    // A still foot does not skate.
    assert_eq!(metrics::skating(&sliding(6, 0.0, |_| 0.0), 1, &[0], &[0.0], 2.5), (0.0, 5));
}

#[test]
fn skating_measures_every_foot_joint_from_one_ground_plane() {
    // A toe planted at 4.5 cm sliding 1 cm/frame and an ankle 12 cm up sliding 3 cm/frame (joints 0 and 1 of
    // a (T, 2, 3) sequence), floors estimated at 4.5 and 12. The ground is the lowest floor, 4.5: the toe is
    // at h = 0 (w = 1), the ankle at h = 7.5 (w = 0), so the score is the toe's 10 x 1 cm over 10 entries = 1.
    // Per-joint floors would put the ankle at h = 0 too: (10 x 1 + 10 x 3) / 20 = 2.
    let t_n = 11;
    let pos: Vec<f64> = (0..t_n).flat_map(|t| [t as f64, 4.5, 0.0, 3.0 * t as f64, 12.0, 20.0]).collect();
    let floors = [4.5, 12.0];
    let ground = run::skating_ground(&floors);
    assert_eq!(ground, 4.5);
    let (s, n) = metrics::skating(&pos, 2, &[0, 1], &[ground, ground], 2.5);
    assert_eq!(n, 10);
    assert_relative_eq!(s / n as f64, 1.0, epsilon = 1e-12);
    let (s, n) = metrics::skating(&pos, 2, &[0, 1], &floors, 2.5);
    assert_relative_eq!(s / n as f64, 2.0, epsilon = 1e-12);
}

#[test]
fn set_values_are_ratios_of_summed_sums() {
    // Two samples: L2P frame sums 3 over 2 frames and 9 over 4 -> 12 / 6 = 2 (not the mean of 1.5 and 2.25).
    let mut a = MetricSums { samples: 1, l2p: (3.0, 2), npss: (2.0, 1.0), ..MetricSums::default() };
    let b = MetricSums { samples: 1, l2p: (9.0, 4), npss: (0.0, 3.0), ..MetricSums::default() };
    a.add(&b);
    let m = a.finish();
    assert_eq!(m.windows, 2);
    assert_eq!(m.l2p, Some(2.0));
    assert_eq!(m.npss, Some(0.5));
    assert_eq!(m.mpjpe_cm, None);
}

/// The split of the position error: a whole-body shift moves only the root term, by the shift's length; a
/// limb moved with the root still moves only the local term, by the limb's displacement averaged over joints.
#[test]
fn root_and_local_split_a_shift_from_a_pose_change() {
    // 2 frames, 3 joints (root = joint 1), arbitrary GT positions.
    let gt: Vec<f64> = (0..18).map(|i| (i as f64 * 1.7).sin() * 40.0).collect();
    let ((r, nr), (l, nl)) = metrics::root_and_local(&gt, &gt, 3, 1);
    assert_eq!((r, nr, l, nl), (0.0, 2, 0.0, 6));
    // Every joint shifted by (3, 4, 0) in frame 0 and (0, 0, 12) in frame 1: root 5 and 12, local 0.
    let mut shifted = gt.clone();
    for j in 0..3 {
        shifted[3 * j] += 3.0;
        shifted[3 * j + 1] += 4.0;
        shifted[9 + 3 * j + 2] += 12.0;
    }
    let ((r, _), (l, _)) = metrics::root_and_local(&shifted, &gt, 3, 1);
    assert_relative_eq!(r, 17.0, epsilon = 1e-9);
    assert_relative_eq!(l, 0.0, epsilon = 1e-9);
    // Joint 2 moved by 6 cm in frame 1 only: root 0, local 6 over 6 joint-frames.
    let mut bent = gt.clone();
    bent[9 + 6] += 6.0;
    let ((r, _), (l, nl)) = metrics::root_and_local(&bent, &gt, 3, 1);
    assert_relative_eq!(r, 0.0, epsilon = 1e-9);
    assert_relative_eq!(l / nl as f64, 1.0, epsilon = 1e-9);
    // Moving the root joint alone shows in both: it shifts the trajectory and every joint relative to it.
    let mut root_only = gt.clone();
    root_only[3] += 2.0;
    let ((r, _), (l, _)) = metrics::root_and_local(&root_only, &gt, 3, 1);
    assert_relative_eq!(r, 2.0, epsilon = 1e-9);
    assert_relative_eq!(l, 4.0, epsilon = 1e-9);
}

/// The root's error split along and across the way from the last context frame to the keyframe: a root
/// behind the ground truth on that line counts only along, one beside it only across, a height error in
/// neither, the signed sum tells ahead from behind, and a window that travels less than the threshold counts
/// no frames.
#[test]
fn root_along_across_splits_pace_from_path() {
    // 2 frames, 2 joints (root = joint 0); the way runs from (0, 90, 0) to (300, 90, 400): u = (0.6, 0.8).
    let gt: Vec<f64> = (0..12).map(|i| (i as f64 * 0.9).cos() * 30.0).collect();
    let (start, end) = ([0.0, 90.0, 0.0], [300.0, 90.0, 400.0]);
    let at = |e: [[f64; 3]; 2]| {
        let mut p = gt.clone();
        for (f, d) in e.iter().enumerate() {
            for k in 0..3 {
                p[6 * f + k] += d[k];
            }
        }
        metrics::root_along_across(&p, &gt, 2, 0, start, end, 30.0)
    };
    // Frame 0 5 cm behind on the way, frame 1 10 cm ahead of it: along 15, across 0, ahead 5.
    let (a, c, h, n) = at([[-3.0, 0.0, -4.0], [6.0, 0.0, 8.0]]);
    assert_eq!(n, 2);
    assert_relative_eq!(a, 15.0, epsilon = 1e-9);
    assert_relative_eq!(c, 0.0, epsilon = 1e-9);
    assert_relative_eq!(h, 5.0, epsilon = 1e-9);
    // 5 cm to the side of the way in frame 1, and 7 cm too high in frame 0: along 0, across 5.
    let (a, c, h, _) = at([[0.0, 7.0, 0.0], [-4.0, 0.0, 3.0]]);
    assert_relative_eq!(a, 0.0, epsilon = 1e-9);
    assert_relative_eq!(c, 5.0, epsilon = 1e-9);
    assert_relative_eq!(h, 0.0, epsilon = 1e-9);
    // A keyframe 20 cm from the start: no direction, no frames.
    assert_eq!(metrics::root_along_across(&gt, &gt, 2, 0, start, [12.0, 0.0, 16.0], 30.0), (0.0, 0.0, 0.0, 0));
}

/// Local L2P: a whole-body shift (ground plane and height) costs nothing; a pose change relative to the root
/// costs what plain L2P charges for it, with the same per-coordinate weights; and the root moved alone counts
/// as every other joint moved the opposite way.
#[test]
fn l2p_local_ignores_the_root_path_and_keeps_the_pose() {
    // 2 frames, 3 joints (root = joint 1); sigma 2 on x and z, 0.5 on y (inv_std 0.5 and 2).
    let gt: Vec<f64> = (0..18).map(|i| (i as f64 * 1.3).cos() * 30.0).collect();
    let inv_std: Vec<f64> = (0..9).map(|i| if i % 3 == 1 { 2.0 } else { 0.5 }).collect();
    assert_eq!(metrics::l2p_local(&gt, &gt, &inv_std, 1), (0.0, 2));
    let mut shifted = gt.clone();
    for j in 0..3 {
        shifted[3 * j] += 7.0;
        shifted[3 * j + 1] -= 3.0;
        shifted[9 + 3 * j + 2] += 11.0;
    }
    let (plain, _) = metrics::l2p(&shifted, &gt, &inv_std);
    assert!(plain > 1.0, "the shift must cost plain L2P something ({plain})");
    let (local, n) = metrics::l2p_local(&shifted, &gt, &inv_std, 1);
    assert_eq!(n, 2);
    assert_relative_eq!(local, 0.0, epsilon = 1e-9);
    // Joint 2 raised by 1.5 cm in frame 0 (weight 2): plain and local L2P both 3 for that frame.
    let mut raised = gt.clone();
    raised[6 + 1] += 1.5;
    assert_relative_eq!(metrics::l2p_local(&raised, &gt, &inv_std, 1).0, 3.0, epsilon = 1e-9);
    assert_relative_eq!(metrics::l2p(&raised, &gt, &inv_std).0, 3.0, epsilon = 1e-9);
    // The root alone raised by 1 cm in frame 1: plain L2P sees the root's own coordinate (2), local L2P the two
    // other joints, each 1 cm too low relative to it (sqrt(2^2 + 2^2)).
    let mut root_up = gt.clone();
    root_up[9 + 3 + 1] += 1.0;
    assert_relative_eq!(metrics::l2p(&root_up, &gt, &inv_std).0, 2.0, epsilon = 1e-9);
    assert_relative_eq!(metrics::l2p_local(&root_up, &gt, &inv_std, 1).0, 8f64.sqrt(), epsilon = 1e-9);
}

#[test]
fn the_median_and_the_mean_joint_distance_by_hand() {
    use phasewise::eval::metrics::{mean_joint_distance, median};
    assert_eq!(median(&[]), None);
    assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
    assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
    // Two joints: one 5 cm off (3-4-5), one on the spot.
    let a = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0];
    let b = [3.0, 4.0, 0.0, 1.0, 1.0, 1.0];
    assert!((mean_joint_distance(&a, &b) - 2.5).abs() < 1e-12);
}
