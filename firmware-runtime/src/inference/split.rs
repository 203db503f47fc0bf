//! Helper threads that share the arena's large matrix products ([`SplitPool`]).
//!
//! A product `C = A · B` against a packed `B` ([`PackedB`]) is cut into contiguous ranges of
//! its 16-column panels, one per thread: the calling thread takes the first range and each
//! helper one of the others. Every column is summed by the same kernel in the same order as in
//! one whole run ([`PackedB::run_panels`]), so a split product is bit-identical to an unsplit
//! one. Products of many rows and few panels (a convolution's im2col product) are cut by rows
//! instead, with the same property.
//!
//! The helpers are spawned once ([`SplitPool::new`]); a product posts one task (a borrowed
//! closure, [`SplitPool::run_parts`]) and wakes them, so a run allocates nothing (`tests/zero_alloc_arena_runs.rs`).
//! A helper spins for [`SPIN`] after its last job (the gaps between one run's products are
//! shorter), then parks until the next one: an idle pool costs no CPU.

use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::gemm::{Epilogue, PackedB, Strides};

/// Most threads a pool runs (the caller included).
pub const MAX_THREADS: usize = 16;

/// Fewest multiply-adds (`m * k * n`) for which a product is split: below this the hand-off
/// (~ a few µs) costs more than the half it saves.
pub const MIN_SPLIT_MACS: usize = 1 << 20;

/// How long an idle helper spins before it parks.
pub const SPIN: Duration = Duration::from_micros(200);

/// Why a pool could not be made.
#[derive(Debug, thiserror::Error)]
pub enum SplitError {
    /// The thread count is out of range.
    #[error("{threads} inference threads: use 1 to {MAX_THREADS} (1 runs every product on the calling thread)")]
    Threads {
        /// Threads asked for.
        threads: usize,
    },
    /// The OS refused a thread.
    #[error("cannot start an inference helper thread: {0}")]
    Spawn(#[from] std::io::Error),
}

/// The task the helpers run: part `t` of `parts` (a borrowed closure with its lifetime erased;
/// the poster waits for every part before the borrow ends).
type Task = *const (dyn Fn(usize, usize) + Sync);

/// A pointer the parts of one task share; each part touches only its own elements.
#[derive(Clone, Copy)]
pub struct SharedPtr<T>(pub *mut T);

// SAFETY: the parts of a task write disjoint elements (the caller's contract where it is used).
unsafe impl<T> Sync for SharedPtr<T> {}
unsafe impl<T> Send for SharedPtr<T> {}

impl<T> SharedPtr<T> {
    /// The pointer (a method, so that closures capture the whole `Sync` wrapper).
    pub fn get(&self) -> *mut T {
        self.0
    }
}

/// [`PackedB::run`] cut into part `t` of `parts`: by column panels, or by rows.
///
/// # Safety
/// As [`PackedB::run`].
#[allow(clippy::too_many_arguments)]
unsafe fn product_part(t: usize, parts: usize, by_rows: bool, b: &PackedB, m: usize, a: *const f32, a_st: Strides, c: *mut f32, c_st: Strides, epi: Epilogue<'_>) {
    if by_rows {
        let r = share(m, parts, t);
        if !r.is_empty() {
            // SAFETY: rows r of A and C (disjoint between parts).
            unsafe { b.run_panels(0..b.panels(), r.len(), a.add(r.start * a_st.row), a_st, c.add(r.start * c_st.row), c_st, epi) };
        }
    } else {
        let r = share(b.panels(), parts, t);
        if !r.is_empty() {
            // SAFETY: the columns of panels r of C (disjoint between parts).
            unsafe { b.run_panels(r, m, a, a_st, c, c_st, epi) };
        }
    }
}

/// Part `t` of `0..n` cut into `parts` contiguous ranges (the first ones one longer).
pub fn share(n: usize, parts: usize, t: usize) -> std::ops::Range<usize> {
    let (q, r) = (n / parts, n % parts);
    let start = t * q + t.min(r);
    start..start + q + usize::from(t < r)
}

struct Shared {
    job: UnsafeCell<Option<Task>>,
    /// Jobs posted so far (a helper runs one when this moves past the last it saw).
    posted: AtomicU64,
    /// Helpers done with the current job.
    done: AtomicUsize,
    stop: AtomicBool,
}

// SAFETY: `job` is written only by the poster while no helper reads it (between `done`
// reaching the helper count and the next `posted` increment), and read by helpers only after
// they see `posted` move (release/acquire).
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// The calling thread plus `threads - 1` helpers that split large products.
pub struct SplitPool {
    shared: Arc<Shared>,
    helpers: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for SplitPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SplitPool").field("threads", &self.threads()).finish()
    }
}

impl SplitPool {
    /// A pool of `threads` (the caller and `threads - 1` helpers, started now).
    pub fn new(threads: usize) -> Result<Self, SplitError> {
        if !(1..=MAX_THREADS).contains(&threads) {
            return Err(SplitError::Threads { threads });
        }
        let shared = Arc::new(Shared { job: UnsafeCell::new(None), posted: AtomicU64::new(0), done: AtomicUsize::new(0), stop: AtomicBool::new(false) });
        let mut pool = SplitPool { shared, helpers: Vec::with_capacity(threads - 1) };
        for t in 1..threads {
            let shared = Arc::clone(&pool.shared);
            // On failure, `pool`'s drop stops the helpers already started.
            let h = std::thread::Builder::new().name(format!("flightd-gemm-{t}")).spawn(move || helper(&shared, t, threads))?;
            pool.helpers.push(h);
        }
        Ok(pool)
    }

    /// Threads, the caller included.
    pub fn threads(&self) -> usize {
        self.helpers.len() + 1
    }

    /// [`PackedB::run`], split across the pool when the product is large enough
    /// ([`MIN_SPLIT_MACS`]); the same output bits either way.
    ///
    /// # Safety
    /// As [`PackedB::run`].
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn run(&self, b: &PackedB, m: usize, a: *const f32, a_st: Strides, c: *mut f32, c_st: Strides, epi: Epilogue<'_>) {
        let threads = self.threads();
        let macs = m * b.k() * b.n();
        let by_panels = b.panels() >= 2 * threads;
        let by_rows = !by_panels && m >= 16 * threads;
        if threads == 1 || macs < MIN_SPLIT_MACS || !(by_panels || by_rows) {
            // SAFETY: forwarded.
            unsafe { b.run(m, a, a_st, c, c_st, epi) };
            return;
        }
        let (a, c) = (SharedPtr(a.cast_mut()), SharedPtr(c));
        // SAFETY: forwarded; the parts write disjoint columns (or rows) of C.
        self.run_parts(&|t, parts| unsafe { product_part(t, parts, by_rows, b, m, a.get(), a_st, c.get(), c_st, epi) });
    }

    /// Run `f(t, parts)` for every part `t` of `parts` = [`SplitPool::threads`], part 0 on the
    /// calling thread and the others on the helpers; returns when all are done.
    pub fn run_parts(&self, f: &(dyn Fn(usize, usize) + Sync)) {
        let sh = &*self.shared;
        // SAFETY: erases the borrow's lifetime; we return only after every helper is done with it.
        let task: Task = unsafe { std::mem::transmute::<&(dyn Fn(usize, usize) + Sync), &'static (dyn Fn(usize, usize) + Sync)>(f) };
        // SAFETY: no helper reads the slot now: every one finished the last task (see `Shared`).
        unsafe { *sh.job.get() = Some(task) };
        sh.done.store(0, Ordering::Relaxed);
        sh.posted.fetch_add(1, Ordering::Release);
        for h in &self.helpers {
            h.thread().unpark();
        }
        let parts = self.threads();
        f(0, parts);
        let helpers = self.helpers.len();
        let mut spins = 0u32;
        while sh.done.load(Ordering::Acquire) < helpers {
            spins += 1;
            if spins < 1 << 14 {
                std::hint::spin_loop();
            } else {
                // a helper was descheduled: give it the core
                std::thread::yield_now();
            }
        }
    }
}

fn helper(sh: &Shared, t: usize, parts: usize) {
    let mut seen = 0u64;
    loop {
        let mut idle_since: Option<Instant> = None;
        let mut spins = 0u32;
        loop {
            if sh.stop.load(Ordering::Acquire) {
                return;
            }
            let g = sh.posted.load(Ordering::Acquire);
            if g != seen {
                seen = g;
                break;
            }
            spins = spins.wrapping_add(1);
            if !spins.is_multiple_of(64) {
                std::hint::spin_loop();
                continue;
            }
            let since = *idle_since.get_or_insert_with(Instant::now);
            if since.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                std::thread::park_timeout(Duration::from_millis(50));
            }
        }
        // SAFETY: posted moved (acquire): the task is written and stays until we report done.
        if let Some(task) = unsafe { *sh.job.get() } {
            // SAFETY: the poster waits for every part before the closure's borrow ends.
            unsafe { (*task)(t, parts) };
        }
        sh.done.fetch_add(1, Ordering::Release);
    }
}

impl Drop for SplitPool {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        for h in self.helpers.drain(..) {
            h.thread().unpark();
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_cover_the_range_once_in_order() {
        for n in [0, 1, 5, 16, 17, 288] {
            for parts in 1..=5 {
                let mut next = 0;
                for t in 0..parts {
                    let r = share(n, parts, t);
                    assert_eq!(r.start, next, "n {n} parts {parts} t {t}");
                    next = r.end;
                }
                assert_eq!(next, n);
            }
        }
    }

    /// Split by panels (a wide product) and by rows (a tall one), with bias and ReLU: every
    /// output bit is the unsplit product's, over many posts to the same pool.
    #[test]
    fn split_product_gives_the_unsplit_bits() {
        let pool = SplitPool::new(3).unwrap();
        for (m, k, n) in [(16, 1152, 4608), (4, 300, 1000), (2000, 27, 16), (1, 64, 64)] {
            let a: Vec<f32> = (0..m * k).map(|i| ((i * 7919 % 1000) as f32 / 500.0) - 1.0).collect();
            let bw: Vec<f32> = (0..k * n).map(|i| ((i * 104729 % 1000) as f32 / 500.0) - 1.0 + 1e-7).collect();
            let bias: Vec<f32> = (0..n).map(|j| j as f32 * 1e-3 - 0.2).collect();
            let b = PackedB::pack(&bw, k, n, Strides { row: n, col: 1 });
            let st_a = Strides { row: k, col: 1 };
            let st_c = Strides { row: n, col: 1 };
            let epi = Epilogue { bias: Some(&bias), relu: true };
            let mut want = vec![0f32; m * n];
            // SAFETY: buffers of m x k and m x n.
            unsafe { b.run(m, a.as_ptr(), st_a, want.as_mut_ptr(), st_c, epi) };
            for _ in 0..20 {
                let mut got = vec![f32::NAN; m * n];
                // SAFETY: as above.
                unsafe { pool.run(&b, m, a.as_ptr(), st_a, got.as_mut_ptr(), st_c, epi) };
                assert!(got.iter().zip(&want).all(|(x, y)| x.to_bits() == y.to_bits()), "m{m} k{k} n{n}: split differs");
            }
        }
    }

    #[test]
    fn pool_refuses_zero_threads_and_names_the_range() {
        let e = SplitPool::new(0).unwrap_err().to_string();
        assert!(e.contains("1 to 16"), "{e}");
    }
}
