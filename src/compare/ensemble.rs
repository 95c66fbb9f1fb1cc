//! The statistical tier: means over an ensemble of independent runs (seeds),
//! with an error that contains both the within-run block errors and the
//! run-to-run spread, and the z-score of two engines' ensembles.
//!
//! Dense flows are chaotic: two seeds of one engine differ near the
//! transitions by many block errors (docs/physics.md §6.3), so the error of an
//! ensemble mean is sqrt(max(s², ⟨e²⟩)/n) with s the sample standard
//! deviation of the n run means and e their block errors — the spread when
//! it dominates, the block errors when the runs agree better than their
//! errors (or n = 1).

use crate::measure::stats::Estimate;

/// An ensemble mean.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EnsembleEstimate {
    /// Mean of the run means.
    pub mean: f64,
    /// Its standard error (spread and block errors, see module docs).
    pub err: f64,
    /// Sample standard deviation of the run means (0 for one run).
    pub spread: f64,
    /// RMS block error of the runs.
    pub block_err: f64,
    /// Runs.
    pub n: usize,
}

/// Combine run means (skipping non-finite ones).
pub fn ensemble(runs: &[Estimate]) -> Option<EnsembleEstimate> {
    let good: Vec<&Estimate> = runs.iter().filter(|e| e.mean.is_finite()).collect();
    let n = good.len();
    if n == 0 {
        return None;
    }
    let nf = n as f64;
    let mean = good.iter().map(|e| e.mean).sum::<f64>() / nf;
    let spread = if n > 1 {
        (good.iter().map(|e| (e.mean - mean).powi(2)).sum::<f64>() / (nf - 1.0)).sqrt()
    } else {
        0.0
    };
    let block_err = (good
        .iter()
        .map(|e| {
            if e.err.is_finite() {
                e.err * e.err
            } else {
                0.0
            }
        })
        .sum::<f64>()
        / nf)
        .sqrt();
    Some(EnsembleEstimate {
        mean,
        err: (spread.max(block_err).powi(2) / nf).sqrt(),
        spread,
        block_err,
        n,
    })
}

/// z above which two ensembles disagree. 4σ: with ~100 checks per
/// validation the family-wise false-alarm rate of Gaussian errors is 0.6%.
/// Where an error is the spread of a few seeds, z is Student-t like with
/// about n − 1 degrees of freedom a side, and its tails are heavier: the
/// two-sided rate beyond 4 is 1.6 % a check for 3 seeds a side (Welch: 4
/// dof), 5.7 % at 2 dof (two seeds a side) and 16 % at 1 (one side's
/// spread of two seeds alone). That is the price of few seeds; with one run
/// a side the error has no spread at all, which the report states.
pub const Z_TOL: f64 = 4.0;

/// Outcome of comparing two ensembles.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Verdict {
    /// |a − b| / sqrt(σa² + σb²).
    pub z: f64,
    /// (a − b) / |b|.
    pub rel_diff: f64,
    /// Absolute floor on |a − b| below which the pair passes whatever z says.
    pub abs_floor: f64,
    /// z ≤ Z_TOL or |a − b| ≤ abs_floor.
    pub pass: bool,
}

/// Compare `a` (native) with `b` (reference).
pub fn compare(a: &EnsembleEstimate, b: &EnsembleEstimate, abs_floor: f64) -> Verdict {
    let d = a.mean - b.mean;
    let s = (a.err * a.err + b.err * b.err).sqrt();
    let z = if s > 0.0 {
        d.abs() / s
    } else if d == 0.0 {
        0.0
    } else {
        f64::INFINITY
    };
    Verdict {
        z,
        rel_diff: if b.mean != 0.0 {
            d / b.mean.abs()
        } else {
            f64::NAN
        },
        abs_floor,
        pass: z <= Z_TOL || d.abs() <= abs_floor,
    }
}

/// Two-sided p below which two engines' seeds have an estimate at different
/// rates: that of |z| > [`Z_TOL`] for a Gaussian (6.3e-5).
pub const P_TOL: f64 = 6.3e-5;

/// Two-sided p of Fisher's exact test that `a` = (k, n), k of n seeds with
/// an estimate, and `b` come from one rate: the probability, given the
/// margins, of every table at most as likely as the one observed. With three
/// seeds a side it is at least 0.1 (0 of 3 against 3 of 3): a quantity one
/// engine could not estimate in a few seeds is no evidence of a difference.
pub fn fisher_exact(a: (usize, usize), b: (usize, usize)) -> f64 {
    let ln_choose = |n: usize, k: usize| -> f64 {
        let lf = |m: usize| (1..=m).map(|i| (i as f64).ln()).sum::<f64>();
        lf(n) - lf(k) - lf(n - k)
    };
    let (k, n) = (a.0 + b.0, a.1 + b.1);
    if a.0 > a.1 || b.0 > b.1 || n == 0 {
        return f64::NAN;
    }
    let ln_p = |x: usize| ln_choose(a.1, x) + ln_choose(b.1, k - x) - ln_choose(n, k);
    let seen = ln_p(a.0);
    // the tables with the same margins: x of a's seeds, k − x of b's
    let lo = k.saturating_sub(b.1);
    let hi = k.min(a.1);
    let p: f64 = (lo..=hi)
        .map(ln_p)
        .filter(|&l| l <= seen + 1e-9)
        .map(f64::exp)
        .sum();
    p.min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn e(mean: f64, err: f64) -> Estimate {
        Estimate { mean, err }
    }

    /// Fisher's exact test against its closed forms: 0 of 3 against 3 of 3
    /// has two tables as extreme, each 1/C(6,3) = 1/20; equal rates give 1;
    /// 1 of 4 against 4 of 4 is (C(4,1)C(4,4) + C(4,4)C(4,1)) / C(8,5) =
    /// 8/56 (the tables with 1 and 4 successes of the first group).
    #[test]
    fn fisher_exact_matches_its_closed_forms() {
        assert!((fisher_exact((0, 3), (3, 3)) - 0.1).abs() < 1e-12);
        assert!((fisher_exact((3, 3), (0, 3)) - 0.1).abs() < 1e-12);
        assert!((fisher_exact((2, 4), (2, 4)) - 1.0).abs() < 1e-12);
        assert!((fisher_exact((1, 4), (4, 4)) - 8.0 / 56.0).abs() < 1e-12);
        // ten seeds each, none against all: 2 / C(20, 10)
        let p = fisher_exact((0, 10), (10, 10));
        assert!((p - 2.0 / 184_756.0).abs() < 1e-15 && p < P_TOL);
        assert!(fisher_exact((4, 3), (0, 3)).is_nan());
    }

    #[test]
    fn spread_dominates_when_runs_disagree() {
        let x = ensemble(&[e(0.1, 0.01), e(0.5, 0.01), e(0.3, 0.01)]).expect("ensemble");
        assert!((x.mean - 0.3).abs() < 1e-12);
        assert!((x.spread - 0.2).abs() < 1e-12);
        assert!((x.err - 0.2 / 3f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn block_errors_dominate_when_runs_agree_or_alone() {
        let x = ensemble(&[e(0.3, 0.05)]).expect("ensemble");
        assert_eq!((x.err, x.n), (0.05, 1));
        let y = ensemble(&[e(0.30, 0.05), e(0.301, 0.05)]).expect("ensemble");
        assert!((y.err - 0.05 / 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn verdict_uses_z_and_the_floor() {
        let a = ensemble(&[e(1.0, 0.0)]).expect("a");
        let b = ensemble(&[e(0.99, 0.0)]).expect("b");
        assert!(!compare(&a, &b, 0.0).pass);
        assert!(compare(&a, &b, 0.02).pass);
        let c = ensemble(&[e(0.5, 0.1)]).expect("c");
        let d = ensemble(&[e(0.8, 0.1)]).expect("d");
        let v = compare(&c, &d, 0.0);
        assert!((v.z - 0.3 / 0.02f64.sqrt()).abs() < 1e-12 && v.pass);
    }
}
