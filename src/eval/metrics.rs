//! The paper's metrics, as its base code (RSMT, Harvey et al.'s benchmark) computes them (METHOD §5).
//!
//! Every function scores ONE sample and returns sums, so a set's value is accumulated in [`MetricSums`] and
//! divided once at the end; that is exactly the batch-level mean or weighted mean the reference code takes
//! over a whole test set. All maths is f64. Shapes: `T` frames, `J` joints, `D` features.
//!
//! * **L2P** (RSMT's `gp`, Harvey's L2P): per frame, the L2 norm over all J x 3 global position coordinates
//!   of (pred - gt) / sigma, sigma the train set's per-coordinate standard deviation (the mean cancels in the
//!   difference); the mean over frames and samples. Positions are in the window's facing frame, because sigma
//!   differs between X and Z.
//! * **MPJPE** (cm): the plain Euclidean error per joint and frame, averaged over joints, frames, samples.
//! * **Where the position error lies** (ours, not the paper's): the root joint's error in cm (the
//!   trajectory: where the character is) and MPJPE of the positions relative to the root (the pose: how it
//!   stands), both averaged like MPJPE ([`root_and_local`]). L2P and MPJPE mix the two; a model can lose to
//!   interpolation on one and not the other. **local L2P** is L2P of the same root-relative positions: each
//!   predicted frame moved so its root sits on the ground truth's ([`l2p_local`]). L2P weighs a coordinate by
//!   1 / sigma, and sigma is several times smaller vertically than on the ground plane, so L2P mostly scores
//!   heights; the root's height counts for every joint. So the gap between L2P and local L2P is what the
//!   root's path and height cost on the paper's metric (docs/EVALUATION.md). The root's ground-plane error
//!   is also split along and across the line from the last context frame's root to the keyframe's
//!   ([`root_along_across`]): ahead or behind is the pace, beside is the path's shape.
//! * **NPSS** (Harvey's `fast_npss`): per (sample, feature), the full DFT over time of length T, keeping only
//!   the REAL part, P_k = (Re X_k)^2 (a quirk of the reference code, kept so the numbers match); each P is
//!   normalised by its own total, cumulated over k, and the EMD is the L1 distance of the two cumulative sums
//!   over all T bins; the set's NPSS is the mean of the EMDs weighted by the GT total power Σ_k P^gt_k.
//!   Features are global quaternions, made sign-continuous from the last context frame ([`continuous_from`]).
//!   Guard the reference lacks (it returns NaN): a GT feature with zero total power has weight 0 and is
//!   skipped; a predicted feature with zero total power has an all-zero cumulative sum.
//! * **Foot skating** (MANN / RSMT `skating_loss`): for t = 1..T-1 and each foot joint,
//!   v = |p_t - p_{t-1}| (cm per frame at 30 fps), h = |y_t - floor| at the later frame,
//!   w = clamp(2 - 2^(h/H), 0, 1) with H = 2.5 cm; score = Σ v w / #(w > 0), the count of entries with
//!   positive weight (not the sum of the weights). `floor` is a height per foot joint; the evaluation passes
//!   one ground plane for all of them, where the sample's lowest foot joint stands when planted
//!   (`run::skating_ground`): Bandai's toe joints stand ~4.5 cm up, so with RSMT's raw |y| (floor 0, also
//!   reported as `skating_raw`) a planted toe gets weight 0 and the score measures nothing.

use std::f64::consts::PI;

/// The skating metric's height scale H, cm.
pub const SKATING_H_CM: f64 = 2.5;

/// The least ground-plane distance (cm) between the root at the last context frame and at the keyframe for
/// a window to have a direction of travel ([`root_along_across`]): less than a step, so that standing and
/// turning on the spot count no frames.
pub const MIN_TRAVEL_CM: f64 = 30.0;

/// L2P of one sample: (Σ over frames of the per-frame norm, frame count). `pred`, `gt`: (T, D) with
/// D = `inv_std.len()` (J x 3 faced positions, cm); `inv_std`: 1 / sigma per coordinate.
pub fn l2p(pred: &[f64], gt: &[f64], inv_std: &[f64]) -> (f64, usize) {
    let d = inv_std.len();
    assert!(
        d > 0 && pred.len() == gt.len() && pred.len() % d == 0,
        "l2p: pred {} / gt {} are not (T, {d})",
        pred.len(),
        gt.len()
    );
    let mut sum = 0.0;
    for (p, g) in pred.chunks_exact(d).zip(gt.chunks_exact(d)) {
        let sq: f64 = p.iter().zip(g).zip(inv_std).map(|((a, b), s)| ((a - b) * s).powi(2)).sum();
        sum += sq.sqrt();
    }
    (sum, pred.len() / d)
}

/// MPJPE of one sample: (Σ over frames and joints of |p - g| in cm, count). (T, J, 3) positions.
pub fn mpjpe(pred: &[f64], gt: &[f64]) -> (f64, usize) {
    assert!(
        pred.len() == gt.len() && pred.len() % 3 == 0,
        "mpjpe: pred {} / gt {} are not (T, J, 3)",
        pred.len(),
        gt.len()
    );
    let sum = pred
        .chunks_exact(3)
        .zip(gt.chunks_exact(3))
        .map(|(p, g)| ((p[0] - g[0]).powi(2) + (p[1] - g[1]).powi(2) + (p[2] - g[2]).powi(2)).sqrt())
        .sum();
    (sum, pred.len() / 3)
}

/// The root's position error and the root-relative MPJPE of one sample: ((Σ over frames of |root_p -
/// root_g| cm, frames), (Σ over frames and joints of |(p_j - p_root) - (g_j - g_root)| cm, count)).
/// (T, J, 3) positions, `root` the root joint's index.
pub fn root_and_local(pred: &[f64], gt: &[f64], joints: usize, root: usize) -> ((f64, usize), (f64, usize)) {
    assert!(
        joints > root && pred.len() == gt.len() && pred.len() % (3 * joints) == 0,
        "root_and_local: pred {} / gt {} are not (T, {joints}, 3) with root {root}",
        pred.len(),
        gt.len()
    );
    let dist = |a: [f64; 3]| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let (mut root_sum, mut local_sum) = (0.0, 0.0);
    let frames = pred.len() / (3 * joints);
    for (p, g) in pred.chunks_exact(3 * joints).zip(gt.chunks_exact(3 * joints)) {
        let (pr, gr) = (&p[3 * root..3 * root + 3], &g[3 * root..3 * root + 3]);
        root_sum += dist([pr[0] - gr[0], pr[1] - gr[1], pr[2] - gr[2]]);
        for (pj, gj) in p.chunks_exact(3).zip(g.chunks_exact(3)) {
            local_sum += dist([
                (pj[0] - pr[0]) - (gj[0] - gr[0]),
                (pj[1] - pr[1]) - (gj[1] - gr[1]),
                (pj[2] - pr[2]) - (gj[2] - gr[2]),
            ]);
        }
    }
    ((root_sum, frames), (local_sum, frames * joints))
}

/// Splits the root's error over one sample along the way it has to travel: `start` and `end` are the root's
/// (x, y, z) at the last context frame and at the target keyframe, and `u` is the ground-plane direction from
/// one to the other. Returns (Σ |e·u|, Σ |e·u⊥|, Σ e·u, frames) over the frames, e = pred - gt on the ground
/// plane: the first is how far ahead of or behind the ground truth the root is (the pace), the second how far
/// to its side (the path's shape), the third the first with its sign (positive: ahead). A sample whose keyframe is less than `min_travel` (cm) from the start on the
/// ground plane has no direction of travel and counts no frames.
pub fn root_along_across(
    pred: &[f64], gt: &[f64], joints: usize, root: usize, start: [f64; 3], end: [f64; 3], min_travel: f64,
) -> (f64, f64, f64, usize) {
    assert!(
        joints > root && pred.len() == gt.len() && pred.len() % (3 * joints) == 0,
        "root_along_across: pred {} / gt {} are not (T, {joints}, 3) with root {root}",
        pred.len(),
        gt.len()
    );
    let (dx, dz) = (end[0] - start[0], end[2] - start[2]);
    let travel = (dx * dx + dz * dz).sqrt();
    if !(travel >= min_travel) {
        return (0.0, 0.0, 0.0, 0);
    }
    let (ux, uz) = (dx / travel, dz / travel);
    let (mut along, mut across, mut ahead) = (0.0, 0.0, 0.0);
    let mut frames = 0;
    for (p, g) in pred.chunks_exact(3 * joints).zip(gt.chunks_exact(3 * joints)) {
        let (ex, ez) = (p[3 * root] - g[3 * root], p[3 * root + 2] - g[3 * root + 2]);
        along += (ex * ux + ez * uz).abs();
        ahead += ex * ux + ez * uz;
        across += (ez * ux - ex * uz).abs();
        frames += 1;
    }
    (along, across, ahead, frames)
}

/// L2P of the root-relative positions of one sample: [`l2p`] with every predicted frame translated by
/// `g_root - p_root`, so the root's error (ground plane and height) drops out and only the pose counts.
/// (T, J, 3) positions with D = 3 J = `inv_std.len()`, `root` the root joint's index.
pub fn l2p_local(pred: &[f64], gt: &[f64], inv_std: &[f64], root: usize) -> (f64, usize) {
    let d = inv_std.len();
    assert!(
        d > 0 && d % 3 == 0 && 3 * root < d && pred.len() == gt.len() && pred.len() % d == 0,
        "l2p_local: pred {} / gt {} are not (T, {}, 3) with root {root}",
        pred.len(),
        gt.len(),
        d / 3
    );
    let mut moved = Vec::with_capacity(pred.len());
    for (p, g) in pred.chunks_exact(d).zip(gt.chunks_exact(d)) {
        let shift = [g[3 * root] - p[3 * root], g[3 * root + 1] - p[3 * root + 1], g[3 * root + 2] - p[3 * root + 2]];
        moved.extend(p.chunks_exact(3).flat_map(|x| [x[0] + shift[0], x[1] + shift[1], x[2] + shift[2]]));
    }
    l2p(&moved, gt, inv_std)
}

/// (T, T) table of cos(2 pi k t / T), row k. The product k t is reduced mod T first, so the argument stays
/// in [0, 2 pi) and the table is exact to rounding for any T.
pub fn cos_table(t_n: usize) -> Vec<f64> {
    let mut c = vec![0.0; t_n * t_n];
    for k in 0..t_n {
        for t in 0..t_n {
            c[k * t_n + t] = (2.0 * PI * ((k * t) % t_n) as f64 / t_n as f64).cos();
        }
    }
    c
}

/// P_k = (Re X_k)^2 per feature, for x (T, D): the real part of the full DFT X_k = Σ_t x_t e^{-2 pi i k t / T}
/// is Σ_t x_t cos(2 pi k t / T). Returns (T, D). `cos` is [`cos_table`] of T. A plain O(T^2 D) sum: T is at
/// most a few hundred frames here.
pub fn real_power(x: &[f64], t_n: usize, d: usize, cos: &[f64]) -> Vec<f64> {
    assert!(
        x.len() == t_n * d && cos.len() == t_n * t_n,
        "real_power: x {} is not (T={t_n}, D={d}) or cos {} not (T, T)",
        x.len(),
        cos.len()
    );
    let mut p = vec![0.0; t_n * d];
    for k in 0..t_n {
        let row = &mut p[k * d..(k + 1) * d];
        for t in 0..t_n {
            let c = cos[k * t_n + t];
            for (r, v) in row.iter_mut().zip(&x[t * d..(t + 1) * d]) {
                *r += c * v;
            }
        }
        for r in row.iter_mut() {
            *r *= *r;
        }
    }
    p
}

/// NPSS of one sample: (Σ over features of EMD x GT total power, Σ of GT total power); the set's NPSS is the
/// ratio of the sums over its samples. `pred`, `gt`: (T, D).
pub fn npss(pred: &[f64], gt: &[f64], t_n: usize, d: usize, cos: &[f64]) -> (f64, f64) {
    assert_eq!(pred.len(), gt.len(), "npss: pred and gt differ in size");
    let pp = real_power(pred, t_n, d, cos);
    let pg = real_power(gt, t_n, d, cos);
    let (mut weighted, mut weight) = (0.0, 0.0);
    for f in 0..d {
        let total_g: f64 = (0..t_n).map(|k| pg[k * d + f]).sum();
        if total_g <= 0.0 {
            continue; // weight 0: contributes nothing to the weighted mean.
        }
        let total_p: f64 = (0..t_n).map(|k| pp[k * d + f]).sum();
        let (mut cg, mut cp, mut emd) = (0.0, 0.0, 0.0);
        for k in 0..t_n {
            // The same operations on both sides, so identical inputs give exactly 0.
            cg += pg[k * d + f] / total_g;
            cp += if total_p > 0.0 { pp[k * d + f] / total_p } else { 0.0 };
            emd += (cp - cg).abs();
        }
        weighted += emd * total_g;
        weight += total_g;
    }
    (weighted, weight)
}

/// Makes (T, J, 4) quaternions sign-continuous over time, starting from `reference` (J, 4), the last
/// context frame: each frame's q is negated when its dot with the previous frame's (or the reference's) is
/// negative.
pub fn continuous_from(reference: &[f64], seq: &mut [f64]) {
    let j4 = reference.len();
    assert!(
        j4 % 4 == 0 && seq.len() % j4.max(1) == 0,
        "continuous_from: reference {j4} / sequence {} are not (J, 4) / (T, J, 4)",
        seq.len()
    );
    let mut prev = reference.to_vec();
    for frame in seq.chunks_exact_mut(j4) {
        for (q, p) in frame.chunks_exact_mut(4).zip(prev.chunks_exact(4)) {
            if q.iter().zip(p).map(|(a, b)| a * b).sum::<f64>() < 0.0 {
                q.iter_mut().for_each(|v| *v = -*v);
            }
        }
        prev.copy_from_slice(frame);
    }
}

/// The skating weight clamp(2 - 2^(h/H), 0, 1): 1 at h = 0, 0 from h = H on.
pub fn skating_weight(h: f64, h_scale: f64) -> f64 {
    (2.0 - 2f64.powf(h / h_scale)).clamp(0.0, 1.0)
}

/// Foot skating of one sample: (Σ v w, #(w > 0)). `pos`: (T, J, 3) in cm (Y up); `feet`: joint indices;
/// `floors`: each foot joint's floor height (zeros for RSMT's raw |y|). Velocities are taken for t = 1..T-1.
pub fn skating(pos: &[f64], joints: usize, feet: &[usize], floors: &[f64], h_scale: f64) -> (f64, usize) {
    assert!(joints > 0 && pos.len() % (joints * 3) == 0, "skating: pos {} is not (T, J={joints}, 3)", pos.len());
    assert_eq!(feet.len(), floors.len(), "skating: one floor height per foot joint");
    let t_n = pos.len() / (joints * 3);
    let (mut sum, mut count) = (0.0, 0);
    for t in 1..t_n {
        for (&j, &floor) in feet.iter().zip(floors) {
            let a = &pos[((t - 1) * joints + j) * 3..][..3];
            let b = &pos[(t * joints + j) * 3..][..3];
            let v = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
            let w = skating_weight((b[1] - floor).abs(), h_scale);
            if w > 0.0 {
                sum += v * w;
                count += 1;
            }
        }
    }
    (sum, count)
}

/// Running sums of every metric over a set of samples.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MetricSums {
    pub samples: usize,
    pub l2p: (f64, usize),
    pub mpjpe: (f64, usize),
    pub npss: (f64, f64),
    pub skating: (f64, usize),
    pub skating_raw: (f64, usize),
    pub root: (f64, usize),
    /// [`root_along_across`]: (Σ along, Σ across, Σ ahead, frames) over the samples that travel.
    pub root_along_across: (f64, f64, f64, usize),
    pub local: (f64, usize),
    pub l2p_local: (f64, usize),
    /// The first generated frame's mean joint distance to the ground truth's, cm (sum, samples).
    pub first: (f64, usize),
    /// Per sample, the angle between the generated and the true world rotation of the root at the first
    /// generated frame, degrees (a median is reported).
    pub first_root_deg: Vec<f64>,
    /// The network's own landing frame (the one it generates onto the target, not scored with the L frames):
    /// its mean joint distance to the target keyframe, cm (sum, samples). Only methods that generate one.
    pub land: (f64, usize),
    /// The root joint's distance to the keyframe's at the landing frame, cm (sum, samples).
    pub land_root: (f64, usize),
}

/// The median of `v` (None when empty).
pub fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    Some(if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) })
}

/// Mean over joints of the distance between two `(J, 3)` position sets.
pub fn mean_joint_distance(a: &[f64], b: &[f64]) -> f64 {
    assert!(a.len() == b.len() && a.len() % 3 == 0 && !a.is_empty(), "mean_joint_distance: shapes");
    let j = a.len() / 3;
    (0..j)
        .map(|k| {
            ((a[3 * k] - b[3 * k]).powi(2)
                + (a[3 * k + 1] - b[3 * k + 1]).powi(2)
                + (a[3 * k + 2] - b[3 * k + 2]).powi(2))
            .sqrt()
        })
        .sum::<f64>()
        / j as f64
}

/// A set's metrics. `None` where nothing was counted (no sample; no foot entry with w > 0).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Metrics {
    pub windows: usize,
    pub l2p: Option<f64>,
    pub mpjpe_cm: Option<f64>,
    pub npss: Option<f64>,
    pub skating: Option<f64>,
    pub skating_raw: Option<f64>,
    /// The root joint's position error, cm.
    pub root_cm: Option<f64>,
    /// Of the root's error on the ground plane, the part along the direction from the last context frame to
    /// the keyframe (ahead or behind: the pace), cm; windows that travel at least [`MIN_TRAVEL_CM`] only.
    pub root_along_cm: Option<f64>,
    /// The part across that direction (beside the ground truth's path), cm; the same windows.
    pub root_across_cm: Option<f64>,
    /// The along part with its sign, cm: positive when the root is on average ahead of the ground truth
    /// (a pace too fast), negative when behind; the same windows.
    pub root_ahead_cm: Option<f64>,
    /// MPJPE of the positions relative to the root, cm.
    pub local_mpjpe_cm: Option<f64>,
    /// L2P of the positions relative to the root ([`l2p_local`]).
    pub l2p_local: Option<f64>,
    /// The first generated frame's mean joint distance to the ground truth's next frame, cm.
    pub first_frame_cm: Option<f64>,
    /// The median angle of the root's world rotation error at the first generated frame, degrees.
    pub first_root_deg: Option<f64>,
    /// The network's own landing frame's mean joint distance to the target keyframe, cm (methods that
    /// generate it; with the landing warp it is 0).
    pub land_cm: Option<f64>,
    /// Of that landing frame, the root joint's distance to the keyframe's, cm.
    pub land_root_cm: Option<f64>,
}

impl MetricSums {
    pub fn add(&mut self, o: &MetricSums) {
        self.samples += o.samples;
        self.l2p.0 += o.l2p.0;
        self.l2p.1 += o.l2p.1;
        self.mpjpe.0 += o.mpjpe.0;
        self.mpjpe.1 += o.mpjpe.1;
        self.npss.0 += o.npss.0;
        self.npss.1 += o.npss.1;
        self.skating.0 += o.skating.0;
        self.skating.1 += o.skating.1;
        self.skating_raw.0 += o.skating_raw.0;
        self.skating_raw.1 += o.skating_raw.1;
        self.root.0 += o.root.0;
        self.root.1 += o.root.1;
        self.root_along_across.0 += o.root_along_across.0;
        self.root_along_across.1 += o.root_along_across.1;
        self.root_along_across.2 += o.root_along_across.2;
        self.root_along_across.3 += o.root_along_across.3;
        self.local.0 += o.local.0;
        self.local.1 += o.local.1;
        self.l2p_local.0 += o.l2p_local.0;
        self.l2p_local.1 += o.l2p_local.1;
        self.first.0 += o.first.0;
        self.first.1 += o.first.1;
        self.first_root_deg.extend_from_slice(&o.first_root_deg);
        self.land.0 += o.land.0;
        self.land.1 += o.land.1;
        self.land_root.0 += o.land_root.0;
        self.land_root.1 += o.land_root.1;
    }

    pub fn finish(&self) -> Metrics {
        let ratio = |s: f64, n: f64| (n > 0.0).then(|| s / n);
        Metrics {
            windows: self.samples,
            l2p: ratio(self.l2p.0, self.l2p.1 as f64),
            mpjpe_cm: ratio(self.mpjpe.0, self.mpjpe.1 as f64),
            npss: ratio(self.npss.0, self.npss.1),
            skating: ratio(self.skating.0, self.skating.1 as f64),
            skating_raw: ratio(self.skating_raw.0, self.skating_raw.1 as f64),
            root_cm: ratio(self.root.0, self.root.1 as f64),
            root_along_cm: ratio(self.root_along_across.0, self.root_along_across.3 as f64),
            root_across_cm: ratio(self.root_along_across.1, self.root_along_across.3 as f64),
            root_ahead_cm: ratio(self.root_along_across.2, self.root_along_across.3 as f64),
            local_mpjpe_cm: ratio(self.local.0, self.local.1 as f64),
            l2p_local: ratio(self.l2p_local.0, self.l2p_local.1 as f64),
            first_frame_cm: ratio(self.first.0, self.first.1 as f64),
            first_root_deg: median(&self.first_root_deg),
            land_cm: ratio(self.land.0, self.land.1 as f64),
            land_root_cm: ratio(self.land_root.0, self.land_root.1 as f64),
        }
    }
}
