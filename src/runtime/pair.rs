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
//! Protocol (robust to a busy machine, where the helper may not get a core for milliseconds): parts are
//! *claimed*, not assigned. The caller publishes the job (a type-erased `&dyn Fn(usize)`) and a ticket
//! `epoch << 8 | 0` (release), wakes the helper, and then claims parts itself (compare-and-swap on the ticket)
//! until none is left; the helper, once it runs, claims parts of the same epoch the same way. So if the helper
//! is late the caller simply runs every part (one-thread speed, never a wait for the scheduler), and the caller
//! only waits for parts the helper has claimed and is running. The caller returns when `finished == parts`
//! (acquire), so the borrowed job outlives every use, and the next epoch is published only after that.

use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

type Job = *const (dyn Fn(usize) + Sync);

struct Shared {
    /// `epoch << 8 | parts claimed so far`.
    ticket: AtomicU64,
    parts: AtomicU64,
    finished: AtomicU64,
    quit: AtomicBool,
    panicked: AtomicBool,
    /// Written by the caller before the ticket of its epoch is published; read by a claimer of that epoch.
    job: UnsafeCell<Option<Job>>,
}

// The job cell is only accessed under the ticket protocol above.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// One or two threads for a frame's sections.
pub struct Pair {
    shared: Arc<Shared>,
    helper: Option<JoinHandle<()>>,
    /// Sections run so far (for [`WARM_SECTIONS`]).
    sections: AtomicU64,
}

/// Sections at the start of a `Pair`'s life in which the caller lets the helper claim a part first (waiting
/// at most [`WARM_WAIT`] for it). Why: the kernels' thread-local scratch grows the first time a thread runs a
/// section, and parts of one section need the same scratch. If the helper is slow to wake, the caller claims
/// every part of the first frames, and the helper's scratch then grows in some later frame, the first time it
/// wins a claim: an allocation in the steady state. On the session-11 machine (AMD EPYC VM, where waking a
/// parked thread took 0.15-0.25 ms) `tests/runtime_alloc.rs` failed that way in 19 of 20 runs. 255 sections
/// cover the several frames of ~25 sections in which every section is first run.
const WARM_SECTIONS: u64 = 255;

/// The longest the caller waits for the helper in a warm-up section; past it the caller runs the parts itself
/// (a helper that gets no core must never stall the frame).
const WARM_WAIT: std::time::Duration = std::time::Duration::from_millis(20);

/// Spins (with `spin_loop` hints) of the idle helper before it parks: a few microseconds, about the gap between
/// two sections of a frame.
const SPINS: u32 = 4_000;

impl Shared {
    /// Claims the next part of `epoch`, if one is left.
    fn claim(&self, epoch: u64) -> Option<usize> {
        let mut cur = self.ticket.load(Ordering::Acquire);
        loop {
            // `parts` is stored before the epoch's ticket is published and read after it is acquired.
            if cur >> 8 != epoch || (cur & 0xFF) >= self.parts.load(Ordering::Relaxed) {
                return None;
            }
            match self.ticket.compare_exchange_weak(cur, cur + 1, Ordering::AcqRel, Ordering::Acquire) {
                Ok(_) => return Some((cur & 0xFF) as usize),
                Err(now) => cur = now,
            }
        }
    }

    /// Runs every part of `epoch` this thread can claim.
    fn work(&self, epoch: u64) {
        while let Some(i) = self.claim(epoch) {
            let job = unsafe { (*self.job.get()).expect("a job is published before its ticket") };
            let ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| unsafe { (*job)(i) })).is_ok();
            if !ok {
                self.panicked.store(true, Ordering::Relaxed);
            }
            self.finished.fetch_add(1, Ordering::AcqRel);
        }
    }
}

impl Pair {
    /// `threads` = 1 runs every section on the caller; 2 starts the helper thread.
    pub fn new(threads: usize) -> Pair {
        let shared = Arc::new(Shared {
            ticket: AtomicU64::new(0),
            parts: AtomicU64::new(0),
            finished: AtomicU64::new(0),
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
        Pair { shared, helper, sections: AtomicU64::new(0) }
    }

    pub fn threads(&self) -> usize {
        if self.helper.is_some() {
            2
        } else {
            1
        }
    }

    /// Runs `f(0..parts)` (`parts` <= 255; with one thread, in order on the caller) and returns when every
    /// part is done.
    pub fn run(&self, parts: usize, f: &(dyn Fn(usize) + Sync)) {
        let Some(helper) = &self.helper else {
            for t in 0..parts {
                f(t);
            }
            return;
        };
        if parts <= 1 {
            if parts == 1 {
                f(0);
            }
            return;
        }
        assert!(parts < 256, "Pair::run: at most 255 parts");
        let s = &*self.shared;
        // Erase the borrow's lifetime: claimers use the job only before they count it finished, and we wait
        // for every part to be finished before returning.
        let job: Job = unsafe { std::mem::transmute::<&(dyn Fn(usize) + Sync), &'static (dyn Fn(usize) + Sync)>(f) };
        unsafe { *s.job.get() = Some(job) };
        s.parts.store(parts as u64, Ordering::Relaxed);
        s.finished.store(0, Ordering::Relaxed);
        let epoch = (s.ticket.load(Ordering::Relaxed) >> 8) + 1;
        s.ticket.store(epoch << 8, Ordering::Release);
        helper.thread().unpark();
        if self.sections.fetch_add(1, Ordering::Relaxed) < WARM_SECTIONS {
            // Warm-up (see WARM_SECTIONS): wait until the helper has claimed a part of this epoch.
            let t0 = std::time::Instant::now();
            while s.ticket.load(Ordering::Acquire) & 0xFF == 0 && t0.elapsed() < WARM_WAIT {
                std::hint::spin_loop();
            }
        }
        s.work(epoch);
        let mut spins = 0u32;
        while s.finished.load(Ordering::Acquire) != parts as u64 {
            if spins < 1000 {
                std::hint::spin_loop();
                spins += 1;
            } else {
                std::thread::yield_now();
            }
        }
        if s.panicked.swap(false, Ordering::Relaxed) {
            panic!("the runtime's helper thread panicked in a parallel section");
        }
    }
}

fn helper_loop(s: &Shared) {
    let mut seen = 0u64;
    let mut spins = 0u32;
    loop {
        if s.quit.load(Ordering::Acquire) {
            return;
        }
        let epoch = s.ticket.load(Ordering::Acquire) >> 8;
        if epoch != seen {
            seen = epoch;
            s.work(epoch);
            spins = 0;
        } else if spins < SPINS {
            std::hint::spin_loop();
            spins += 1;
        } else {
            std::thread::park();
            spins = 0;
        }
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
    /// The raw pointer (for kernels that take one, e.g. a column range of a matrix).
    pub fn ptr(&self) -> *mut T {
        self.0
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
