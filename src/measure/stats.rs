//! Error bars of correlated time series.
//!
//! - [`blocking`]: Flyvbjerg–Petersen block averaging (J. Chem. Phys. 91, 461
//!   (1989)) with the automatic block choice of Lee, Drummond & Needs (Phys.
//!   Rev. B 83, 245120 (2011), the criterion pyblock uses):
//!   the smallest block size B with B³ > 2 n (σ²_B/σ²_1)².
//! - [`ratio_of_means`]: a ratio of averages ā/b̄ with the delta method on the
//!   linearised series (a − r b)/b̄, blocked the same way.
//! - [`drift`]: stationarity test, first half against second half.

/// A mean with its standard error. A value that could not be estimated is
/// NaN in memory and `null` in JSON (serde_json writes non-finite floats as
/// `null`; [`nan_null`] reads them back).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Estimate {
    /// The mean.
    #[serde(deserialize_with = "nan_null::de")]
    pub mean: f64,
    /// Its standard error (from blocking).
    #[serde(deserialize_with = "nan_null::de")]
    pub err: f64,
}

/// Reading back the `null` that serde_json writes for a non-finite float.
pub mod nan_null {
    use serde::{Deserialize, Deserializer};

    /// A float, or NaN for `null`.
    pub fn de<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

impl Estimate {
    /// z-score of the difference of two independent estimates.
    pub fn z(&self, other: &Estimate) -> f64 {
        let s = (self.err * self.err + other.err * other.err).sqrt();
        if s == 0.0 {
            if self.mean == other.mean {
                0.0
            } else {
                f64::INFINITY
            }
        } else {
            (self.mean - other.mean).abs() / s
        }
    }
}

/// Result of a blocking analysis.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Blocking {
    /// Mean and standard error at the chosen block size.
    pub estimate: Estimate,
    /// Chosen block size (samples per block).
    pub block: usize,
    /// Standard error at each level (block sizes 1, 2, 4, ...).
    pub levels: Vec<f64>,
    /// The criterion was met (false: the series is too short for its
    /// correlation time; the error is then the largest-level value, a lower bound).
    pub converged: bool,
    /// Integrated correlation time estimate in samples: (σ_B/σ_1)² / 2.
    pub tau: f64,
}

/// Block-average a series (Flyvbjerg–Petersen with the Lee–Drummond–Needs choice).
pub fn blocking(x: &[f64]) -> Blocking {
    let n = x.len();
    if n == 0 {
        return Blocking {
            estimate: Estimate {
                mean: f64::NAN,
                err: f64::NAN,
            },
            block: 0,
            levels: Vec::new(),
            converged: false,
            tau: f64::NAN,
        };
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    if n == 1 {
        // one sample has no scatter: its error is unknown, not zero
        return Blocking {
            estimate: Estimate {
                mean,
                err: f64::NAN,
            },
            block: 1,
            levels: vec![0.0],
            converged: false,
            tau: 0.5,
        };
    }
    let mut data: Vec<f64> = x.to_vec();
    let mut levels = Vec::new();
    let mut var1 = None;
    let mut block = 1usize;
    let mut chosen: Option<(usize, f64)> = None;
    while data.len() >= 2 {
        let m = data.len();
        let mu = data.iter().sum::<f64>() / m as f64;
        let var = data.iter().map(|v| (v - mu) * (v - mu)).sum::<f64>() / (m - 1) as f64;
        let se = (var / m as f64).sqrt();
        levels.push(se);
        // variance of the block means scaled to a per-sample variance
        let var_per_sample = var * block as f64;
        let v1 = *var1.get_or_insert(var_per_sample);
        if chosen.is_none() {
            let ratio = if v1 > 0.0 { var_per_sample / v1 } else { 1.0 };
            if (block as f64).powi(3) > 2.0 * n as f64 * ratio * ratio {
                chosen = Some((block, se));
            }
        }
        data = data.chunks_exact(2).map(|c| 0.5 * (c[0] + c[1])).collect();
        block *= 2;
    }
    let (converged, (block, err)) = match chosen {
        Some(c) => (true, c),
        None => (
            false,
            (block / 2, levels.iter().copied().fold(0.0, f64::max)),
        ),
    };
    let se1 = levels[0];
    let tau = if se1 > 0.0 {
        0.5 * (err / se1).powi(2)
    } else {
        0.5
    };
    Blocking {
        estimate: Estimate { mean, err },
        block,
        levels,
        converged,
        tau,
    }
}

/// Ratio of averages r = ā / b̄ of two aligned series, with the delta-method
/// error: SE(r) = SE of the mean of (a_t − r b_t)/b̄, by blocking.
pub fn ratio_of_means(a: &[f64], b: &[f64]) -> Estimate {
    ratio_of_means_blocked(a, b).0
}

/// [`ratio_of_means`] and whether its blocking error converged (false: the
/// error is a lower bound, [`Blocking::converged`]).
pub fn ratio_of_means_blocked(a: &[f64], b: &[f64]) -> (Estimate, bool) {
    assert_eq!(
        a.len(),
        b.len(),
        "ratio_of_means: series of different length"
    );
    let n = a.len() as f64;
    let ma = a.iter().sum::<f64>() / n;
    let mb = b.iter().sum::<f64>() / n;
    if mb == 0.0 {
        let nan = Estimate {
            mean: f64::NAN,
            err: f64::NAN,
        };
        return (nan, true);
    }
    let r = ma / mb;
    let u: Vec<f64> = a.iter().zip(b).map(|(x, y)| (x - r * y) / mb).collect();
    let b = blocking(&u);
    let e = Estimate {
        mean: r,
        err: b.estimate.err,
    };
    (e, b.converged)
}

/// Stationarity check of a series: first half against second half, and a
/// linear trend fit whose slope error is inflated by the blocked correlation
/// time of the residuals.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Drift {
    /// First half.
    pub first: Estimate,
    /// Second half.
    pub second: Estimate,
    /// |first − second| / combined error.
    #[serde(deserialize_with = "nan_null::de")]
    pub z_halves: f64,
    /// Fitted change over the whole window (slope × length), with its error.
    pub trend: Estimate,
    /// |trend| / its error.
    #[serde(deserialize_with = "nan_null::de")]
    pub z_trend: f64,
    /// Either test exceeds [`DRIFT_Z`] and the change exceeds the absolute floor.
    pub relaxing: bool,
}

/// z above which a stop is flagged as still relaxing (3σ: a 0.3% false alarm
/// rate per test for a stationary Gaussian series).
pub const DRIFT_Z: f64 = 3.0;

/// Stationarity of a series. `abs_tol` is an absolute floor on the change
/// (near-constant series, e.g. ρ = 1 in a jammed stop, have vanishing errors).
pub fn drift(x: &[f64], abs_tol: f64) -> Drift {
    let n = x.len();
    let h = n / 2;
    let first = blocking(&x[..h]).estimate;
    let second = blocking(&x[h..]).estimate;
    let z_halves = first.z(&second);
    // trend fit x = m + b (t − t̄), t = 0..n−1
    let nf = n as f64;
    let tbar = (nf - 1.0) / 2.0;
    let mean = x.iter().sum::<f64>() / nf;
    let stt: f64 = (0..n).map(|t| (t as f64 - tbar).powi(2)).sum();
    let slope = if stt > 0.0 {
        x.iter()
            .enumerate()
            .map(|(t, v)| (t as f64 - tbar) * (v - mean))
            .sum::<f64>()
            / stt
    } else {
        0.0
    };
    let resid: Vec<f64> = x
        .iter()
        .enumerate()
        .map(|(t, v)| v - mean - slope * (t as f64 - tbar))
        .collect();
    let b = blocking(&resid);
    let inflation = if b.levels.first().is_some_and(|&s| s > 0.0) {
        (b.estimate.err / b.levels[0]).powi(2).max(1.0)
    } else {
        1.0
    };
    let var_r = if n > 2 {
        resid.iter().map(|r| r * r).sum::<f64>() / (nf - 2.0)
    } else {
        0.0
    };
    let slope_err = if stt > 0.0 {
        (var_r / stt * inflation).sqrt()
    } else {
        0.0
    };
    let trend = Estimate {
        mean: slope * nf,
        err: slope_err * nf,
    };
    let z_trend = if trend.err > 0.0 {
        trend.mean.abs() / trend.err
    } else if trend.mean == 0.0 {
        0.0
    } else {
        f64::INFINITY
    };
    let change = (first.mean - second.mean).abs().max(trend.mean.abs());
    Drift {
        first,
        second,
        z_halves,
        trend,
        z_trend,
        relaxing: (z_halves > DRIFT_Z || z_trend > DRIFT_Z) && change > abs_tol,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn gaussian(rng: &mut SplitMix64) -> f64 {
        // Box–Muller
        let u1 = rng.uniform().max(1e-300);
        let u2 = rng.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    fn ar1(phi: f64, n: usize, seed: u64) -> Vec<f64> {
        let mut rng = SplitMix64::new(seed);
        let mut x = 0.0;
        let mut out = Vec::with_capacity(n);
        for _ in 0..1000 {
            x = phi * x + gaussian(&mut rng);
        }
        for _ in 0..n {
            x = phi * x + gaussian(&mut rng);
            out.push(x);
        }
        out
    }

    #[test]
    fn a_ratio_reports_whether_its_blocking_converged() {
        // 2^17 independent samples: a plateau; 24 samples of a slow AR(1):
        // none
        let a: Vec<f64> = ar1(0.0, 1 << 17, 5).iter().map(|x| 2.0 + x).collect();
        let b = vec![1.0; a.len()];
        let (e, converged) = ratio_of_means_blocked(&a, &b);
        assert!(converged && (e.mean - 2.0).abs() < 0.02, "{e:?}");
        // the delta method: a_t = 2 b_t + x_t with b_t = 1 + y_t / 2 (x, y
        // independent, unit variance) has a − r b ≈ x, so SE(r) = 1/√n / b̄
        let n = 1 << 17;
        let (x, y) = (ar1(0.0, n, 7), ar1(0.0, n, 8));
        let b: Vec<f64> = y.iter().map(|y| 1.0 + 0.5 * y).collect();
        let a: Vec<f64> = b.iter().zip(&x).map(|(b, x)| 2.0 * b + x).collect();
        let (e, converged) = ratio_of_means_blocked(&a, &b);
        let truth = 1.0 / (n as f64).sqrt();
        assert!(
            converged && (e.err / truth - 1.0).abs() < 0.1,
            "{e:?} against {truth}"
        );
        let slow: Vec<f64> = ar1(0.99, 24, 6).iter().map(|x| 2.0 + x).collect();
        let (_, converged) = ratio_of_means_blocked(&slow, &[1.0; 24]);
        assert!(!converged);
    }

    #[test]
    fn blocking_recovers_the_ar1_standard_error_within_ten_percent() {
        // AR(1) x_t = φ x_{t−1} + ε_t: Var x = 1/(1−φ²), and the standard error
        // of the mean of n samples is sqrt(Var x (1+φ)/(1−φ) / n) for n ≫ τ.
        for phi in [0.0, 0.5, 0.9, 0.97] {
            let n = 1 << 17;
            let mut ratios = Vec::new();
            for seed in 0..8 {
                let x = ar1(phi, n, 100 + seed);
                let b = blocking(&x);
                assert!(b.converged, "φ = {phi}: not converged");
                let truth =
                    ((1.0 / (1.0 - phi * phi)) * (1.0 + phi) / (1.0 - phi) / n as f64).sqrt();
                ratios.push(b.estimate.err / truth);
            }
            let mean_ratio = ratios.iter().sum::<f64>() / ratios.len() as f64;
            assert!(
                (mean_ratio - 1.0).abs() < 0.1,
                "φ = {phi}: estimated/true = {mean_ratio}"
            );
        }
    }

    #[test]
    fn ratio_error_matches_the_spread_over_replicas() {
        // a_t = 0.3 b_t + noise with correlated b: compare the delta-method error
        // with the standard deviation of the ratio over independent replicas.
        let mut ratios = Vec::new();
        let mut errs = Vec::new();
        for seed in 0..40 {
            let b: Vec<f64> = ar1(0.8, 4096, seed).iter().map(|v| 10.0 + v).collect();
            let noise = ar1(0.5, 4096, 1000 + seed);
            let a: Vec<f64> = b
                .iter()
                .zip(&noise)
                .map(|(y, e)| 0.3 * y + 0.2 * e)
                .collect();
            let r = ratio_of_means(&a, &b);
            ratios.push(r.mean);
            errs.push(r.err);
        }
        let m = ratios.iter().sum::<f64>() / 40.0;
        let sd = (ratios.iter().map(|r| (r - m) * (r - m)).sum::<f64>() / 39.0).sqrt();
        let mean_err = errs.iter().sum::<f64>() / 40.0;
        assert!((m - 0.3).abs() < 3.0 * sd / 40f64.sqrt());
        // the spread of 40 replicas is itself uncertain by ~11%
        assert!(
            (mean_err / sd - 1.0).abs() < 0.3,
            "err {mean_err} vs spread {sd}"
        );
    }

    #[test]
    fn drift_flags_a_trend_and_passes_a_stationary_series() {
        // false alarms on stationary AR(1) series: at most a few in 50
        let alarms = (0..50)
            .filter(|&s| drift(&ar1(0.9, 8192, 500 + s), 0.0).relaxing)
            .count();
        assert!(alarms <= 3, "{alarms} false alarms in 50");
        // an exponential relaxation whose half means differ by ~6 standard
        // errors of a half mean (≈ 0.16) is caught
        let x = ar1(0.9, 8192, 7);
        let relax: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(i, v)| v + 4.0 * (-(i as f64) / 3000.0).exp())
            .collect();
        let d = drift(&relax, 0.0);
        assert!(d.relaxing, "{d:?}");
        assert!(!drift(&relax, 10.0).relaxing, "absolute floor ignored");
        // a constant series is stationary, not flagged, with zero error
        let c = vec![1.0; 100];
        let d = drift(&c, 1e-3);
        assert!(!d.relaxing);
        assert_eq!(d.first.err, 0.0);
    }
}
