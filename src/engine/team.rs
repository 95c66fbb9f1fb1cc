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
//! starts within a cache-line transfer. A region takes no lock: on the
//! 2-vCPU host a region of two equal items costs the caller ≈ 0.55–0.65 µs
//! more than one item alone, against 0.7–1.0 µs with the former mutexes
//! (and ≈ 0.25 µs for a bare spin handshake); docs/performance.md.
//!
//! A busy host deschedules helpers. Three rules keep the caller from
//! waiting for a thread that does not run (docs/performance.md, "The team
//! under contention"):
//! - an item is claimed by whoever starts it first: once the caller has run
//!   its own items it runs every item no helper has claimed yet, so a
//!   region never waits for a helper that has not started;
//! - a region in which the caller ran a helper's item, or waited for a
//!   helper's part longer than its own took (a late helper), makes
//!   the caller run the next regions alone (unless the helpers had parked
//!   by design, waiting longer than their spin since the last region),
//!   [`SOLO_FIRST`] of them, doubling up to [`SOLO_MAX`] while the helpers
//!   stay late and halving when they are on time; before the region that
//!   tries them again the caller wakes the parked helpers, so that they
//!   spin (for [`WARM_SPIN`]) when it starts;
//! - waits spin for at most [`SPIN`], then park;
//! - a [`Governor`] fed the engine's step times ([`step_done`]) decides
//!   window by window whether the regions run on the team at all: while
//!   helpers are late ([`LATE_REGIONS`] late regions in a window that cost
//!   the caller more than [`LATE_SHARE`] of it) it
//!   measures a window of steps on the caller alone against one on the
//!   team and keeps the winner for a while, the team only if faster by more
//!   than [`TEAM_MARGIN`] (a host with one core taken runs one thread
//!   faster than a team of two that keeps waiting).
//!
//! The team only schedules: [`Team::map`] runs item t of a list on thread
//! t mod size, or on the caller, and returns the results in item order, so
//! what each part computes, and every result, is independent of the team.

use std::cell::{Cell, UnsafeCell};
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a waiting thread spins before it parks. Longer than the gaps
/// between the regions of an ordinary step, so that helpers stay hot from
/// region to region; a neighbour build (≈ 1 ms on the 20k layer) parks
/// them, and the next region waits for their wake-up (not counted as
/// late: [`Team::map`]). Short, because on a busy host a spinning thread
/// uses up its fair share of the core and is then descheduled in the
/// middle of its part: 50 µs against the former 5 ms took the median of
/// 2,000 steps of the settling 5k layer at 2 threads beside two busy
/// processes from 1.96 to 0.76 s (docs/performance.md).
const SPIN: Duration = Duration::from_micros(50);

/// How long a helper woken by a warm-up spins for the region that tries
/// the team again: longer than the caller's solo regions before it (a
/// region of the 20k layer alone takes ≈ 120 µs, more than [`SPIN`], which
/// parked the warmed helper again, so that every try was late and the solo
/// runs grew to their maximum on an idle host).
const WARM_SPIN: Duration = Duration::from_millis(2);

/// A region counts as late also when the caller waited for a helper's part
/// longer than its own part took, plus this: a helper descheduled in the
/// middle of its part (parts are cut for equal work).
const SLOW_SLACK: Duration = Duration::from_micros(20);

/// Late regions in one of the governor's windows that make it doubt the
/// team. One stall of a helper in a window (a vCPU the host took for a
/// moment) is not a busy host, while a helper that shares its core with
/// another process is late region after region. With one, every 2-thread
/// run of the 20k bench layer on an idle host probed one window on the
/// caller alone (≈ 90 steps at 1.6× the team's time per step, ≈ 2.5 % of
/// the run; docs/performance.md, "Late regions").
const LATE_REGIONS: u32 = 2;

/// The share of a window's time that its late regions must have cost the
/// caller (its waits and the helpers' items it ran) before the governor
/// doubts the team: the team's margin. A probe runs a whole window on the
/// caller alone, and the caller alone can win it only if the team lost
/// more than the margin by which it must win ([`TEAM_MARGIN`]): a team that
/// pays is faster than the caller alone by more than the margin when on
/// time, so late regions that cost less leave it faster. On an idle 2-vCPU
/// host the 5k bench layer's windows (≈ 1,500 steps in 40 ms) held two
/// late regions costing 0.1–0.4 ms, and their probes, each a window at
/// 1.7× the team's time per step, cost 8–15 % of the run
/// (docs/performance.md, "A new host with AVX-512", late regions that
/// cost nothing).
const LATE_SHARE: f64 = TEAM_MARGIN;

/// Regions the caller runs alone after the first late region.
const SOLO_FIRST: u32 = 4;

/// At most this many regions alone between two tries of the helpers
/// (≈ 700 steps, 30–100 ms of the bench layers at one thread): a host
/// that becomes quiet gets its second thread back within that time.
const SOLO_MAX: u32 = 2048;

/// A governor's window lasts at least this many steps and this much step
/// time: long enough that a neighbour build and the host's time slices
/// average out, short enough that probing the slower mode costs little.
/// With four runnable threads on two cores a 10 ms window's time per step
/// varied 100–360 µs from window to window (the scheduler's slices are
/// 3–24 ms), so one window compared with the next was close to a coin toss;
/// 40 ms spans more than one slice of every thread.
const WINDOW_STEPS: u32 = 16;
const WINDOW_TIME: Duration = Duration::from_millis(40);

/// The team wins a comparison only when its window was faster than the
/// caller's alone by more than this fraction. On a busy host the team can
/// gain little (its threads share the cores with the other processes and
/// wait for each other), while a team chosen on noise costs a whole keep
/// of slower windows: a small gain is not worth that risk. On an idle host
/// nothing is compared, so this costs nothing there.
const TEAM_MARGIN: f64 = 0.05;

/// Steps not measured after the governor changed mode (helpers wake up, the
/// caches refill) and, four times as many, at the start of a team's life
/// (the first steps of a run are slow in any mode).
const SETTLE_STEPS: u32 = 4;

/// Windows the governor keeps a mode after a comparison: the first time,
/// and at most, growing fourfold while the same mode keeps winning. A probe of the
/// slower mode then costs at most one window in [`EXPLOIT_MAX`].
const EXPLOIT_FIRST: u32 = 8;
const EXPLOIT_MAX: u32 = 256;
/// The first keep of the caller alone when it wins a comparison it did not
/// win the last time: shorter than the team's, because a team window hit
/// by a moment in which the host takes a vCPU loses its comparison by far,
/// and a run then kept to one thread for eight windows (320 ms, most of a
/// bench run) although the team was faster in the windows around it
/// (docs/performance.md, "The governor under a noisy host"). A host whose
/// cores are taken for good pays one more probe of the team (keeps of 2, 8,
/// 32, ... windows instead of 8, 32, ...).
const INLINE_FIRST: u32 = 2;
/// Windows a run on a busy host ([`start`]) stays on the caller alone before
/// it first tries the team (≈ 1.3 s at [`WINDOW_TIME`]). Beside two busy
/// processes on two cores, the 5k layer's 2-thread median went from 0.974 s
/// (starting on the team) to 0.895 s with 8 and 0.889 s with 32, against
/// 0.894 s on one thread; beside one, 32 also gave the lowest median
/// (docs/performance.md).
const BUSY_START_KEEP: u32 = 32;

/// Lock `m`. A thread that panicked while holding it left the data as it
/// was (each use writes whole values), so the lock is taken as it stands.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The current region's job, the caller's closure with its lifetime erased:
/// given the thread, it runs that thread's unclaimed items and returns how
/// many it ran.
type Job<'a> = dyn Fn(usize) -> usize + Sync + 'a;

/// A value alone on its cache line (two lines: the adjacent-line
/// prefetcher pairs them), so that the caller's writes to one of the
/// region's words do not take another's line from the helper spinning on
/// it.
#[repr(align(128))]
struct Line<T>(T);

impl<T> std::ops::Deref for Line<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

/// The region's opening: the epoch and the job on one cache line, which
/// only the caller writes (twice a region) and the helpers read.
struct Open {
    /// The regions' counter: odd while a region is open, even once the
    /// caller has closed it.
    epoch: AtomicU64,
    /// The open region's job: a pointer to the caller's `&Job` on its
    /// stack, written before the epoch opens the region (the epoch's
    /// release publishes it) and read only by helpers counted in `active`.
    job: AtomicPtr<&'static Job<'static>>,
}

struct Shared {
    /// A helper counts itself in `active` and then reads the epoch again:
    /// if the region is still open it runs the job, and the caller, which
    /// closes the region before it waits for `active` to reach zero, waits
    /// for it (both sides sequentially consistent: either the caller sees
    /// the count or the helper sees the region closed). A region thus costs
    /// the cache-line transfers of `open`, `active` and the items' claims,
    /// and no lock.
    open: Line<Open>,
    /// Helpers running a job, or checking whether the region they saw is
    /// still open.
    active: Line<AtomicUsize>,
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
    /// Wait until `done()`: spin for `spin`, then park (woken by
    /// [`Shared::notify`]).
    fn wait_until(&self, spin: Duration, done: impl Fn() -> bool) {
        let start = Instant::now();
        let mut spins = 0u32;
        while !done() {
            std::hint::spin_loop();
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(1024) && start.elapsed() > spin {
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

/// Where a region runs: on the team, or on the caller alone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    Team,
    Inline,
}

impl Mode {
    /// The other mode (the tests' every-step flip).
    #[cfg(test)]
    fn other(self) -> Mode {
        match self {
            Mode::Team => Mode::Inline,
            Mode::Inline => Mode::Team,
        }
    }
}

/// What the governor is doing in the current window.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// On the team, with no comparison pending: a window with a late
    /// region starts one.
    Steady,
    /// Measuring `mode`, to compare with the other mode's `then` (seconds
    /// per step of the window before).
    Probe { then: f64 },
    /// Keeping the mode that won for `left` more windows.
    Keep { left: u32 },
}

/// Chooses, window by window of measured steps, whether the regions run on
/// the team or on the caller alone: measured back to back, the team wins
/// only when faster by more than [`TEAM_MARGIN`]; the winner is kept [`EXPLOIT_FIRST`]..[`EXPLOIT_MAX`] windows,
/// and made only while the team's helpers are late (an idle host never
/// pays for a probe). A pure state machine: [`Governor::window`] takes the
/// window's seconds per step and whether a region of it was late.
#[derive(Clone, Copy, Debug)]
struct Governor {
    mode: Mode,
    phase: Phase,
    /// Windows the last winner was kept, and which mode it was.
    keep: u32,
    last_winner: Mode,
}

impl Governor {
    fn new() -> Governor {
        Governor {
            mode: Mode::Team,
            phase: Phase::Steady,
            keep: EXPLOIT_FIRST,
            last_winner: Mode::Team,
        }
    }

    /// A governor for a host whose cores are already taken: the caller
    /// alone, kept [`BUSY_START_KEEP`] windows, then a probe of the team.
    fn on_busy_host() -> Governor {
        Governor {
            mode: Mode::Inline,
            phase: Phase::Keep {
                left: BUSY_START_KEEP,
            },
            keep: BUSY_START_KEEP,
            last_winner: Mode::Inline,
        }
    }

    /// The window just measured took `per_step` seconds per step in
    /// `self.mode`, with a late region or not; sets the next window's mode.
    fn window(&mut self, per_step: f64, late: bool) {
        self.phase = match self.phase {
            Phase::Steady if late => {
                self.mode = Mode::Inline;
                Phase::Probe { then: per_step }
            }
            Phase::Steady => Phase::Steady,
            Phase::Probe { then } => {
                // `then` was measured in the other mode
                let (team, inline) = match self.mode {
                    Mode::Team => (per_step, then),
                    Mode::Inline => (then, per_step),
                };
                let winner = if team < inline * (1.0 - TEAM_MARGIN) {
                    Mode::Team
                } else {
                    Mode::Inline
                };
                self.keep = match winner {
                    _ if winner == self.last_winner => (self.keep * 4).min(EXPLOIT_MAX),
                    Mode::Team => EXPLOIT_FIRST,
                    Mode::Inline => INLINE_FIRST,
                };
                self.last_winner = winner;
                self.mode = winner;
                Phase::Keep { left: self.keep }
            }
            Phase::Keep { left } if left > 1 => Phase::Keep { left: left - 1 },
            Phase::Keep { .. } => match self.mode {
                Mode::Team => Phase::Steady,
                Mode::Inline => {
                    self.mode = Mode::Team;
                    Phase::Probe { then: per_step }
                }
            },
        };
    }
}

/// The governor's current window: steps, their time, and whether a region
/// in it was late, after `skip` more steps not measured.
#[derive(Clone, Copy, Debug, Default)]
struct Window {
    skip: u32,
    steps: u32,
    time: Duration,
    /// Regions of the window in which a helper was late.
    late: u32,
    /// What they cost the caller beyond its own parts.
    lost: Duration,
}

impl Window {
    fn after(skip: u32) -> Window {
        Window {
            skip,
            ..Window::default()
        }
    }
}

/// One item of a region: claimed once (by whoever swaps the flag first),
/// its result written by the claimer and read by the caller after the
/// region, when no helper is active (`active`'s release and acquire order
/// the write before the read).
struct Slot<T, R> {
    claimed: AtomicBool,
    item: UnsafeCell<Option<T>>,
    out: UnsafeCell<Option<R>>,
}

// SAFETY: `item` and `out` are touched only by the thread that won the
// claim, and then by the caller once the region has ended.
unsafe impl<T: Send, R: Send> Sync for Slot<T, R> {}

impl<T, R> Slot<T, R> {
    fn new(item: T) -> Slot<T, R> {
        Slot {
            claimed: AtomicBool::new(false),
            item: UnsafeCell::new(Some(item)),
            out: UnsafeCell::new(None),
        }
    }

    /// Run `f` on the item if no thread has claimed it yet.
    fn claim(&self, f: &impl Fn(T) -> R) -> bool {
        if self.claimed.load(Ordering::Relaxed) || self.claimed.swap(true, Ordering::AcqRel) {
            return false;
        }
        // SAFETY: this thread won the claim (see the type)
        let item = unsafe { (*self.item.get()).take() }.expect("a claimed item is there");
        let r = f(item);
        // SAFETY: as above; the caller reads `out` only after the region
        unsafe { *self.out.get() = Some(r) };
        true
    }

    fn result(self) -> R {
        self.out.into_inner().expect("every item ran")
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
    governor: Cell<Governor>,
    window: Cell<Window>,
    /// Until when the helpers spin for the next region (the end of the
    /// last region on the team plus [`SPIN`], or of a warm-up plus
    /// [`WARM_SPIN`]); `None` before the first.
    hot_until: Cell<Option<Instant>>,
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
            open: Line(Open {
                epoch: AtomicU64::new(0),
                job: AtomicPtr::new(std::ptr::null_mut()),
            }),
            active: Line(AtomicUsize::new(0)),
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
        let team = Team {
            size: helpers.len() + 1,
            shared,
            helpers,
            solo: Cell::default(),
            backoff: Cell::default(),
            governor: Cell::new(Governor::new()),
            window: Cell::default(),
            hot_until: Cell::new(None),
        };
        // the scheduling state of a run's start is defined once, there
        team.restart(false);
        team
    }

    /// `f(item)` for every item, item t on thread t mod size (t = 0 on the
    /// caller) unless the caller gets to it first; the results in item
    /// order. A panic in any is re-raised here once all have finished.
    pub fn map<T: Send, R: Send>(&self, items: Vec<T>, f: impl Fn(T) -> R + Sync) -> Vec<R> {
        if self.size == 1 || items.len() <= 1 || self.inline() || self.alone() {
            return items.into_iter().map(f).collect();
        }
        let (n, size) = (items.len(), self.size);
        let slots: Vec<Slot<T, R>> = items.into_iter().map(Slot::new).collect();
        // item k, if nobody has claimed it yet
        let claim = |k: usize| slots[k].claim(&f);
        let start = Instant::now();
        // helpers past their spin have parked by design: the wake-up makes
        // this region late, not the host
        let parked = self.hot_until.get().is_none_or(|t| start > t);
        let (lost, end) = self.run(
            &|t| (t..n).step_by(size).filter(|&k| claim(k)).count(),
            &|| {
                (0..n)
                    .filter(|k| k % size != 0)
                    .filter(|&k| claim(k))
                    .count()
            },
            start,
        );
        self.hot_until.set(Some(end + SPIN));
        self.after_region(lost.filter(|_| !parked));
        slots.into_iter().map(Slot::result).collect()
    }

    /// A fresh governor, window and solo rule for a new run (see [`start`];
    /// also a new team's state).
    fn restart(&self, host_busy: bool) {
        self.governor.set(if host_busy {
            Governor::on_busy_host()
        } else {
            Governor::new()
        });
        self.window.set(Window::after(4 * SETTLE_STEPS));
        self.solo.set(0);
        self.backoff.set(SOLO_FIRST);
    }

    /// Whether the governor runs the regions on the caller alone.
    fn inline(&self) -> bool {
        self.governor.get().mode == Mode::Inline
    }

    /// One engine step took `dt`: at the end of a window the governor picks
    /// the next window's mode (waking the parked helpers if it is the team).
    fn step_done(&self, dt: Duration) {
        #[cfg(test)]
        if FLIP_EVERY_STEP.get() {
            let mut g = self.governor.get();
            g.mode = g.mode.other();
            self.governor.set(g);
            return;
        }
        let mut w = self.window.get();
        if w.skip > 0 {
            self.window.set(Window::after(w.skip - 1));
            return;
        }
        w.steps += 1;
        w.time += dt;
        if w.steps < WINDOW_STEPS || w.time < WINDOW_TIME {
            self.window.set(w);
            return;
        }
        let mut g = self.governor.get();
        let was = g.mode;
        let costly = w.lost.as_secs_f64() > LATE_SHARE * w.time.as_secs_f64();
        g.window(
            w.time.as_secs_f64() / f64::from(w.steps),
            w.late >= LATE_REGIONS && costly,
        );
        self.governor.set(g);
        if was == g.mode {
            self.window.set(Window::default());
            return;
        }
        self.window.set(Window::after(SETTLE_STEPS));
        if g.mode == Mode::Team {
            // a fresh start: the solo rule's backoff was about another host
            self.solo.set(0);
            self.backoff.set(SOLO_FIRST);
            self.warm_up();
        }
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
            self.warm_up();
        }
        true
    }

    /// Wake the parked helpers to spin (for [`WARM_SPIN`]) for the next
    /// region.
    fn warm_up(&self) {
        self.shared.warm.fetch_add(1, Ordering::AcqRel);
        self.shared.notify();
        self.hot_until.set(Some(Instant::now() + WARM_SPIN));
    }

    /// The solo rule after a region in which the helpers were late (what
    /// it cost the caller) or not.
    fn after_region(&self, late: Option<Duration>) {
        let b = self.backoff.get();
        if let Some(lost) = late {
            let mut w = self.window.get();
            w.late += 1;
            w.lost += lost;
            self.window.set(w);
            self.solo.set(b);
            self.backoff.set((b * 2).min(SOLO_MAX));
        } else {
            self.backoff.set((b / 2).max(SOLO_FIRST));
        }
    }

    /// `job(t)` on every helper t that starts it while the region is open,
    /// `job(0)` and then `steal()` on the caller; returns, when all are
    /// done, whether a helper was late (the caller ran one of its items, or
    /// waited for it longer than its own part took) and if so what that
    /// cost the caller (the time from the end of its own part to the
    /// region's), and when the region ended; re-raises a panic of any.
    fn run(
        &self,
        job: &Job<'_>,
        steal: &dyn Fn() -> usize,
        start: Instant,
    ) -> (Option<Duration>, Instant) {
        let sh = &*self.shared;
        // SAFETY (of the erased lifetime): helpers read the job only while
        // counted in `active` and after seeing the region still open; this
        // function closes the region and waits for `active` to reach zero
        // before it returns or unwinds.
        let erased: &'static Job<'static> =
            unsafe { std::mem::transmute::<&Job<'_>, &'static Job<'static>>(job) };
        sh.open.job.store(
            (&erased as *const &'static Job<'static>).cast_mut(),
            Ordering::Relaxed,
        );
        let epoch = sh.open.epoch.load(Ordering::Relaxed) + 1;
        debug_assert!(epoch % 2 == 1, "a region opened inside another");
        sh.open.epoch.store(epoch, Ordering::SeqCst);
        sh.notify();
        let mine = catch_unwind(AssertUnwindSafe(|| job(0)));
        let mine_took = Instant::now();
        let stolen = catch_unwind(AssertUnwindSafe(steal));
        sh.open.epoch.store(epoch + 1, Ordering::SeqCst);
        sh.wait_until(SPIN, || sh.active.load(Ordering::SeqCst) == 0);
        let end = Instant::now();
        let theirs = lock(&sh.panicked).take();
        let stolen = mine.and(stolen).unwrap_or_else(|p| resume_unwind(p));
        if let Some(p) = theirs {
            resume_unwind(p);
        }
        // a region in which nothing was stolen: the caller's own part ended
        // when its steal found nothing to take
        let (own, waited) = (mine_took - start, end - mine_took);
        let slow = waited > own + SLOW_SLACK;
        ((stolen > 0 || slow).then(|| end - mine_took), end)
    }
}

fn helper(t: usize, sh: &Shared) {
    let (mut seen, mut warm) = (0, 0);
    // woken to spin for the region that tries the team again
    let mut warmed = false;
    loop {
        let spin = if warmed { WARM_SPIN } else { SPIN };
        sh.wait_until(spin, || {
            let e = sh.open.epoch.load(Ordering::Acquire);
            (e != seen && e % 2 == 1)
                || sh.warm.load(Ordering::Acquire) != warm
                || sh.stop.load(Ordering::Acquire)
        });
        if sh.stop.load(Ordering::Acquire) {
            return;
        }
        let now = sh.warm.load(Ordering::Acquire);
        let epoch = sh.open.epoch.load(Ordering::Acquire);
        let open = epoch != seen && epoch % 2 == 1;
        warmed = now != warm && !open;
        warm = now;
        if !open {
            continue;
        }
        seen = epoch;
        #[cfg(test)]
        while sh.hold.load(Ordering::Acquire) {
            std::thread::yield_now();
        }
        sh.active.fetch_add(1, Ordering::SeqCst);
        if sh.open.epoch.load(Ordering::SeqCst) == epoch {
            // SAFETY: see `Team::run`: the job lives until `active` reaches
            // zero, which needs this thread's decrement below.
            let f: &Job<'_> = unsafe { *sh.open.job.load(Ordering::Relaxed) };
            if let Err(p) = catch_unwind(AssertUnwindSafe(|| f(t))) {
                *lock(&sh.panicked) = Some(p);
            }
        }
        if sh.active.fetch_sub(1, Ordering::AcqRel) == 1 {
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

/// A run starts on this thread's team of `size` threads: its governor
/// starts afresh, on the caller alone if the host's cores are taken
/// (`host_busy`, found by the caller: the engine reads nothing of the host).
pub fn start(size: usize, host_busy: bool) {
    if size > 1 {
        with(size, |team| team.restart(host_busy));
    }
}

/// One engine step on this thread's team of `size` threads took `dt` (the
/// governor's measure; see [`Governor`]).
pub fn step_done(size: usize, dt: Duration) {
    with(size, |team| team.step_done(dt));
}

/// Whether the governor of this thread's team of `size` threads runs the
/// steps on the caller alone (the engine then takes its serial paths).
pub fn runs_inline(size: usize) -> bool {
    size > 1 && with(size, |team| team.inline())
}

#[cfg(test)]
thread_local! {
    /// Tests make the governor switch mode after every step.
    pub(crate) static FLIP_EVERY_STEP: Cell<bool> = const { Cell::new(false) };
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

    /// A helper released after its region closed must not run that
    /// region's job (its closure and items are gone): every item of every
    /// region runs exactly once, whether the helper was held through a
    /// region, released in the middle of one, or on time.
    #[test]
    fn a_late_helper_never_runs_a_closed_region_and_no_item_runs_twice() {
        let team = Team::new(2);
        for round in 0..3000u64 {
            // hold the helper through some regions, release it inside others
            let held = round % 7 == 3;
            team.shared.hold.store(held, Ordering::Release);
            let runs: Vec<AtomicUsize> = (0..4).map(|_| AtomicUsize::new(0)).collect();
            let out = team.map((0..4).collect(), |k: usize| {
                if held && k == 0 {
                    team.shared.hold.store(false, Ordering::Release);
                }
                runs[k].fetch_add(1, Ordering::Relaxed);
                round * 10 + k as u64
            });
            assert_eq!(out, (0..4).map(|k| round * 10 + k).collect::<Vec<_>>());
            assert!(
                runs.iter().all(|r| r.load(Ordering::Relaxed) == 1),
                "round {round}: {runs:?}"
            );
            // the solo rule would keep the helper out of most regions
            team.solo.set(0);
        }
    }

    #[test]
    fn after_a_late_helper_the_caller_runs_alone_then_tries_it_again() {
        let team = Team::new(2);
        let caller = std::thread::current().name().map(str::to_owned);
        // the helper should be spinning (a region just ended) but is held
        team.hot_until
            .set(Some(Instant::now() + Duration::from_secs(60)));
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
    fn a_region_after_the_helpers_parked_is_not_late() {
        let team = Team::new(2);
        let caller = std::thread::current().name().map(str::to_owned);
        names(&team, Duration::ZERO);
        // past its spin the helper parks; held, it cannot wake in time
        std::thread::sleep(SPIN * 3);
        team.shared.hold.store(true, Ordering::Release);
        assert_eq!(names(&team, Duration::ZERO), vec![caller.clone(); 2]);
        team.shared.hold.store(false, Ordering::Release);
        assert_eq!(team.solo.get(), 0, "no solo run for a parked helper");
        assert_eq!(team.window.get().late, 0);
        // a new team's first region is not late either
        let team = Team::new(2);
        team.shared.hold.store(true, Ordering::Release);
        names(&team, Duration::ZERO);
        team.shared.hold.store(false, Ordering::Release);
        assert_eq!(team.solo.get(), 0);
    }

    /// The last step of a window of `team` with `late` late regions that
    /// cost `lost` of its [`WINDOW_TIME`]; the governor after it.
    fn last_step(team: &Team, late: u32, lost: Duration) -> Governor {
        team.governor.set(Governor::new());
        team.window.set(Window {
            skip: 0,
            steps: WINDOW_STEPS - 1,
            time: WINDOW_TIME,
            late,
            lost,
        });
        team.step_done(Duration::from_micros(100));
        team.governor.get()
    }

    #[test]
    fn one_late_region_in_a_window_does_not_doubt_the_team() {
        let team = Team::new(2);
        let costly = WINDOW_TIME / 5;
        let g = last_step(&team, LATE_REGIONS - 1, costly);
        assert_eq!((g.mode, g.phase), (Mode::Team, Phase::Steady));
        let g = last_step(&team, LATE_REGIONS, costly);
        assert_eq!(g.mode, Mode::Inline, "a probe alone: {g:?}");
        assert!(matches!(g.phase, Phase::Probe { .. }), "{g:?}");
    }

    /// Late regions that cost the caller less than the team's margin of
    /// the window cannot make the caller alone win a probe: none is made.
    #[test]
    fn late_regions_that_cost_less_than_the_margin_do_not_doubt_the_team() {
        let team = Team::new(2);
        let window = WINDOW_TIME + Duration::from_micros(100);
        let share = |f: f64| Duration::from_secs_f64(f * window.as_secs_f64());
        // the 5k bench layer's windows on an idle host: 0.1-0.4 ms of 40
        for lost in [share(0.0), share(0.01), share(0.99 * LATE_SHARE)] {
            let g = last_step(&team, 7, lost);
            assert_eq!((g.mode, g.phase), (Mode::Team, Phase::Steady), "{lost:?}");
        }
        let g = last_step(&team, LATE_REGIONS, share(1.01 * LATE_SHARE));
        assert!(matches!(g.phase, Phase::Probe { .. }), "{g:?}");
    }

    /// Feed `g` windows of `team` / `inline` seconds per step (late when
    /// on the team if `late`); the modes it chose for the windows.
    fn drive(g: &mut Governor, n: usize, team: f64, inline: f64, late: bool) -> Vec<Mode> {
        (0..n)
            .map(|_| {
                let m = g.mode;
                let t = if m == Mode::Team { team } else { inline };
                g.window(t, late && m == Mode::Team);
                m
            })
            .collect()
    }

    #[test]
    fn the_governor_never_probes_while_the_helpers_are_on_time() {
        let mut g = Governor::new();
        // even if one thread would be faster: with no late region the team
        // is not doubted (an idle host pays nothing)
        assert!(drive(&mut g, 1000, 2.0, 1.0, false)
            .iter()
            .all(|&m| m == Mode::Team));
        assert_eq!(g.phase, Phase::Steady);
    }

    #[test]
    fn one_noisy_team_window_costs_the_team_two_windows_not_eight() {
        let mut g = Governor::new();
        // a team window hit by a taken vCPU (late, and slower than alone)
        g.window(2.0, true);
        assert_eq!(g.mode, Mode::Inline, "the probe alone");
        g.window(1.0, false);
        // the caller alone won: kept INLINE_FIRST windows, then the team is
        // probed again and (twice as fast, on time) wins and stays
        let modes = drive(&mut g, INLINE_FIRST as usize + 4, 0.5, 1.0, false);
        let alone = modes.iter().take_while(|&&m| m == Mode::Inline).count();
        assert_eq!(alone, INLINE_FIRST as usize);
        assert!(modes[alone..].iter().all(|&m| m == Mode::Team));
        // alone winning again keeps it four times as long each time
        let mut g = Governor::new();
        let modes = drive(&mut g, 1 + 1 + 2 + 1 + 8 + 1, 2.0, 1.0, true);
        let team_at: Vec<usize> = (0..modes.len())
            .filter(|&k| modes[k] == Mode::Team)
            .collect();
        assert_eq!(team_at, vec![0, 4, 13], "{modes:?}");
    }

    #[test]
    fn late_helpers_and_a_faster_caller_alone_make_the_governor_run_inline() {
        let mut g = Governor::new();
        let modes = drive(&mut g, 2000, 1.3, 1.0, true);
        // one late team window, then the probe alone wins
        assert_eq!(&modes[..3], &[Mode::Team, Mode::Inline, Mode::Inline]);
        let team = modes.iter().filter(|&&m| m == Mode::Team).count();
        // re-probes of the team grow rarer: keeps grow up to EXPLOIT_MAX
        assert!(
            team < 2000 / EXPLOIT_MAX as usize + 8,
            "{team} team windows"
        );
        assert_eq!(g.keep, EXPLOIT_MAX);
        // the host gets quiet: the next probe of the team wins and stays
        let modes = drive(&mut g, 2 * EXPLOIT_MAX as usize, 0.6, 1.0, false);
        assert_eq!(*modes.last().unwrap(), Mode::Team);
        assert_eq!(g.phase, Phase::Steady);
    }

    #[test]
    fn late_helpers_on_a_team_that_is_still_faster_keep_the_team() {
        let mut g = Governor::new();
        let modes = drive(&mut g, 1000, 0.9, 1.0, true);
        let alone = modes.iter().filter(|&&m| m == Mode::Inline).count();
        // one probe window alone per keep, the keeps growing
        assert!(
            alone <= 1000 / EXPLOIT_MAX as usize + 6,
            "{alone} windows alone"
        );
        assert_eq!(g.mode, Mode::Team);
    }

    #[test]
    fn a_team_faster_by_less_than_the_margin_loses_to_the_caller_alone() {
        let mut g = Governor::new();
        let gain = 1.0 - TEAM_MARGIN / 2.0;
        let modes = drive(&mut g, 1000, gain, 1.0, true);
        let team = modes.iter().filter(|&&m| m == Mode::Team).count();
        // after the first late window only the re-probes run on the team
        assert!(
            team < 1000 / EXPLOIT_MAX as usize + 8,
            "{team} team windows"
        );
        assert_eq!(g.mode, Mode::Inline);
    }

    #[test]
    fn on_a_busy_host_the_caller_runs_alone_then_tries_the_team_and_keeps_it_if_faster() {
        let mut g = Governor::on_busy_host();
        let keep = BUSY_START_KEEP as usize;
        // a team twice as fast (the other processes have gone)
        let modes = drive(&mut g, keep + 4, 0.5, 1.0, false);
        assert!(modes[..keep].iter().all(|&m| m == Mode::Inline));
        assert_eq!(modes[keep], Mode::Team, "the probe after the busy start");
        assert!(modes[keep + 1..].iter().all(|&m| m == Mode::Team));
        // a team that stays slower is dropped after its probe
        let mut g = Governor::on_busy_host();
        let modes = drive(&mut g, keep + 4, 2.0, 1.0, true);
        assert_eq!(modes[keep], Mode::Team);
        assert!(modes[keep + 1..].iter().all(|&m| m == Mode::Inline));
    }

    #[test]
    fn a_restarted_team_forgets_the_last_runs_choice() {
        let team = Team::new(2);
        team.restart(true);
        assert!(team.inline());
        team.restart(false);
        assert!(!team.inline());
    }

    #[test]
    fn a_governor_that_chose_inline_runs_every_item_on_the_caller() {
        let team = Team::new(2);
        let caller = std::thread::current().name().map(str::to_owned);
        let mut g = Governor::new();
        g.window(1.0, true);
        assert_eq!(g.mode, Mode::Inline);
        team.governor.set(g);
        assert_eq!(names(&team, Duration::from_millis(20)), vec![caller; 2]);
        // windows of steps end, the keep runs out and the team is probed
        team.window.set(Window::default());
        let mut probed = false;
        for _ in 0..(EXPLOIT_FIRST + 2) * (WINDOW_STEPS + SETTLE_STEPS) {
            team.step_done(WINDOW_TIME / WINDOW_STEPS);
            probed |= team.governor.get().mode == Mode::Team;
        }
        assert!(probed, "the team was never tried again");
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
