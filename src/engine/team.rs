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
//! epoch counter (parking only after [`SPIN`] without work), so a region
//! starts within a cache-line transfer.
//!
//! A busy host deschedules helpers. Three rules keep the caller from
//! waiting for a thread that does not run (docs/performance.md, "The team
//! under contention"):
//! - an item is claimed by whoever starts it first: once the caller has run
//!   its own items it runs every item no helper has claimed yet, so a
//!   region never waits for a helper that has not started;
//! - a region in which the caller ran a helper's item, or waited for a
//!   helper's part longer than its own took (a late helper), makes
//!   the caller run the next regions alone, [`SOLO_FIRST`] of them, doubling
//!   up to [`SOLO_MAX`] while the helpers stay late and halving when they
//!   are on time; before the region that tries them again the caller wakes
//!   the parked helpers, so that they spin when it starts;
//! - waits spin for at most [`SPIN`], then park.
//!
//! The team only schedules: [`Team::map`] runs item t of a list on thread
//! t mod size, or on the caller, and returns the results in item order, so
//! what each part computes, and every result, is independent of the team.

use std::cell::Cell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a waiting thread spins before it parks. Longer than the gaps
/// between the regions of an ordinary step, so that helpers stay hot from
/// region to region; a neighbour build (≈ 1 ms on the 20k layer) parks
/// them, and costs one late region. Short, because on a busy host a spinning
/// thread uses up its fair share of the core and is then descheduled in the
/// middle of its part: 50 µs against the former 5 ms took the median of
/// 2,000 steps of the settling 5k layer at 2 threads beside two busy
/// processes from 1.96 to 0.76 s (docs/performance.md).
const SPIN: Duration = Duration::from_micros(50);

/// A region counts as late also when the caller waited for a helper's part
/// longer than its own part took, plus this: a helper descheduled in the
/// middle of its part (parts are cut for equal work).
const SLOW_SLACK: Duration = Duration::from_micros(20);

/// Regions the caller runs alone after the first late region.
const SOLO_FIRST: u32 = 4;

/// At most this many regions alone between two tries of the helpers
/// (≈ 700 steps, 30–100 ms of the bench layers at one thread): a host
/// that becomes quiet gets its second thread back within that time.
const SOLO_MAX: u32 = 2048;

/// Lock `m`. A thread that panicked while holding it left the data as it
/// was (each use writes whole values), so the lock is taken as it stands.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The current region's job, the caller's closure with its lifetime erased:
/// given the thread, it runs that thread's unclaimed items and returns how
/// many it ran.
#[derive(Clone, Copy)]
struct Job(*const (dyn Fn(usize) -> usize + Sync));

// SAFETY: the closure is Sync, and `Team::run` does not return (or unwind)
// before every helper that took it has finished with it.
unsafe impl Send for Job {}

struct Shared {
    /// Incremented to start a region.
    epoch: AtomicU64,
    /// The open region's epoch and job; `None` once the caller has closed
    /// it. A helper takes the job and counts itself in `active` under this
    /// lock, so after closing, `active` only falls.
    job: Mutex<Option<(u64, Job)>>,
    /// Helpers running a job.
    active: AtomicUsize,
    /// Incremented to make parked helpers spin again (the next region
    /// tries them).
    warm: AtomicU64,
    /// The panic of a helper in the current region.
    panicked: Mutex<Option<Box<dyn std::any::Any + Send>>>,
    stop: AtomicBool,
    /// Threads parked (or about to park) on `wake`.
    sleepers: AtomicUsize,
    park: Mutex<()>,
    wake: Condvar,
    /// Tests hold the helpers here, as a descheduled thread would be held.
    #[cfg(test)]
    hold: AtomicBool,
}

impl Shared {
    /// Wait until `done()`: spin, then park (woken by [`Shared::notify`]).
    fn wait_until(&self, done: impl Fn() -> bool) {
        let start = Instant::now();
        let mut spins = 0u32;
        while !done() {
            std::hint::spin_loop();
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(1024) && start.elapsed() > SPIN {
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
    /// Regions the caller still runs alone.
    solo: Cell<u32>,
    /// The length of the next solo run if the helpers are late again.
    backoff: Cell<u32>,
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
            job: Mutex::new(None),
            active: AtomicUsize::new(0),
            warm: AtomicU64::new(0),
            panicked: Mutex::new(None),
            stop: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            park: Mutex::new(()),
            wake: Condvar::new(),
            #[cfg(test)]
            hold: AtomicBool::new(false),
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
            solo: Cell::new(0),
            backoff: Cell::new(SOLO_FIRST),
        }
    }

    /// `f(item)` for every item, item t on thread t mod size (t = 0 on the
    /// caller) unless the caller gets to it first; the results in item
    /// order. A panic in any is re-raised here once all have finished.
    pub fn map<T: Send, R: Send>(&self, items: Vec<T>, f: impl Fn(T) -> R + Sync) -> Vec<R> {
        if self.size == 1 || items.len() <= 1 || self.alone() {
            return items.into_iter().map(f).collect();
        }
        let (n, size) = (items.len(), self.size);
        let slots: Vec<Mutex<Option<T>>> = items.into_iter().map(|t| Mutex::new(Some(t))).collect();
        let out: Vec<Mutex<Option<R>>> = (0..n).map(|_| Mutex::new(None)).collect();
        // item k, if nobody has claimed it yet
        let claim = |k: usize| {
            let item = lock(&slots[k]).take();
            item.map(|item| *lock(&out[k]) = Some(f(item))).is_some()
        };
        let late = self.run(
            &|t| (t..n).step_by(size).filter(|&k| claim(k)).count(),
            &|| {
                (0..n)
                    .filter(|k| k % size != 0)
                    .filter(|&k| claim(k))
                    .count()
            },
        );
        self.after_region(late);
        out.into_iter()
            .map(|r| {
                r.into_inner()
                    .unwrap_or_else(|e| e.into_inner())
                    .expect("every item ran")
            })
            .collect()
    }

    /// Whether the caller runs this region alone (counting it); before the
    /// last solo region the parked helpers are woken to spin.
    fn alone(&self) -> bool {
        let left = self.solo.get();
        if left == 0 {
            return false;
        }
        self.solo.set(left - 1);
        if left == 1 {
            self.shared.warm.fetch_add(1, Ordering::AcqRel);
            self.shared.notify();
        }
        true
    }

    /// The solo rule after a region in which the helpers were `late` or not.
    fn after_region(&self, late: bool) {
        let b = self.backoff.get();
        if late {
            self.solo.set(b);
            self.backoff.set((b * 2).min(SOLO_MAX));
        } else {
            self.backoff.set((b / 2).max(SOLO_FIRST));
        }
    }

    /// `job(t)` on every helper t that starts it while the region is open,
    /// `job(0)` and then `steal()` on the caller; returns, when all are
    /// done, whether a helper was late (the caller ran one of its items, or
    /// waited for it longer than its own part took), re-raising a panic of
    /// any.
    fn run(&self, job: &(dyn Fn(usize) -> usize + Sync), steal: &dyn Fn() -> usize) -> bool {
        let sh = &*self.shared;
        // SAFETY (of the erased lifetime): helpers take the job only while
        // the region is open and count themselves in `active` as they do;
        // this function closes the region and waits for `active` to reach
        // zero before it returns or unwinds.
        let ptr: *const (dyn Fn(usize) -> usize + Sync + '_) = job;
        #[allow(clippy::missing_transmute_annotations)]
        let erased = Job(unsafe { std::mem::transmute(ptr) });
        let epoch = sh.epoch.load(Ordering::Acquire) + 1;
        *lock(&sh.job) = Some((epoch, erased));
        sh.epoch.store(epoch, Ordering::Release);
        sh.notify();
        let start = Instant::now();
        let mine = catch_unwind(AssertUnwindSafe(|| job(0)));
        let stolen = catch_unwind(AssertUnwindSafe(steal));
        *lock(&sh.job) = None;
        let own = start.elapsed();
        sh.wait_until(|| sh.active.load(Ordering::Acquire) == 0);
        let waited = start.elapsed() - own;
        let slow = waited > own + SLOW_SLACK;
        let theirs = lock(&sh.panicked).take();
        let stolen = mine.and(stolen).unwrap_or_else(|p| resume_unwind(p));
        if let Some(p) = theirs {
            resume_unwind(p);
        }
        stolen > 0 || slow
    }
}

fn helper(t: usize, sh: &Shared) {
    let (mut seen, mut warm) = (0, 0);
    loop {
        sh.wait_until(|| {
            sh.epoch.load(Ordering::Acquire) != seen
                || sh.warm.load(Ordering::Acquire) != warm
                || sh.stop.load(Ordering::Acquire)
        });
        if sh.stop.load(Ordering::Acquire) {
            return;
        }
        warm = sh.warm.load(Ordering::Acquire);
        seen = sh.epoch.load(Ordering::Acquire);
        #[cfg(test)]
        while sh.hold.load(Ordering::Acquire) {
            std::thread::yield_now();
        }
        let job = {
            let open = lock(&sh.job);
            open.inspect(|_| {
                sh.active.fetch_add(1, Ordering::AcqRel);
            })
        };
        if let Some((epoch, Job(f))) = job {
            seen = epoch;
            // SAFETY: see `Team::run`: the closure lives until `active`
            // reaches zero, which needs this thread's decrement below.
            let f = unsafe { &*f };
            if let Err(p) = catch_unwind(AssertUnwindSafe(|| f(t))) {
                *lock(&sh.panicked) = Some(p);
            }
            if sh.active.fetch_sub(1, Ordering::AcqRel) == 1 {
                sh.notify();
            }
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
            // item t on thread t mod 3, or on the caller if it got there first
            let caller = std::thread::current().name().map(str::to_owned);
            for (k, name) in out.iter().filter(|_| n > 1) {
                match k % 3 {
                    0 => assert_eq!(name, &caller),
                    t => assert!(
                        name.as_deref() == Some(format!("granflow-team-{t}").as_str())
                            || name == &caller,
                        "item {k} ran on {name:?}"
                    ),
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
            // longer than SPIN: the helper parks between the regions
            std::thread::sleep(SPIN * 3);
            assert_eq!(team.map(vec![1, 2], |k| k + 1), vec![2, 3]);
        }
        // a dropped team ends its helpers (Drop joins them)
        drop(team);
    }

    /// The thread each item ran on.
    fn names(team: &Team, pause_first: Duration) -> Vec<Option<String>> {
        team.map(vec![0, 1], |k| {
            if k == 0 {
                std::thread::sleep(pause_first);
            }
            std::thread::current().name().map(str::to_owned)
        })
    }

    #[test]
    fn a_descheduled_helpers_items_run_on_the_caller() {
        let team = Team::new(2);
        let caller = std::thread::current().name().map(str::to_owned);
        team.shared.hold.store(true, Ordering::Release);
        let t = Instant::now();
        assert_eq!(names(&team, Duration::ZERO), vec![caller.clone(); 2]);
        // the region did not wait for the held helper (it spins for ever)
        assert!(t.elapsed() < Duration::from_secs(5));
        team.shared.hold.store(false, Ordering::Release);
    }

    #[test]
    fn after_a_late_helper_the_caller_runs_alone_then_tries_it_again() {
        let team = Team::new(2);
        let caller = std::thread::current().name().map(str::to_owned);
        team.shared.hold.store(true, Ordering::Release);
        names(&team, Duration::ZERO);
        team.shared.hold.store(false, Ordering::Release);
        // SOLO_FIRST regions alone, though the helper is free again
        for _ in 0..SOLO_FIRST {
            assert_eq!(names(&team, Duration::ZERO), vec![caller.clone(); 2]);
        }
        assert_eq!(team.solo.get(), 0);
        // then the helper's item goes to the helper again: the caller's own
        // item lasts long enough for it to claim it (a few tries on a
        // loaded host, each followed by a solo run while it is late)
        let mut tries = 0;
        loop {
            if team.solo.get() > 0 {
                names(&team, Duration::ZERO);
                continue;
            }
            tries += 1;
            let got = names(&team, Duration::from_millis(50));
            if got[1].as_deref() == Some("granflow-team-1") {
                break;
            }
            assert!(tries < 5, "the helper never came back: {got:?}");
        }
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
