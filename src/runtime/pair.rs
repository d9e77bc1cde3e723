//! The runtime's own two-way split: the calling thread and one helper thread run `f(0)` and `f(1)` of a
//! parallel section and meet at its end. One section per layer, so a frame is a sequence of sections with a
//! join between each (never two levels: the kernels inside a section run `Par::Seq`).
//!
//! Why not rayon: a `rayon::join` from outside the pool pushes the job onto the pool's injector queue, which
//! allocates a block every 63 pushes (a frame makes ~25 sections, so that is an allocation every few frames,
//! and the issue asks for none); and from inside the pool the kernels' no-nesting rule runs everything
//! sequentially. A dedicated helper also wakes faster: it spins briefly on an atomic between sections (a
//! frame's sections follow each other within microseconds) and parks when idle.
//!
//! Protocol: the caller publishes the job (a type-erased `&dyn Fn(usize)`) and bumps `epoch` (release); the
//! helper sees the new epoch (acquire), runs part 1 and stores `done = epoch` (release); the caller runs part 0
//! and waits for `done == epoch` (acquire) before it returns, so the borrowed job outlives its use.

use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

type Job = *const (dyn Fn(usize) + Sync);

struct Shared {
    epoch: AtomicU64,
    done: AtomicU64,
    quit: AtomicBool,
    panicked: AtomicBool,
    /// Written by the caller before `epoch` is bumped, read by the helper after it sees the bump.
    job: UnsafeCell<Option<Job>>,
}

// The job cell is only accessed under the epoch protocol above.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// One or two threads for a frame's sections.
pub struct Pair {
    shared: Arc<Shared>,
    helper: Option<JoinHandle<()>>,
}

/// Spins (with `spin_loop` hints) before a waiting side parks or yields: about 20-50 us on this CPU, longer
/// than the gap between two sections of a frame, far shorter than the gap between frames of a game loop.
const SPINS: u32 = 20_000;

impl Pair {
    /// `threads` = 1 runs every section on the caller; 2 starts the helper thread.
    pub fn new(threads: usize) -> Pair {
        let shared = Arc::new(Shared {
            epoch: AtomicU64::new(0),
            done: AtomicU64::new(0),
            quit: AtomicBool::new(false),
            panicked: AtomicBool::new(false),
            job: UnsafeCell::new(None),
        });
        let helper = (threads >= 2).then(|| {
            let s = Arc::clone(&shared);
            std::thread::Builder::new()
                .name("phasewise-runtime".into())
                .spawn(move || helper_loop(&s))
                .expect("could not start the runtime's helper thread")
        });
        Pair { shared, helper }
    }

    pub fn threads(&self) -> usize {
        if self.helper.is_some() {
            2
        } else {
            1
        }
    }

    /// Runs `f(0..parts)` with `parts` in 1..=2 (more than [`threads`](Self::threads) runs sequentially) and
    /// returns when every part is done.
    pub fn run(&self, parts: usize, f: &(dyn Fn(usize) + Sync)) {
        let Some(helper) = &self.helper else {
            for t in 0..parts {
                f(t);
            }
            return;
        };
        if parts <= 1 {
            f(0);
            return;
        }
        let s = &*self.shared;
        // Erase the borrow's lifetime: the helper uses the job only until it stores `done`, and we wait for that.
        let job: Job = unsafe { std::mem::transmute::<&(dyn Fn(usize) + Sync), &'static (dyn Fn(usize) + Sync)>(f) };
        unsafe { *s.job.get() = Some(job) };
        let epoch = s.epoch.load(Ordering::Relaxed) + 1;
        s.epoch.store(epoch, Ordering::Release);
        helper.thread().unpark();
        f(0);
        let mut spins = 0u32;
        while s.done.load(Ordering::Acquire) != epoch {
            if spins < SPINS {
                std::hint::spin_loop();
                spins += 1;
            } else {
                std::thread::yield_now();
            }
        }
        if s.panicked.load(Ordering::Relaxed) {
            panic!("the runtime's helper thread panicked in a parallel section");
        }
    }
}

fn helper_loop(s: &Shared) {
    let mut seen = 0u64;
    loop {
        let mut spins = 0u32;
        let epoch = loop {
            if s.quit.load(Ordering::Acquire) {
                return;
            }
            let e = s.epoch.load(Ordering::Acquire);
            if e != seen {
                break e;
            }
            if spins < SPINS {
                std::hint::spin_loop();
                spins += 1;
            } else {
                std::thread::park();
            }
        };
        seen = epoch;
        let job = unsafe { (*s.job.get()).expect("a job is published before the epoch moves") };
        let ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| unsafe { (*job)(1) })).is_ok();
        if !ok {
            s.panicked.store(true, Ordering::Relaxed);
        }
        s.done.store(epoch, Ordering::Release);
    }
}

impl Drop for Pair {
    fn drop(&mut self) {
        if let Some(h) = self.helper.take() {
            self.shared.quit.store(true, Ordering::Release);
            h.thread().unpark();
            let _ = h.join();
        }
    }
}

/// A raw pointer that may cross to the helper: the parts of a section write disjoint ranges through it.
#[derive(Clone, Copy)]
pub(crate) struct SendPtr<T>(pub *mut T);
unsafe impl<T> Send for SendPtr<T> {}
unsafe impl<T> Sync for SendPtr<T> {}

impl<T> SendPtr<T> {
    pub fn new(s: &mut [T]) -> Self {
        SendPtr(s.as_mut_ptr())
    }
    /// `len` elements from `start`.
    ///
    /// # Safety
    /// The range must be inside the slice this came from, and no other live reference may overlap it.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn slice(&self, start: usize, len: usize) -> &mut [T] {
        unsafe { std::slice::from_raw_parts_mut(self.0.add(start), len) }
    }
}
