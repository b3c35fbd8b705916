//! A fork-join team for [`BatchEnv::step`](crate::BatchEnv) called from a thread outside any
//! rayon pool (a benchmark's main thread, the env server, a user's loop).
//!
//! Handing a step to rayon from outside its pool costs two thread wake-ups per call: the caller
//! sleeps on a latch until a pool thread has finished, and pool threads fall asleep between calls.
//! On the 2-vCPU development VM a wake-up takes 40–80 µs, as long as a whole 4096-car step, and
//! the 2-thread step of 4096 cars ran at the speed of one thread. The team keeps its workers
//! awake between steps instead: after a job a worker polls for the next one for [`SPIN`] (yielding
//! its core to any other runnable thread while it polls), then sleeps on a condition variable, so
//! an idle process still uses no CPU. The caller takes part in every job and never sleeps.
//!
//! Each of the `P` threads (the caller and the workers) owns a contiguous `P`-th of a job's items
//! and runs it from the front; a thread done with its own share takes items from the back of the
//! others'. So a thread runs the same items step after step, and an item's data (in the env: a
//! chunk's tiles, ~100 KB) stays in that core's L2, unless a thread falls behind: with one shared
//! counter the items landed on either thread at random and half of the state moved between the
//! cores every step (two threads, 4096 cars: ~48 M car-steps/s, where two independent
//! single-thread processes of 2048 cars made 32-33 M each). Which thread runs an item still varies,
//! so each item must be independent of the others (disjoint tiles), which makes the result
//! independent of the thread count and of the schedule.

use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, AtomicUsize, Ordering::*};
use std::sync::{Arc, Condvar, Mutex, OnceLock, TryLockError};
use std::time::{Duration, Instant};

/// How long an idle worker polls for the next job before it sleeps. Longer than the gap between
/// two steps of a busy caller (a policy forward pass, a round trip to a client), far shorter than
/// a human notices as CPU use of an idle process.
pub const SPIN: Duration = Duration::from_millis(1);

/// Pure spin iterations (no syscall) before a waiting thread starts yielding its core: a few µs
/// (`pause` takes up to ~140 cycles). A thread that keeps its core without yielding halves the
/// step of everything else on a 2-core machine (the server's step while its client copies, a
/// policy's forward pass); one that yields costs the others nothing measurable.
const SPIN_HOT: u32 = 64;

type Job<'a> = &'a (dyn Fn(usize) + Sync);

struct Shared {
    /// Bumped once per job; a worker runs a job when it sees a new value.
    epoch: AtomicU64,
    /// Points at the caller's `Job` for the current epoch (valid until every worker is done).
    job: AtomicPtr<()>,
    /// Per thread (caller first, then the workers) the items `front..back` still to run, packed
    /// as `front | back << 32`: the owner claims at the front, the others at the back.
    shares: Vec<AtomicU64>,
    /// Workers that have finished the current epoch.
    done: AtomicUsize,
    panicked: AtomicBool,
    /// Set by `Drop`: workers leave at the next epoch instead of running a job.
    shutdown: AtomicBool,
    sleepers: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
}

/// The team: `workers` threads besides the caller.
pub(crate) struct Team {
    shared: Arc<Shared>,
    workers: usize,
    /// One job at a time; a second concurrent caller runs its items itself.
    dispatch: Mutex<()>,
}

/// Polls `ready` until it holds: spinning, then yielding, then (after `SPIN`, if `sleep` is
/// given) sleeping on the team's condition variable.
fn wait_until(ready: impl Fn() -> bool, sleep: Option<&Shared>) {
    let start = Instant::now();
    let mut n = 0u32;
    while !ready() {
        if n < SPIN_HOT {
            n += 1;
            std::hint::spin_loop();
            continue;
        }
        if let Some(s) = sleep {
            if start.elapsed() > SPIN {
                let mut g = s.lock.lock().unwrap_or_else(|e| e.into_inner());
                // SeqCst with the caller's epoch bump then sleepers read: either it sees this
                // sleeper and notifies under the lock, or this check sees the new epoch.
                s.sleepers.fetch_add(1, SeqCst);
                while !ready() {
                    g = s.wake.wait(g).unwrap_or_else(|e| e.into_inner());
                }
                s.sleepers.fetch_sub(1, SeqCst);
                return;
            }
        }
        std::thread::yield_now();
    }
}

/// Claims the first item of a share (`back = false`) or its last (`back = true`).
fn claim(share: &AtomicU64, back: bool) -> Option<usize> {
    let mut v = share.load(Acquire);
    loop {
        let (front, end) = (v & 0xffff_ffff, v >> 32);
        if front >= end {
            return None;
        }
        let (next, item) = if back { (front | (end - 1) << 32, end - 1) } else { (v + 1, front) };
        match share.compare_exchange_weak(v, next, AcqRel, Acquire) {
            Ok(_) => return Some(item as usize),
            Err(now) => v = now,
        }
    }
}

/// Runs thread `me`'s share of the job, then whatever is left of the others'.
fn run_items(s: &Shared, job: Job<'_>, me: usize) {
    while let Some(i) = claim(&s.shares[me], false) {
        job(i);
    }
    let p = s.shares.len();
    for k in 1..p {
        while let Some(i) = claim(&s.shares[(me + k) % p], true) {
            job(i);
        }
    }
}

/// Worker `me` (≥ 1; the caller is 0).
fn worker(s: Arc<Shared>, me: usize) {
    let mut seen = 0u64;
    loop {
        wait_until(|| s.epoch.load(SeqCst) != seen, Some(&s));
        seen = s.epoch.load(SeqCst);
        if s.shutdown.load(SeqCst) {
            return;
        }
        // SAFETY: the caller stored a pointer to a live `Job` before bumping the epoch and keeps
        // it alive until `done` counts this worker (below).
        let job: Job<'_> = unsafe { *(s.job.load(Acquire) as *const Job<'_>) };
        if catch_unwind(AssertUnwindSafe(|| run_items(&s, job, me))).is_err() {
            s.panicked.store(true, SeqCst);
        }
        s.done.fetch_add(1, AcqRel);
    }
}

impl Team {
    fn new(workers: usize) -> Self {
        let shared = Arc::new(Shared {
            epoch: AtomicU64::new(0),
            job: AtomicPtr::new(std::ptr::null_mut()),
            shares: (0..=workers).map(|_| AtomicU64::new(0)).collect(),
            done: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            shutdown: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            lock: Mutex::new(()),
            wake: Condvar::new(),
        });
        let mut started = 0;
        for i in 0..workers {
            let s = shared.clone();
            let spawned =
                std::thread::Builder::new().name(format!("halfcar-step-{i}")).spawn(move || worker(s, i + 1)).is_ok();
            started += spawned as usize;
        }
        Self { shared, workers: started, dispatch: Mutex::new(()) }
    }

    /// The process's team: `rayon::current_num_threads() − 1` workers (the caller is the last
    /// thread), so `RAYON_NUM_THREADS` and a global pool built first set its size too.
    pub(crate) fn global() -> &'static Team {
        static TEAM: OnceLock<Team> = OnceLock::new();
        TEAM.get_or_init(|| Team::new(rayon::current_num_threads().saturating_sub(1)))
    }

    /// Runs `job(i)` for every `i < items`, each exactly once, on the team and the calling thread;
    /// returns when all are done. A panic in a job is re-raised here.
    pub(crate) fn run(&self, items: usize, job: Job<'_>) {
        let _turn = match self.dispatch.try_lock() {
            Ok(g) => g,
            Err(TryLockError::Poisoned(e)) => e.into_inner(),
            // another thread is running a job on the team: this one runs its own items alone
            Err(TryLockError::WouldBlock) => return (0..items).for_each(job),
        };
        if self.workers == 0 {
            return (0..items).for_each(job);
        }
        let s = &*self.shared;
        let slot: Job<'_> = job;
        s.job.store(&slot as *const Job<'_> as *mut (), Release);
        // one share per thread; that of a worker which failed to spawn goes to the others (from
        // the back, like any share left when a thread is done with its own)
        let p = s.shares.len();
        for (t, share) in s.shares.iter().enumerate() {
            let (front, end) = (t * items / p, (t + 1) * items / p);
            share.store(front as u64 | (end as u64) << 32, Release);
        }
        s.done.store(0, Release);
        s.panicked.store(false, SeqCst);
        s.epoch.fetch_add(1, SeqCst);
        if s.sleepers.load(SeqCst) > 0 {
            let _g = s.lock.lock().unwrap_or_else(|e| e.into_inner());
            s.wake.notify_all();
        }
        let mine = catch_unwind(AssertUnwindSafe(|| run_items(s, job, 0)));
        // every worker must have let go of `slot` before this frame ends, panic or not
        wait_until(|| s.done.load(Acquire) == self.workers, None);
        if let Err(p) = mine {
            resume_unwind(p);
        }
        if s.panicked.load(SeqCst) {
            panic!("a step worker panicked (see its message above)");
        }
    }
}

impl Drop for Team {
    /// Lets the workers end (the process's global team is never dropped; a test's team is).
    fn drop(&mut self) {
        let s = &*self.shared;
        s.shutdown.store(true, SeqCst);
        s.epoch.fetch_add(1, SeqCst);
        let _g = s.lock.lock().unwrap_or_else(|e| e.into_inner());
        s.wake.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_runs_once_over_many_jobs() {
        let team = Team::new(2);
        for items in [0usize, 1, 3, 64] {
            for _ in 0..200 {
                let hits: Vec<AtomicUsize> = (0..items).map(|_| AtomicUsize::new(0)).collect();
                team.run(items, &|i| {
                    hits[i].fetch_add(1, Relaxed);
                });
                assert!(hits.iter().all(|h| h.load(Relaxed) == 1));
            }
        }
    }

    #[test]
    fn front_and_back_claims_split_a_share_without_overlap() {
        for (front, end) in [(0u64, 0u64), (3, 4), (5, 17)] {
            let share = AtomicU64::new(front | end << 32);
            let mut got = vec![];
            for k in 0.. {
                match claim(&share, k % 3 == 0) {
                    Some(i) => got.push(i as u64),
                    None => break,
                }
            }
            got.sort();
            assert_eq!(got, (front..end).collect::<Vec<_>>());
        }
    }

    #[test]
    fn a_lone_thread_runs_its_own_share_first() {
        // without competition the caller (thread 0) runs its share front to back, then the rest of
        // the others' from the back: the order that keeps a thread on the same items every job
        let team = Team::new(1);
        let s = &*team.shared;
        s.shares[0].store(4 << 32, SeqCst);
        s.shares[1].store(4 | 8 << 32, SeqCst);
        let order = Mutex::new(vec![]);
        run_items(s, &|i| order.lock().unwrap().push(i), 0);
        assert_eq!(order.into_inner().unwrap(), [0, 1, 2, 3, 7, 6, 5, 4]);
    }

    #[test]
    fn sleeping_workers_wake_for_the_next_job() {
        let team = Team::new(1);
        let count = AtomicUsize::new(0);
        team.run(8, &|_| {
            count.fetch_add(1, Relaxed);
        });
        // after SPIN the idle worker sleeps on the condition variable (a generous deadline: a
        // loaded CI machine may not schedule it for a while)
        let deadline = Instant::now() + Duration::from_secs(10);
        while team.shared.sleepers.load(SeqCst) == 0 {
            assert!(Instant::now() < deadline, "the idle worker did not go to sleep within 10 s");
            std::thread::sleep(SPIN);
        }
        team.run(8, &|_| {
            count.fetch_add(1, Relaxed);
        });
        assert_eq!(count.load(Relaxed), 16);
        // dropping the team ends its sleeping worker
        let shared = team.shared.clone();
        drop(team);
        let deadline = Instant::now() + Duration::from_secs(10);
        while Arc::strong_count(&shared) > 1 {
            assert!(Instant::now() < deadline, "the worker did not end within 10 s of the drop");
            std::thread::sleep(SPIN);
        }
    }

    #[test]
    fn a_panicking_item_panics_the_caller_and_the_team_keeps_working() {
        let team = Team::new(1);
        let r = catch_unwind(AssertUnwindSafe(|| {
            team.run(16, &|i| {
                if i == 5 {
                    panic!("item 5");
                }
            })
        }));
        assert!(r.is_err());
        let count = AtomicUsize::new(0);
        team.run(16, &|_| {
            count.fetch_add(1, Relaxed);
        });
        assert_eq!(count.load(Relaxed), 16);
    }
}
