//! An opt-in tally of the GEMM calls a workload makes: per shape, how many calls and how many seconds.
//!
//! A training step is a few hundred products of a few dozen shapes plus everything between them; a
//! microbenchmark of one shape says nothing of which of them hold the step, or of how much time lies outside
//! the products. `phasewise bench train --gemm-profile` turns this on around a one-thread step and prints
//! the tally against the step's time.
//!
//! Off (the default) it costs one relaxed atomic load per call. On, each public entry point ([`crate::sgemm`]
//! and its `_isa` / `_with` forms, [`crate::gemm::sgemm_packed`], [`crate::gemm::sgemm_packed_cols`]) reads
//! the clock twice and takes a mutex once. Calls made by several threads at once add their own wall times,
//! so a tally of a multi-threaded run sums thread-seconds; measure one thread for a breakdown of a step.

use super::Trans;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Instant;

static ON: AtomicBool = AtomicBool::new(false);
static TALLY: Mutex<Option<HashMap<GemmShape, GemmTally>>> = Mutex::new(None);

/// Which algorithm served the call.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum GemmKind {
    /// Packed A and B, the blocked loops ([`crate::sgemm`] with `m, n > 1`).
    Blocked,
    /// The matrix-vector path ([`crate::sgemm`] with `m == 1`, or `n == 1` and A as stored).
    Gemv,
    /// B prepacked ([`crate::gemm::sgemm_packed`], [`crate::gemm::sgemm_packed_cols`]: `n` is the columns
    /// of that call).
    Prepacked,
}

impl GemmKind {
    pub fn name(self) -> &'static str {
        match self {
            GemmKind::Blocked => "blocked",
            GemmKind::Gemv => "gemv",
            GemmKind::Prepacked => "prepacked",
        }
    }
}

/// One call's shape: `C (m x n) = op(A) (m x k) op(B) (k x n)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct GemmShape {
    pub kind: GemmKind,
    pub ta: Trans,
    pub tb: Trans,
    pub m: usize,
    pub n: usize,
    pub k: usize,
}

impl GemmShape {
    /// Floating-point operations of one call (2 per multiply-add).
    pub fn flops(&self) -> f64 {
        2.0 * self.m as f64 * self.n as f64 * self.k as f64
    }
}

/// What the calls of one shape added up to.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GemmTally {
    pub calls: u64,
    pub seconds: f64,
}

/// Starts (`true`) or stops tallying. Starting does not clear what was tallied; [`take`] does.
pub fn set_enabled(on: bool) {
    ON.store(on, Ordering::Relaxed);
}

/// Everything tallied since the last `take`, the most time first; clears the tally.
pub fn take() -> Vec<(GemmShape, GemmTally)> {
    let mut v: Vec<_> = lock().take().unwrap_or_default().into_iter().collect();
    v.sort_by(|a, b| b.1.seconds.total_cmp(&a.1.seconds).then(a.0.cmp(&b.0)));
    v
}

fn lock() -> std::sync::MutexGuard<'static, Option<HashMap<GemmShape, GemmTally>>> {
    // A panic while holding the lock leaves only counters behind: they are still usable.
    TALLY.lock().unwrap_or_else(|e| e.into_inner())
}

/// The clock at the start of a call, when tallying.
#[inline]
pub(crate) fn start() -> Option<Instant> {
    if ON.load(Ordering::Relaxed) {
        Some(Instant::now())
    } else {
        None
    }
}

/// Adds the call begun at `t0` (no-op when [`start`] gave `None`).
#[inline]
pub(crate) fn record(t0: Option<Instant>, shape: impl FnOnce() -> GemmShape) {
    if let Some(t0) = t0 {
        let dt = t0.elapsed().as_secs_f64();
        let mut g = lock();
        let e = g.get_or_insert_with(HashMap::new).entry(shape()).or_default();
        e.calls += 1;
        e.seconds += dt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{sgemm, Par};

    /// Calls made while tallying are counted under their shape and kind, calls made before or after are not,
    /// and `take` empties the tally. The tally is process-wide and other tests run at the same time, so
    /// their calls may land in it too: the test looks only at its own shapes, which no other test uses.
    #[test]
    fn counts_calls_by_shape_only_while_enabled() {
        let (m, n, k) = (7, 9, 13);
        let a = vec![1.0f32; m * k];
        let b = vec![1.0f32; k * n];
        let mut c = vec![0.0f32; m * n];
        let mut y = vec![0.0f32; n];
        sgemm(Par::Seq, Trans::N, Trans::N, m, n, k, 1.0, &a, k, &b, n, 0.0, &mut c, n);
        set_enabled(true);
        for _ in 0..3 {
            sgemm(Par::Seq, Trans::N, Trans::N, m, n, k, 1.0, &a, k, &b, n, 0.0, &mut c, n);
        }
        sgemm(Par::Seq, Trans::N, Trans::N, 1, n, k, 1.0, &a, k, &b, n, 0.0, &mut y, n);
        set_enabled(false);
        sgemm(Par::Seq, Trans::N, Trans::N, m, n, k, 1.0, &a, k, &b, n, 0.0, &mut c, n);
        let t = take();
        let blocked = GemmShape { kind: GemmKind::Blocked, ta: Trans::N, tb: Trans::N, m, n, k };
        let gemv = GemmShape { kind: GemmKind::Gemv, m: 1, ..blocked };
        let calls = |s: GemmShape| t.iter().find(|e| e.0 == s).map(|e| e.1.calls);
        assert_eq!(calls(blocked), Some(3), "{t:?}");
        assert_eq!(calls(gemv), Some(1), "{t:?}");
        assert!(t.iter().all(|e| e.1.seconds >= 0.0 && e.1.seconds.is_finite()));
        assert!(take().iter().all(|e| e.0 != blocked && e.0 != gemv), "take clears the tally");
        assert_eq!(c[0], k as f32, "the product itself is unchanged");
    }
}
