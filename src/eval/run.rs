//! Scoring: one sample's prediction against its ground truth, and every (method, set, length) of a plan.
//!
//! Per sample: FK of the L predicted and L GT poses with the sample's body; positions and rotations put
//! in the GT window's facing frame (frame 9) so L2P's per-axis sigma applies as in training; L2P, MPJPE,
//! NPSS (quaternions sign-continuous from the faced last context frame) and skating (the last context frame
//! then the L frames: L velocities, each at a generated frame). The ground truth itself is scored as the
//! `ground_truth` row: 0 on every error metric, and the data's own skating level. Skating heights are
//! taken from one ground plane per sample ([`skating_ground`]).

use super::method::{Inbetweener, MethodSpec, Query};
use super::metrics::{self, MetricSums, Metrics, SKATING_H_CM};
use super::pose::Pose;
use super::protocol::{L2pNorm, Sample, TestSet};
use crate::data::window::EVAL_CONTEXT;
use crate::data::PartInfo;
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Faced global positions (T, J, 3) and quaternions (T, J, 4) of poses.
fn faced(sample: &Sample, poses: &[Pose]) -> (Vec<f64>, Vec<f64>) {
    let mut pos = Vec::with_capacity(poses.len() * sample.body.joints() * 3);
    let mut rot = Vec::with_capacity(poses.len() * sample.body.joints() * 4);
    for p in poses {
        let g = sample.body.fk(p);
        for (q, x) in g.rot.iter().zip(&g.pos) {
            let x = sample.facing.pos(x);
            let q = sample.facing.rot(q);
            pos.extend([x.x, x.y, x.z]);
            rot.extend([q.w, q.i, q.j, q.k]);
        }
    }
    (pos, rot)
}

/// The ground height (cm) the skating metric measures every foot joint against: the lowest of the foot
/// joints' floor estimates (the data module's 5th percentile of each joint's GT height), i.e. where the
/// lowest joint (the toes) stands when planted. One plane for all foot joints, as RSMT's raw |y| is: on
/// 100STYLE the planted toes stand 0.6-1.0 cm up and the ankles 11-12 cm, so only toes ever get w > 0
/// there; per-joint floors would also count Bandai's ankles (w > 0 on ~75% of their GT frames).
pub fn skating_ground(foot_floors: &[f64]) -> f64 {
    foot_floors.iter().copied().fold(f64::INFINITY, f64::min)
}

/// Every metric of one sample. `pred` must hold exactly L poses; `cos` is `metrics::cos_table(L)`.
pub fn score(sample: &Sample, pred: &[Pose], norm: &L2pNorm, cos: &[f64]) -> MetricSums {
    let l = sample.length;
    assert_eq!(pred.len(), l, "score: the method returned {} poses for a transition of {l}", pred.len());
    let j_n = sample.body.joints();
    let (gt_pos, mut gt_rot) = faced(sample, sample.truth());
    let (pr_pos, mut pr_rot) = faced(sample, pred);
    let (last_pos, last_rot) = faced(sample, &sample.context()[EVAL_CONTEXT - 1..]);
    metrics::continuous_from(&last_rot, &mut gt_rot);
    metrics::continuous_from(&last_rot, &mut pr_rot);
    // Skating over [last context, generated frames]: the first velocity is the step into frame 10.
    let mut skate_pos = last_pos.clone();
    skate_pos.extend_from_slice(&pr_pos);
    let feet = &sample.body.rig.feet;
    let zeros = vec![0.0; feet.len()];
    let ground = vec![skating_ground(&sample.body.foot_floors); feet.len()];
    let r = sample.body.rig.root;
    let (root, local) = metrics::root_and_local(&pr_pos, &gt_pos, j_n, r);
    let (target_pos, _) = faced(sample, std::slice::from_ref(sample.target()));
    let root_of = |pos: &[f64]| [pos[3 * r], pos[3 * r + 1], pos[3 * r + 2]];
    let root_along_across = metrics::root_along_across(
        &pr_pos,
        &gt_pos,
        j_n,
        r,
        root_of(&last_pos),
        root_of(&target_pos),
        metrics::MIN_TRAVEL_CM,
    );
    MetricSums {
        samples: 1,
        l2p: metrics::l2p(&pr_pos, &gt_pos, &norm.inv_std),
        mpjpe: metrics::mpjpe(&pr_pos, &gt_pos),
        npss: metrics::npss(&pr_rot, &gt_rot, l, j_n * 4, cos),
        skating: metrics::skating(&skate_pos, j_n, feet, &ground, SKATING_H_CM),
        skating_raw: metrics::skating(&skate_pos, j_n, feet, &zeros, SKATING_H_CM),
        root,
        root_along_across,
        local,
        l2p_local: metrics::l2p_local(&pr_pos, &gt_pos, &norm.inv_std, sample.body.rig.root),
        first: (metrics::mean_joint_distance(&pr_pos[..j_n * 3], &gt_pos[..j_n * 3]), 1),
        first_root_deg: vec![{ pred[0].local[r].angle_to(&sample.truth()[0].local[r]).to_degrees() }],
        land: (0.0, 0),
        land_root: (0.0, 0),
    }
}

/// The landing metrics of one sample, as (sum, samples) pairs: the mean joint distance (cm) of the pose a
/// method generated onto the target keyframe from the keyframe itself, and its root joint's distance alone
/// (how much of the miss is the root's path rather than the pose).
pub fn landing_sums(sample: &Sample, landing: &Pose) -> ((f64, usize), (f64, usize)) {
    let (got, want) = (sample.body.fk(landing).pos, sample.body.fk(sample.target()).pos);
    let flat = |p: &[nalgebra::Vector3<f64>]| p.iter().flat_map(|x| [x.x, x.y, x.z]).collect::<Vec<f64>>();
    let r = sample.body.rig.root;
    ((metrics::mean_joint_distance(&flat(&got), &flat(&want)), 1), ((got[r] - want[r]).norm(), 1))
}

/// One line of the results (one JSON object of `phasewise eval --json`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Row {
    /// The method's kind (`method::KINDS`), or [`GROUND_TRUTH`].
    pub method: String,
    /// A phasewise bundle's parts; None (JSON null) for the other methods.
    pub parts: Option<usize>,
    /// The corrections on the model's frames, in the order they run (`api::Corrections::names`); empty for
    /// the network alone and for every baseline.
    pub corrections: Vec<String>,
    pub set: String,
    pub length: usize,
    /// The set's context-phase mode (`protocol::ContextPhases::label`): rows of two modes do not compare.
    pub context_phases: &'static str,
    #[serde(flatten)]
    pub metrics: Metrics,
}

impl Row {
    /// The row's name in reports (`method::label`: `phasewise 2-part + track+land`).
    pub fn label(&self) -> String {
        let c: Vec<&str> = self.corrections.iter().map(String::as_str).collect();
        super::method::label(&self.method, self.parts, &c)
    }
}

pub const GROUND_TRUTH: &str = "ground_truth";

/// Scores `method` (None: the ground truth) on every sample of every set, one row per (set, length).
/// `tick` is called once per sample scored. One instance: its windows run in order on this thread (the
/// scoring of the ground truth is spread over rayon's pool); for a learned model use [`evaluate_workers`].
pub fn evaluate(
    method: Option<&mut (dyn Inbetweener + Send)>, sets: &[TestSet], parts: &BTreeMap<String, Vec<PartInfo>>,
    norm: &L2pNorm, seed: u64, tick: &(dyn Fn() + Sync),
) -> Vec<Row> {
    match method {
        Some(m) => evaluate_workers(&mut [m], sets, parts, norm, seed, tick),
        None => {
            let mut rows = Vec::new();
            for set in sets {
                for (&l, samples) in &set.samples {
                    let cos = metrics::cos_table(l);
                    // Scored in parallel, summed in sample order: the same numbers for any thread count.
                    let per: Vec<MetricSums> = samples
                        .par_iter()
                        .map(|s| {
                            let m = score(s, s.truth(), norm, &cos);
                            tick();
                            m
                        })
                        .collect();
                    rows.push(row(None, set, l, &per));
                }
            }
            rows
        }
    }
}

/// The row of `spec` (None: the ground truth).
fn row(spec: Option<&MethodSpec>, set: &TestSet, length: usize, per: &[MetricSums]) -> Row {
    let mut sum = MetricSums::default();
    per.iter().for_each(|m| sum.add(m));
    Row {
        method: spec.map_or(GROUND_TRUTH, |s| s.kind.name()).to_string(),
        parts: spec.and_then(|s| s.parts),
        corrections: spec.map_or_else(Vec::new, |s| s.correction_names().iter().map(|c| c.to_string()).collect()),
        set: set.name.clone(),
        length,
        context_phases: set.context_phases.label(),
        metrics: sum.finish(),
    }
}

/// Scores one method with several instances of it (one per worker thread, e.g. one per `--threads`): worker
/// w infills and scores samples w, w + n, w + 2n, ... of each (set, length), so a learned model runs over
/// the windows in parallel with ONE level of parallelism (each instance should run its own maths on one
/// thread). Sample i gets the seed `seed ^ i` whichever worker runs it, and the sums are added in sample
/// order, so the rows are identical for any number of workers. Every instance must be the same method
/// (the first one's spec labels the rows).
pub fn evaluate_workers(
    workers: &mut [&mut (dyn Inbetweener + Send)], sets: &[TestSet], parts: &BTreeMap<String, Vec<PartInfo>>,
    norm: &L2pNorm, seed: u64, tick: &(dyn Fn() + Sync),
) -> Vec<Row> {
    assert!(!workers.is_empty(), "evaluate_workers: no method instance");
    let spec = workers[0].spec();
    assert!(workers.iter().all(|w| w.spec() == spec), "evaluate_workers: the instances are different methods");
    let n = workers.len();
    let mut rows = Vec::new();
    for set in sets {
        for (&l, samples) in &set.samples {
            let cos = metrics::cos_table(l);
            let mut per: Vec<Option<MetricSums>> = vec![None; samples.len()];
            let parts_of: Vec<Vec<(usize, MetricSums)>> = std::thread::scope(|scope| {
                let handles: Vec<_> = workers
                    .iter_mut()
                    .enumerate()
                    .map(|(w, m)| {
                        let cos = &cos;
                        scope.spawn(move || {
                            // As in training: subnormals cost a microcode assist each (`fpenv`).
                            let _flush = crate::kernels::fpenv::FlushDenormals::new();
                            (w..samples.len())
                                .step_by(n)
                                .map(|i| {
                                    let s = &samples[i];
                                    let q = Query {
                                        body: &s.body,
                                        parts,
                                        context: s.context(),
                                        target: s.target(),
                                        length: l,
                                        style: &s.style_clip,
                                        seed: seed ^ (i as u64),
                                        lead: s.lead_for(set.context_phases),
                                    };
                                    let pred = m.infill(&q);
                                    let mut sums = score(s, &pred, norm, cos);
                                    if let Some(land) = m.landing() {
                                        (sums.land, sums.land_root) = landing_sums(s, &land);
                                    }
                                    tick();
                                    (i, sums)
                                })
                                .collect()
                        })
                    })
                    .collect();
                handles.into_iter().map(|h| h.join().expect("an evaluation worker panicked")).collect()
            });
            for (i, m) in parts_of.into_iter().flatten() {
                per[i] = Some(m);
            }
            let per: Vec<MetricSums> = per.into_iter().map(|m| m.expect("every sample scored")).collect();
            rows.push(row(Some(&spec), set, l, &per));
        }
    }
    rows
}
