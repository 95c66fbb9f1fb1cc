//! The balance of the parallel passes' parts by measured time. The pair
//! pass cuts its chunks into one run per thread by a cost model (pairs.rs);
//! the gather and the next drift split the grains where those runs start.
//! What the model does not see still shows in the parts' times: the plates'
//! grains ride with the last part, the grain passes cost per grain rather
//! than per pair, and one core may run slower than the other on a shared
//! host. So each part's time over the passes of one cut is measured, and
//! the next cut gives each part a share of the model's cost in proportion
//! to its measured speed (model cost per second), a running mean over
//! steps. Only the cut moves: no result depends on it (pairs.rs, gather.rs).

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// Weight of the latest cut in the running speeds: about 50 steps of
/// memory, so that the cut follows lasting differences, not one step's.
const ALPHA: f64 = 0.02;

/// Cuts measured before the speeds start: the first steps of a run (and
/// after a change of the part count) fault in the pass's scratch memory.
const WARMUP_CUTS: u32 = 10;

/// One cut's speed counts at most this factor away from the running one: a
/// preempted part (milliseconds late) is not a slow core.
const SAMPLE_RANGE: f64 = 1.5;

/// A part's share is kept within these factors of an equal split, so that
/// a part stalled for many steps still gets work and is measured again.
const SHARE_RANGE: (f64, f64) = (0.5, 1.5);

/// A part's nanoseconds on a cache line of its own: the threads add to
/// their parts' counters at the end of every region.
#[derive(Debug, Default)]
#[repr(align(64))]
struct Counter(AtomicU64);

/// Per part of the cut in effect: the nanoseconds its passes took (added by
/// the threads that ran them), its model cost, and the running speed.
#[derive(Debug, Default)]
pub(super) struct PartClock {
    ns: Vec<Counter>,
    cost: Vec<f64>,
    /// Model cost per nanosecond; 0 until the part's first measurement.
    speed: Vec<f64>,
    /// Cuts since the part count last changed.
    cuts: u32,
}

impl Clone for PartClock {
    fn clone(&self) -> Self {
        PartClock {
            ns: self
                .ns
                .iter()
                .map(|a| Counter(AtomicU64::new(a.0.load(Ordering::Relaxed))))
                .collect(),
            cost: self.cost.clone(),
            speed: self.speed.clone(),
            cuts: self.cuts,
        }
    }
}

impl PartClock {
    /// Part `t` of the cut in effect ran one of its passes in `d`.
    pub fn add(&self, t: usize, d: Duration) {
        if let Some(a) = self.ns.get(t) {
            let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
            a.0.fetch_add(ns, Ordering::Relaxed);
        }
    }

    /// The shares (summing to 1) of the next cut into `parts` parts: the
    /// running speeds updated with the times measured since the last cut,
    /// whose costs [`PartClock::cut`] recorded. The clock starts afresh.
    pub fn shares(&mut self, parts: usize) -> Vec<f64> {
        if self.speed.len() != parts {
            *self = PartClock {
                ns: (0..parts).map(|_| Counter::default()).collect(),
                cost: vec![0.0; parts],
                speed: vec![0.0; parts],
                cuts: 0,
            };
            return vec![1.0 / parts as f64; parts];
        }
        let ns: Vec<u64> = self
            .ns
            .iter()
            .map(|a| a.0.swap(0, Ordering::Relaxed))
            .collect();
        self.cuts = self.cuts.saturating_add(1);
        // a cut whose parts did not all run (serial steps in between) or
        // had no cost tells nothing
        let measured = ns.iter().all(|&t| t > 0) && self.cost.iter().all(|&c| c > 0.0);
        if measured && self.cuts > WARMUP_CUTS {
            for ((s, &c), &t) in self.speed.iter_mut().zip(&self.cost).zip(&ns) {
                let now = c / t as f64;
                *s = if *s == 0.0 {
                    now
                } else {
                    let now = now.clamp(*s / SAMPLE_RANGE, *s * SAMPLE_RANGE);
                    *s + ALPHA * (now - *s)
                };
            }
        }
        shares_of(&self.speed)
    }

    /// The cut now in effect has these model costs per part.
    pub fn cut(&mut self, cost: Vec<f64>) {
        self.cost = cost;
    }
}

/// Shares in proportion to `speed`, each within [`SHARE_RANGE`] of an
/// equal split, summing to 1; equal while any speed is unmeasured.
fn shares_of(speed: &[f64]) -> Vec<f64> {
    let n = speed.len() as f64;
    let total: f64 = speed.iter().sum();
    if speed.iter().any(|&s| !(s > 0.0 && s.is_finite())) || !total.is_finite() {
        return vec![1.0 / n; speed.len()];
    }
    let (lo, hi) = (SHARE_RANGE.0 / n, SHARE_RANGE.1 / n);
    let clamped: Vec<f64> = speed.iter().map(|s| (s / total).clamp(lo, hi)).collect();
    let sum: f64 = clamped.iter().sum();
    clamped.iter().map(|s| s / sum).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The warm-up cuts, measured with part 0 ten times faster: the shares
    /// stay even.
    fn warm_up(c: &mut PartClock) {
        for _ in 0..WARMUP_CUTS {
            c.cut(vec![100.0, 100.0]);
            c.add(0, Duration::from_nanos(10));
            c.add(1, Duration::from_nanos(100));
            assert_eq!(c.shares(2), vec![0.5, 0.5]);
        }
    }

    #[test]
    fn a_part_that_takes_longer_for_its_cost_gets_a_smaller_share() {
        let mut c = PartClock::default();
        assert_eq!(c.shares(2), vec![0.5, 0.5], "a new cut is even");
        warm_up(&mut c);
        // equal costs, part 1 twice as slow: speeds 1 and 1/2
        c.cut(vec![100.0, 100.0]);
        c.add(0, Duration::from_nanos(100));
        c.add(1, Duration::from_nanos(150));
        c.add(1, Duration::from_nanos(50));
        let s = c.shares(2);
        assert!(
            (s[0] - 2.0 / 3.0).abs() < 1e-12 && (s[1] - 1.0 / 3.0).abs() < 1e-12,
            "{s:?}"
        );
        // the next measurement (part 1 now as fast as part 0) moves the
        // speeds by ALPHA of the difference, that sample held within
        // SAMPLE_RANGE of the running speed
        c.cut(vec![100.0, 100.0]);
        c.add(0, Duration::from_nanos(100));
        c.add(1, Duration::from_nanos(100));
        let s = c.shares(2);
        let slow = 0.5 + ALPHA * ((0.5 * SAMPLE_RANGE).min(1.0) - 0.5);
        assert!((s[1] - slow / (1.0 + slow)).abs() < 1e-12, "{s:?}");
    }

    #[test]
    fn shares_stay_within_their_range_and_unmeasured_cuts_change_nothing() {
        let mut c = PartClock::default();
        c.shares(2);
        warm_up(&mut c);
        c.cut(vec![100.0, 100.0]);
        c.add(0, Duration::from_nanos(1));
        c.add(1, Duration::from_nanos(1_000_000));
        let s = c.shares(2);
        assert!(
            (s[0] - 0.75).abs() < 1e-12 && (s[1] - 0.25).abs() < 1e-12,
            "{s:?}"
        );
        // part 1 did not run: the speeds stay
        c.cut(vec![100.0, 100.0]);
        c.add(0, Duration::from_nanos(5));
        assert_eq!(c.shares(2), s);
        // another part count starts even
        assert_eq!(c.shares(4), vec![0.25; 4]);
    }
}
