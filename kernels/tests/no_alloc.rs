//! Steady-state kernel calls do not touch the heap (per-frame inference must not allocate).
//! A counting global allocator wraps the system one for this test binary only. It counts only allocations made
//! by the thread under test (a `Par::Seq` call runs entirely on it): the test harness's own threads allocate
//! at times of their own, which made a process-wide count flaky on a loaded machine.

use phasewise_kernels::gemm::{sgemm, Trans};
use phasewise_kernels::Par;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // const-initialised: reading it never allocates (so the allocator may consult it).
    static COUNT_HERE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn note_alloc() {
    if COUNT_HERE.with(|c| c.get()) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note_alloc();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        note_alloc();
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The shapes one inference frame and one training step run: batch-1 gemv (both forms), batch-32 GEMM (NT,
/// TN, NN) and a strided-vector gemv that uses the per-thread copy buffer.
fn frame(a: &[f32], b: &[f32], c: &mut [f32], v: &mut [f32]) {
    let (m, n, k) = (32, 512, 222);
    sgemm(Par::Seq, Trans::N, Trans::T, 1, n, k, 1.0, a, k, b, k, 0.0, c, n);
    sgemm(Par::Seq, Trans::N, Trans::N, 1, k, n, 1.0, a, n, b, k, 0.0, c, k);
    sgemm(Par::Seq, Trans::N, Trans::T, m, n, k, 1.0, a, k, b, k, 0.0, c, n);
    sgemm(Par::Seq, Trans::T, Trans::N, n, k, m, 1.0, b, n, a, k, 1.0, c, k);
    sgemm(Par::Seq, Trans::N, Trans::N, m, k, n, 1.0, a, n, b, k, 0.0, c, k);
    sgemm(Par::Seq, Trans::N, Trans::N, n, 1, k, 1.0, b, k, a, 3, 0.0, c, 1);
    phasewise_kernels::vec::tanh_fwd(&a[..4096], &mut v[..4096]);
    phasewise_kernels::vec::softmax_rows(&mut v[..4096], 8);
}

#[test]
fn steady_state_does_not_allocate() {
    let a = vec![0.25f32; 512 * 512];
    let b = vec![0.5f32; 512 * 512];
    let mut c = vec![0.0f32; 512 * 512];
    let mut v = vec![0.0f32; 4096];
    COUNT_HERE.with(|c| c.set(true));
    let warm_before = ALLOCS.load(Ordering::Relaxed);
    frame(&a, &b, &mut c, &mut v); // warm-up: thread-local scratch grows here
                                   // The counter must see allocations at all, or the zero below would prove nothing.
    assert!(ALLOCS.load(Ordering::Relaxed) > warm_before, "the warm-up frame should have grown the scratch buffers");
    let before = ALLOCS.load(Ordering::Relaxed);
    for _ in 0..5 {
        frame(&a, &b, &mut c, &mut v);
    }
    let after = ALLOCS.load(Ordering::Relaxed);
    assert_eq!(after - before, 0, "kernel calls allocated {} times in steady state", after - before);
}
