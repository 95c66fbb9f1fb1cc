//! A fixed team of spinning threads for the engine's parallel passes.
//!
//! Why not rayon's fork-join here: a step of the 20,000-grain layer takes
//! ≈ 200 µs on two cores and has three parallel regions. Between them
//! rayon's idle worker yields and then sleeps on a futex, so a region can
//! start only after a wake-up (a system call and, in a VM, an
//! inter-processor interrupt): over 4,000 steps of that layer at 2 threads
//! the process spent 0.4 s in the kernel, 7,700 context switches, and a
//! quarter of the second core idle (docs/performance.md). MPI ranks poll
//! instead. The team's helpers do the same: between regions they spin on an
//! epoch counter (parking only after [`IDLE_PARK`] without work), so a
//! region starts within a cache-line transfer.
//!
//! The team only schedules: [`Team::map`] runs item t of a list on thread
//! t mod size and returns the results in item order, so what each part
//! computes, and every result, is independent of the team.

use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a waiting thread spins before it parks. Longer than the serial
/// work between two regions of a step (a neighbour build of the 20k layer
/// takes ≈ 1 ms), shorter than a pause a user would notice as a busy core.
const IDLE_PARK: Duration = Duration::from_millis(5);

/// Lock `m`. A thread that panicked while holding it left the data as it
/// was (each use writes whole values), so the lock is taken as it stands.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The current region's job: the caller's closure with its lifetime erased.
#[derive(Clone, Copy)]
struct Job(*const (dyn Fn(usize) + Sync));

// SAFETY: the closure is Sync, and `Team::run` does not return (or unwind)
// before every helper has finished with it.
unsafe impl Send for Job {}

struct Shared {
    /// Incremented to start a region.
    epoch: AtomicU64,
    /// Helpers that have not finished the current region.
    running: AtomicUsize,
    job: Mutex<Option<Job>>,
    /// The panic of a helper in the current region.
    panicked: Mutex<Option<Box<dyn std::any::Any + Send>>>,
    stop: AtomicBool,
    /// Threads parked (or about to park) on `wake`.
    sleepers: AtomicUsize,
    park: Mutex<()>,
    wake: Condvar,
}

impl Shared {
    /// Wait until `done()`: spin, then park (woken by [`Shared::notify`]).
    fn wait_until(&self, done: impl Fn() -> bool) {
        let start = Instant::now();
        let mut spins = 0u32;
        while !done() {
            std::hint::spin_loop();
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(1024) && start.elapsed() > IDLE_PARK {
                // count ourselves before the last check, so that a notifier
                // that changed the state either sees us or we see the change
                self.sleepers.fetch_add(1, Ordering::SeqCst);
                let mut guard = lock(&self.park);
                while !done() {
                    guard = self.wake.wait(guard).unwrap_or_else(|e| e.into_inner());
                }
                drop(guard);
                self.sleepers.fetch_sub(1, Ordering::SeqCst);
                return;
            }
        }
    }

    /// Wake parked threads after a change of the state they wait on.
    fn notify(&self) {
        std::sync::atomic::fence(Ordering::SeqCst);
        if self.sleepers.load(Ordering::SeqCst) > 0 {
            drop(lock(&self.park));
            self.wake.notify_all();
        }
    }
}

/// A team of `size` threads: the caller of [`Team::map`] and `size − 1`
/// helpers.
pub struct Team {
    size: usize,
    shared: Arc<Shared>,
    helpers: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for Team {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Team").field("size", &self.size).finish()
    }
}

impl Team {
    /// A team of `size` threads (at least 1; 1 runs everything inline). If
    /// the system cannot start a helper, the team has the threads it could
    /// start (results do not depend on the team's size).
    pub fn new(size: usize) -> Team {
        let shared = Arc::new(Shared {
            epoch: AtomicU64::new(0),
            running: AtomicUsize::new(0),
            job: Mutex::new(None),
            panicked: Mutex::new(None),
            stop: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            park: Mutex::new(()),
            wake: Condvar::new(),
        });
        let mut helpers = Vec::with_capacity(size.saturating_sub(1));
        for t in 1..size {
            let shared = Arc::clone(&shared);
            match std::thread::Builder::new()
                .name(format!("granflow-team-{t}"))
                .spawn(move || helper(t, &shared))
            {
                Ok(h) => helpers.push(h),
                Err(_) => break,
            }
        }
        Team {
            size: helpers.len() + 1,
            shared,
            helpers,
        }
    }

    /// `f(item)` for every item, item t on thread t mod size (t = 0 on the
    /// caller); the results in item order. A panic in any is re-raised
    /// here once all have finished.
    pub fn map<T: Send, R: Send>(&self, items: Vec<T>, f: impl Fn(T) -> R + Sync) -> Vec<R> {
        if self.size == 1 || items.len() <= 1 {
            return items.into_iter().map(f).collect();
        }
        let n = items.len();
        let slots: Vec<Mutex<Option<T>>> = items.into_iter().map(|t| Mutex::new(Some(t))).collect();
        let out: Vec<Mutex<Option<R>>> = (0..n).map(|_| Mutex::new(None)).collect();
        self.run(&|t| {
            for k in (t..n).step_by(self.size) {
                let item = lock(&slots[k]).take();
                if let Some(item) = item {
                    let r = f(item);
                    *lock(&out[k]) = Some(r);
                }
            }
        });
        out.into_iter()
            .map(|r| {
                r.into_inner()
                    .unwrap_or_else(|e| e.into_inner())
                    .expect("every item ran")
            })
            .collect()
    }

    /// `f(t)` for t in 0..size, t = 0 on the caller; returns when all are
    /// done, re-raising a panic of any.
    fn run(&self, f: &(dyn Fn(usize) + Sync)) {
        let sh = &*self.shared;
        // SAFETY (of the erased lifetime): helpers use the job only between
        // the epoch increment and their decrement of `running`, and this
        // function neither returns nor unwinds before `running` is zero.
        let job: *const (dyn Fn(usize) + Sync + '_) = f;
        #[allow(clippy::missing_transmute_annotations)]
        let job = Job(unsafe { std::mem::transmute(job) });
        *lock(&sh.job) = Some(job);
        sh.running.store(self.size - 1, Ordering::Release);
        sh.epoch.fetch_add(1, Ordering::AcqRel);
        sh.notify();
        let mine = catch_unwind(AssertUnwindSafe(|| f(0)));
        sh.wait_until(|| sh.running.load(Ordering::Acquire) == 0);
        *lock(&sh.job) = None;
        let theirs = lock(&sh.panicked).take();
        if let Some(p) = mine.err().or(theirs) {
            resume_unwind(p);
        }
    }
}

fn helper(t: usize, sh: &Shared) {
    let mut seen = 0;
    loop {
        sh.wait_until(|| {
            sh.epoch.load(Ordering::Acquire) != seen || sh.stop.load(Ordering::Acquire)
        });
        if sh.stop.load(Ordering::Acquire) {
            return;
        }
        seen = sh.epoch.load(Ordering::Acquire);
        let job = *lock(&sh.job);
        if let Some(Job(f)) = job {
            // SAFETY: see `Team::run`: the closure lives until `running`
            // reaches zero, which needs this thread's decrement below.
            let f = unsafe { &*f };
            if let Err(p) = catch_unwind(AssertUnwindSafe(|| f(t))) {
                *lock(&sh.panicked) = Some(p);
            }
        }
        if sh.running.fetch_sub(1, Ordering::AcqRel) == 1 {
            sh.notify();
        }
    }
}

impl Drop for Team {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        self.shared.notify();
        for h in self.helpers.drain(..) {
            let _ = h.join();
        }
    }
}

thread_local! {
    static TEAM: std::cell::RefCell<Option<(usize, Team)>> = const { std::cell::RefCell::new(None) };
}

/// `f` with this thread's team of `size` threads (made on first use, and
/// again when the size changes; its helpers end with the thread).
pub fn with<R>(size: usize, f: impl FnOnce(&Team) -> R) -> R {
    TEAM.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot.as_ref().is_none_or(|(asked, _)| *asked != size) {
            // the old team's helpers end before the new one's start
            *slot = None;
        }
        let (_, team) = slot.get_or_insert_with(|| (size, Team::new(size)));
        f(team)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_runs_once_and_the_results_keep_item_order() {
        let team = Team::new(3);
        assert_eq!(team.size, 3);
        let runs = AtomicUsize::new(0);
        for n in [0, 1, 2, 3, 7] {
            let items: Vec<usize> = (0..n).collect();
            let out = team.map(items, |k| {
                runs.fetch_add(1, Ordering::Relaxed);
                (k, std::thread::current().name().map(str::to_owned))
            });
            assert_eq!(
                out.iter().map(|r| r.0).collect::<Vec<_>>(),
                (0..n).collect::<Vec<_>>()
            );
            // item t on thread t mod 3: helpers 1 and 2 take items 1, 2, 4, 5
            for (k, name) in out.iter().filter(|_| n > 1) {
                match k % 3 {
                    0 => assert_ne!(name.as_deref(), Some("granflow-team-1")),
                    t => assert_eq!(name.as_deref(), Some(format!("granflow-team-{t}").as_str())),
                }
            }
        }
        assert_eq!(runs.load(Ordering::Relaxed), 13);
    }

    #[test]
    fn mutable_parts_go_to_the_threads_and_come_back_written() {
        let team = Team::new(2);
        let mut v = vec![0u64; 1000];
        for round in 1..=300u64 {
            let (a, b) = v.split_at_mut(400);
            let sums = team.map(vec![a, b], |part| {
                part.iter_mut().for_each(|x| *x += round);
                part.iter().sum::<u64>()
            });
            let total: u64 = (1..=round).sum();
            assert_eq!(sums, vec![400 * total, 600 * total]);
        }
    }

    #[test]
    fn a_panic_on_a_helper_reaches_the_caller_and_the_team_goes_on() {
        let team = Team::new(2);
        let r = catch_unwind(AssertUnwindSafe(|| {
            team.map(vec![0, 1], |k| {
                if k == 1 {
                    panic!("helper fails");
                }
                k
            })
        }));
        let msg = r.err().and_then(|p| p.downcast::<&str>().ok());
        assert_eq!(msg.as_deref(), Some(&"helper fails"));
        // and on the caller: the helper's part still finishes first
        let done = AtomicUsize::new(0);
        let r = catch_unwind(AssertUnwindSafe(|| {
            team.map(vec![0, 1], |k| {
                if k == 0 {
                    panic!("caller fails");
                }
                std::thread::sleep(Duration::from_millis(20));
                done.fetch_add(1, Ordering::SeqCst);
            })
        }));
        assert!(r.is_err());
        assert_eq!(done.load(Ordering::SeqCst), 1);
        assert_eq!(team.map(vec![1, 2], |k| k * 10), vec![10, 20]);
    }

    #[test]
    fn parked_helpers_wake_for_the_next_region() {
        let team = Team::new(2);
        for _ in 0..3 {
            // longer than IDLE_PARK: the helper parks between the regions
            std::thread::sleep(IDLE_PARK * 3);
            assert_eq!(team.map(vec![1, 2], |k| k + 1), vec![2, 3]);
        }
        // a dropped team ends its helpers (Drop joins them)
        drop(team);
    }

    #[test]
    fn the_thread_team_follows_the_asked_size() {
        let n = |size| with(size, |t| t.size);
        assert_eq!(n(2), 2);
        assert_eq!(n(1), 1);
        assert_eq!(n(3), 3);
        assert_eq!(with(0, |t| t.map(vec![5, 6], |k| k)), vec![5, 6]);
    }
}
