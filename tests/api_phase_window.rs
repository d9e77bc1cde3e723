//! The context phases (`api::PhaseWindow`) on the shipped clips: the centred window (the reference protocol's)
//! reproduces the labels the trainers read (the shipped 2-part PAE over the whole clip, `Pae::label_sequence`);
//! the PAE run online (windows reflected at the last context frame), or extrapolating the phase of a causal
//! window's centre by the PAE's frequency, misses the last context frame's phase by a large fraction of its
//! size; the shipped bundle's context phase estimator, which reads the 10 context frames alone (the default),
//! comes far nearer.

use phasewise::api::{bridge, testing, Model, PhaseWindow};
use phasewise::data::features;
use phasewise::data::phase_labels::{phase_vector, wrap_half};
use phasewise::models::pae;
use phasewise::motion::bvh;
use std::path::Path;

#[test]
fn centred_phases_are_the_labels_and_the_estimator_is_far_nearer_them_than_the_pae_online() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (pae, p) = pae::load(&root.join("assets/models/pae-2part/model.safetensors")).unwrap();
    let shipped = Model::load(&root.join("assets/models/phasewise-2part")).unwrap();
    assert!(shipped.has_context_phase_estimator());
    let (m, fps) = (pae.config.channels, pae.config.fps);
    let w = pae.parts.len() * m;
    let (mut online, mut extrapolated, mut norm, mut worst_centred, mut n) = (0.0f64, 0.0f64, 0.0f64, 0.0f32, 0);
    let mut estimated = 0.0f64;
    let names = [
        "dataset-1_walk_normal_001.bvh",
        "dataset-2_walk_normal_013.bvh",
        "dataset-2_wave-left-hand_normal_001.bvh",
        "dataset-2_wave-right-hand_normal_001.bvh",
    ];
    for name in names {
        let clip = bvh::load(&root.join("assets/clips").join(name)).unwrap();
        let model = Model::from_bundle(testing::bundle_with_pae(&pae, &p, &clip, 1).unwrap()).unwrap();
        let b = bridge::bind(&model, clip.clone(), "context").unwrap();
        // The trainers' labels: the PAE over the whole clip, every frame from the window centred on it.
        let mo = b.motion();
        let facings = features::frame_facings(&mo.seq, mo.rig);
        let inputs: Vec<Vec<f32>> = pae
            .config
            .part_joints
            .iter()
            .map(|j| {
                let mut out = vec![0.0; j.len() * pae.config.input.per_joint() * mo.seq.frames];
                features::part_inputs(&mo.seq, mo.rig, &facings, j, pae.config.input, 0, mo.seq.frames, &mut out);
                out
            })
            .collect();
        let labels = pae.label_sequence(&p, &inputs, mo.seq.frames, &mut Vec::new());
        // (A, S, F) of frame t in label order (part-major).
        let at = |t: usize| {
            let pick = |v: &Vec<Vec<f32>>| {
                (0..pae.parts.len()).flat_map(|k| v[k][t * m..(t + 1) * m].to_vec()).collect::<Vec<f32>>()
            };
            (pick(&labels.amp), pick(&labels.shift), pick(&labels.freq))
        };
        let pv = |a: &[f32], s: &[f32]| {
            let mut o = vec![0.0f32; 2 * w];
            phase_vector(a, s, &mut o);
            o
        };
        let dist = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>().sqrt();
        for t in (60..clip.frames() - 31).step_by(10) {
            let (a, s, _) = at(t);
            let truth = pv(&a, &s);
            let centred = bridge::context_phases(&model, &b.motion(), t, 10, PhaseWindow::Centered);
            for (i, f) in (t - 9..=t).enumerate() {
                let (a, s, _) = at(f);
                let want = pv(&a, &s);
                let d = centred[i * 2 * w..(i + 1) * 2 * w]
                    .iter()
                    .zip(&want)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f32::max);
                worst_centred = worst_centred.max(d);
            }
            let on = bridge::context_phases(&model, &b.motion(), t, 10, PhaseWindow::Online);
            online += dist(&on[9 * 2 * w..], &truth);
            let sb = bridge::bind(&shipped, clip.clone(), "context").unwrap();
            let est = bridge::context_phases(&shipped, &sb.motion(), t, 10, PhaseWindow::Online);
            estimated += dist(&est[9 * 2 * w..], &truth);
            // The causal window ending at t is centred on t - 30; the PAE's model of it, A sin(2π(F τ + S)),
            // puts frame t at τ = 1 s.
            let (a0, s0, f0) = at(t - 30);
            let s_t: Vec<f32> = s0.iter().zip(&f0).map(|(s, f)| wrap_half(s + f * 30.0 / fps)).collect();
            extrapolated += dist(&pv(&a0, &s_t), &truth);
            norm += truth.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
            n += 1;
        }
    }
    let (on, ex, es) = (online / norm, extrapolated / norm, estimated / norm);
    eprintln!(
        "{n} last context frames: centred phases within {worst_centred:.1e} of the labels; online error {on:.2}, \
         extrapolated {ex:.2}, the estimator {es:.2} of the phase vector's size"
    );
    // The same windows through the same layers (only the batch composition differs).
    assert!(worst_centred < 1e-5, "centred phases differ from the labels by {worst_centred}");
    // docs/API.md and PhaseWindow's docs quote these as ~0.9 and ~0.7 (Bandai cache: 0.92, 0.67).
    assert!(on > 0.5, "online phases are only {on:.2} off: reconsider the default window");
    assert!(ex > 0.3, "extrapolated phases are only {ex:.2} off: an online estimate may be good enough");
    // On the Bandai test split the estimator is 0.34 off (`phasewise train context-phase`); these clips are
    // partly training data. The bound: at most half the PAE's online error, and under 0.5 of the size.
    assert!(es < 0.5 && es < 0.5 * on, "the estimator is {es:.2} off, the PAE online {on:.2}");
}
