//! The runtime computes what `SamplerState::step` computes (same weights, several steps, with and without
//! edits, batch 1 and B, 1 and 2 threads, both phase decoders), and its bf16 mode stays within a measured bound
//! of its f32 mode.
//!
//! Tolerances for f32, relative to the largest entry, per step. The runtime runs the same products in the same
//! order (one and two threads give identical results); what differs is (a) the LSTM gates' sigmoid/tanh (the
//! kernels' polynomial exp, about 1-2 ulp, against libm's in `nn::lstm`) and (b) for the weight-blended
//! experts, the order of the blend. Those ~1e-7 relative differences pass through 6 steps of a randomly
//! initialised recurrent network:
//! * pose and head (`F32_TOL`): measured worst 1.1e-6 (printed); 1e-5 leaves a factor ~10 while any real
//!   mistake (a wrong bias, a missed edit, a transposed weight) moves them by O(1e-2..1);
//! * phase (`PHASE_TOL`): the phase update's slerp normalises `m = (u1 + u2) / 2`, which amplifies its inputs'
//!   differences by `1 / |m|`; random weights give nearly opposite `u1, u2` now and then (measured worst
//!   5.3e-5 at paper size, batch 4). 1e-3 is still far below what a wrong update or a missed override gives
//!   (the override test sets whole parts to other values, O(1) relative).

mod runtime_support;

use phasewise::kernels::Par;
use phasewise::models::sampler::moe_step::MoeStep;
use phasewise::models::sampler::{PartEdits, PhaseDecoderKind, SamplerState};
use phasewise::runtime::{ExpertBlend, Precision, Runtime, RuntimeOptions};
use runtime_support::World;

const F32_TOL: f32 = 1e-5;
const PHASE_TOL: f32 = 1e-3;
const STEPS: usize = 6;

fn rel_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max) / scale
}

fn edits_for(step: usize, batch: usize) -> PartEdits {
    match step % 3 {
        0 => PartEdits::none(),
        // Per-part scales for all characters, and a style swap of part 1's phase.
        1 => PartEdits {
            amp_scale: vec![1.5, 0.5],
            freq_scale: vec![0.8, 1.3],
            phase_override: vec![None, Some((0..batch * 10).map(|i| 0.1 * (i as f32 - 4.0)).collect())],
        },
        // Per-character scales.
        _ => PartEdits {
            amp_scale: (0..2 * batch).map(|i| 0.5 + 0.25 * i as f32).collect(),
            freq_scale: (0..2 * batch).map(|i| 1.0 + 0.1 * i as f32).collect(),
            phase_override: vec![],
        },
    }
}

/// Steps the runtime and `SamplerState` side by side; returns the worst relative difference of pose and head,
/// and of the phase, over the steps.
fn compare(w: &World, opts: RuntimeOptions, with_edits: bool) -> (f32, f32) {
    let dec = MoeStep::new(&w.moe.decoder, &w.pose);
    let mut reference = SamplerState::start(
        &w.sampler,
        &w.p,
        &dec,
        &w.pd,
        &w.context,
        &w.context_phases,
        &w.target,
        w.len,
        &w.style,
        w.style_frames,
        &w.noise,
        w.batch,
    );
    let rt = Runtime::new(&w.sampler, &w.p, &w.moe.decoder, &w.pd, &w.pose, opts);
    let mut st = rt.start(&w.context, &w.context_phases, &w.target, w.len, &w.style, w.style_frames, &w.noise, w.batch);
    let s = w.sampler.config.state_dim;
    let (mut want, mut got) = (vec![0.0; w.batch * s], vec![0.0; w.batch * s]);
    let (mut worst, mut worst_phase) = (0.0f32, 0.0f32);
    for j in 0..STEPS {
        let e = if with_edits { edits_for(j, w.batch) } else { PartEdits::none() };
        reference.step(&e, &mut want);
        st.step(&e, &mut got);
        assert!(got.iter().all(|v| v.is_finite()), "step {j}: non-finite pose");
        worst = worst.max(rel_diff(&got, &want)).max(rel_diff(st.last_head(), reference.last_head()));
        worst_phase = worst_phase.max(rel_diff(st.phase(), &reference.phase));
        assert_eq!(st.done(), reference.done());
    }
    (worst, worst_phase)
}

fn opts(threads: usize, precision: Precision, blend: ExpertBlend) -> RuntimeOptions {
    RuntimeOptions { par: if threads == 1 { Par::Seq } else { Par::Rayon(threads) }, precision, blend }
}

#[test]
fn f32_runtime_equals_sampler_state() {
    let mut worst = 0.0f32;
    for kind in [PhaseDecoderKind::Rsmt, PhaseDecoderKind::Paper] {
        for &(batch, threads, edits, blend) in &[
            (1, 1, false, ExpertBlend::Outputs),
            (1, 2, true, ExpertBlend::Outputs),
            (1, 1, true, ExpertBlend::Weights),
            (1, 2, false, ExpertBlend::Weights),
            (3, 1, true, ExpertBlend::Outputs),
            (5, 2, true, ExpertBlend::Outputs),
        ] {
            let w = World::new("small", kind, batch, 4, 7 + batch as u64);
            let (d, dp) = compare(&w, opts(threads, Precision::F32, blend), edits);
            println!("{kind:?} B={batch} threads={threads} edits={edits} {blend:?}: worst relative difference {d:.2e} (phase {dp:.2e})");
            assert!(
                d <= F32_TOL,
                "{kind:?} B={batch} threads={threads} edits={edits} {blend:?}: {d:.2e} > {F32_TOL:.0e}"
            );
            assert!(dp <= PHASE_TOL, "{kind:?} B={batch} threads={threads} edits={edits} {blend:?}: phase {dp:.2e}");
            worst = worst.max(d);
        }
    }
    println!("worst over all f32 cases: {worst:.2e}");
}

/// With the offset encoder's pace input, whose weights a trained model has non-zero.
#[test]
fn f32_runtime_equals_sampler_state_with_the_pace_input() {
    for &(batch, threads) in &[(1, 1), (3, 2)] {
        let w = World::with_pace("small", PhaseDecoderKind::Rsmt, batch, 4, 11);
        assert_eq!(w.sampler.config.offset_dim(), w.sampler.config.state_dim + 2);
        let (d, dp) = compare(&w, opts(threads, Precision::F32, ExpertBlend::Outputs), true);
        println!("pace B={batch} threads={threads}: worst relative difference {d:.2e} (phase {dp:.2e})");
        assert!(d <= F32_TOL, "pace B={batch} threads={threads}: {d:.2e}");
        assert!(dp <= PHASE_TOL, "pace B={batch} threads={threads}: phase {dp:.2e}");
    }
}

/// The paper's shapes (LSTM 1024, decoder 1024, experts 512): batch 1 on 2 threads, batch 4 on 2 threads.
#[test]
fn f32_runtime_equals_sampler_state_at_paper_size() {
    for &(batch, edits) in &[(1, true), (4, false)] {
        let w = World::new("paper", PhaseDecoderKind::Rsmt, batch, 3, 3);
        let (d, dp) = compare(&w, opts(2, Precision::F32, ExpertBlend::Outputs), edits);
        println!("paper B={batch}: worst relative difference {d:.2e} (phase {dp:.2e})");
        assert!(d <= F32_TOL, "paper B={batch}: {d:.2e}");
        assert!(dp <= PHASE_TOL, "paper B={batch}: phase {dp:.2e}");
    }
}

/// bf16 weights (and activations narrowed per layer) against the f32 runtime. A bf16 value carries a relative
/// error of at most 2^-8 = 3.9e-3; a product of n terms with independent rounding errs by about that relative
/// to its typical magnitude, and ~12 layers stack per frame, partly averaging out. Measured on this world
/// (printed): 0.9e-3..1.3e-3 of the pose's largest entry after the first frame, 2.3e-3..3.4e-3 after six
/// (the recurrence feeds it back). `BF16_TOL` = 2e-2 allows ~6x that, while a wrong weight layout (garbage,
/// O(1) relative) or a dropped bias (O(0.1..1)) still fails.
#[test]
fn bf16_runtime_stays_near_f32() {
    const BF16_TOL: f32 = 2e-2;
    for kind in [PhaseDecoderKind::Rsmt, PhaseDecoderKind::Paper] {
        let w = World::new("small", kind, 1, 4, 5);
        let rt32 = Runtime::new(
            &w.sampler,
            &w.p,
            &w.moe.decoder,
            &w.pd,
            &w.pose,
            opts(1, Precision::F32, ExpertBlend::Outputs),
        );
        let rt16 = Runtime::new(
            &w.sampler,
            &w.p,
            &w.moe.decoder,
            &w.pd,
            &w.pose,
            opts(2, Precision::Bf16, ExpertBlend::Outputs),
        );
        let mut a = rt32.start(&w.context, &w.context_phases, &w.target, w.len, &w.style, w.style_frames, &w.noise, 1);
        let mut b = rt16.start(&w.context, &w.context_phases, &w.target, w.len, &w.style, w.style_frames, &w.noise, 1);
        let s = w.sampler.config.state_dim;
        let (mut pa, mut pb) = (vec![0.0; s], vec![0.0; s]);
        for j in 0..STEPS {
            let e = edits_for(j, 1);
            a.step(&e, &mut pa);
            b.step(&e, &mut pb);
            let d = rel_diff(&pb, &pa);
            println!("{kind:?} bf16 step {j}: relative difference from f32 {d:.2e}");
            assert!(d <= BF16_TOL, "{kind:?} step {j}: bf16 differs from f32 by {d:.2e} > {BF16_TOL}");
            assert!(d > 0.0, "bf16 mode gave exactly the f32 result: the bf16 weights are not in use");
        }
    }
}

/// A restart with another batch size reuses the state and gives what a fresh start gives.
#[test]
fn restart_equals_a_fresh_start() {
    let w1 = World::new("small", PhaseDecoderKind::Rsmt, 1, 4, 21);
    let w3 = World::new("small", PhaseDecoderKind::Rsmt, 3, 4, 22);
    let rt = Runtime::new(&w1.sampler, &w1.p, &w1.moe.decoder, &w1.pd, &w1.pose, RuntimeOptions::default());
    let s = w1.sampler.config.state_dim;
    let mut st = rt.start(&w1.context, &w1.context_phases, &w1.target, 4, &w1.style, w1.style_frames, &w1.noise, 1);
    let mut pose = vec![0.0; s];
    st.step(&PartEdits::none(), &mut pose);
    // Same weights (w1's), w3's batch-3 inputs.
    st.restart(&w3.context, &w3.context_phases, &w3.target, 4, &w3.style, w3.style_frames, &w3.noise, 3);
    let mut fresh = rt.start(&w3.context, &w3.context_phases, &w3.target, 4, &w3.style, w3.style_frames, &w3.noise, 3);
    let (mut a, mut b) = (vec![0.0; 3 * s], vec![0.0; 3 * s]);
    for _ in 0..3 {
        st.step(&PartEdits::none(), &mut a);
        fresh.step(&PartEdits::none(), &mut b);
        assert_eq!(a, b);
    }
}
