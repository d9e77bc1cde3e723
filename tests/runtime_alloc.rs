//! The runtime's steady-state frame does not touch the heap: a counting global allocator wraps the
//! system one for this test binary. It counts allocations on every thread while armed (the runtime's helper
//! thread included, which is why the test runs the frames itself and arms the counter only around them); the
//! harness's own threads are idle then (a single test in this binary).

mod runtime_support;

use phasewise::kernels::Par;
use phasewise::models::sampler::{PartEdits, PhaseDecoderKind};
use phasewise::runtime::{ExpertBlend, Precision, Runtime, RuntimeOptions};
use runtime_support::World;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
static ARMED: AtomicBool = AtomicBool::new(false);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ARMED.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ARMED.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn count(f: impl FnOnce()) -> usize {
    let before = ALLOCS.load(Ordering::SeqCst);
    ARMED.store(true, Ordering::SeqCst);
    f();
    ARMED.store(false, Ordering::SeqCst);
    ALLOCS.load(Ordering::SeqCst) - before
}

#[test]
fn steady_state_frames_do_not_allocate() {
    // The counter must see allocations at all, or the zeros below would prove nothing.
    assert!(count(|| drop(std::hint::black_box(vec![1u8; 64]))) > 0, "the counting allocator does not count");
    let edits =
        PartEdits { amp_scale: vec![1.2, 0.8], freq_scale: vec![], phase_override: vec![None, Some(vec![0.1; 10])] };
    for kind in [PhaseDecoderKind::Rsmt, PhaseDecoderKind::Paper] {
        for &(batch, threads, precision, blend) in &[
            (1, 1, Precision::F32, ExpertBlend::Outputs),
            (1, 2, Precision::F32, ExpertBlend::Outputs),
            (1, 2, Precision::F32, ExpertBlend::Weights),
            (1, 2, Precision::Bf16, ExpertBlend::Outputs),
            (4, 1, Precision::F32, ExpertBlend::Outputs),
            (4, 2, Precision::F32, ExpertBlend::Outputs),
        ] {
            let w = World::new("small", kind, batch, 30, 1);
            let par = if threads == 1 { Par::Seq } else { Par::Rayon(2) };
            let rt = Runtime::new(
                &w.sampler,
                &w.p,
                &w.moe.decoder,
                &w.pd,
                &w.pose,
                RuntimeOptions { par, precision, blend },
            );
            let mut st =
                rt.start(&w.context, &w.context_phases, &w.target, w.len, &w.style, w.style_frames, &w.noise, batch);
            let mut pose = vec![0.0; batch * w.sampler.config.state_dim];
            let e = if batch == 1 { edits.clone() } else { PartEdits::none() };
            // Warm-up frames: thread-local GEMM packing buffers grow here.
            for _ in 0..3 {
                st.step(&e, &mut pose);
            }
            let n = count(|| {
                for _ in 0..20 {
                    st.step(&e, &mut pose);
                }
            });
            assert_eq!(
                n, 0,
                "{kind:?} B={batch} threads={threads} {precision:?} {blend:?}: 20 frames allocated {n} times"
            );
            assert!(pose.iter().all(|v| v.is_finite()));
        }
    }
}
