//! Aggregation of the frames of one protocol stop into means with standard
//! errors, stationarity flags and y-profiles.

use super::contacts::{AgeTracker, Classifier};
use super::frame::{bin_frame, strain_rate, total, BinSums, Layout, Tensor};
use super::snapshot::Snapshot;
use super::stats::{
    blocking, drift, nan_null, ratio_of_means, ratio_of_means_blocked, Drift, Estimate,
};

/// How the measured region is found in each frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Region {
    /// Between the centre lines of the lowest and highest plate (atom types ≥ 2).
    Plates,
    /// A fixed y range.
    Fixed(f64, f64),
}

/// Settings of a stop measurement.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StopSettings {
    /// Contact classification.
    pub classifier: Classifier,
    /// Time step (for reconstructed ages).
    pub dt: f64,
    /// External pressure P_ext (δ = −σ_yx / P_ext; None: no normal load,
    /// and δ is NaN).
    pub p_ext: Option<f64>,
    /// Region.
    pub region: Region,
    /// Number of profile bins.
    pub nbins: usize,
    /// Distance from the region boundaries excluded from the strain-rate fit
    /// and the bulk density.
    pub edge: f64,
    /// Absolute floor of the drift test on ρ.
    pub rho_floor: f64,
    /// With age bursts: only frames at multiples of this are samples; the
    /// others only feed the age reconstruction.
    pub sample_every: Option<u64>,
}

/// Per-frame whole-region series of a stop.
#[derive(Debug, Clone, Default)]
struct Series {
    z: Vec<f64>,
    z_solid: Vec<f64>,
    sigma: [Vec<f64>; 4],
    sigma_f: [Vec<f64>; 4],
    gamma_dot: Vec<f64>,
    nu: Vec<f64>,
    height: Vec<f64>,
    /// Mean x-velocity of the lowest and the highest plate.
    plate_vx: [Vec<f64>; 2],
    grains: Vec<f64>,
    /// Step of each sample.
    step: Vec<u64>,
}

/// Windows of a stop's ρ(t) (relaxation after a step in δ).
pub const RHO_WINDOWS: usize = 40;

/// ρ over one window of consecutive samples: ratio of the window's summed
/// solid and total contacts, with its error from the frame-to-frame scatter
/// (frames within a window are correlated, so the error is a weight for the
/// fit, not a calibrated bar; the relaxation fit scales its errors by χ²).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RhoWindow {
    /// Mid time of the window since the stop's first frame.
    #[serde(deserialize_with = "nan_null::de")]
    pub t: f64,
    /// ρ in the window.
    #[serde(deserialize_with = "nan_null::de")]
    pub rho: f64,
    /// Error of ρ in the window.
    #[serde(deserialize_with = "nan_null::de")]
    pub err: f64,
}

/// Frames below which a stop's errors are not estimated (null with a
/// reason) and the stop is not called stationary.
pub const MIN_ERROR_FRAMES: usize = 4;

/// Tensor components in the order xx, yy, xy, yx (σ_ab = Σ d_a F_b / A).
pub const COMPONENTS: [&str; 4] = ["xx", "yy", "xy", "yx"];

fn comps(t: &Tensor) -> [f64; 4] {
    [t[0][0], t[1][1], t[0][1], t[1][0]]
}

/// Accumulates the frames of one stop.
#[derive(Debug, Clone)]
pub struct StopAccumulator {
    settings: StopSettings,
    ages: AgeTracker,
    warmup_until: Option<u64>,
    first_step: Option<u64>,
    series: Series,
    bins: Vec<Vec<BinSums>>,
    bin_y: Vec<Vec<f64>>,
}

/// One y-bin of a stop's profile.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProfileBin {
    /// Mean bin centre.
    #[serde(deserialize_with = "nan_null::de")]
    pub y: f64,
    /// Order parameter in the bin.
    pub rho: Estimate,
    /// Mean x-velocity.
    pub vx: Estimate,
    /// Area fraction.
    pub nu: Estimate,
    /// Contacts per frame.
    #[serde(deserialize_with = "nan_null::de")]
    pub z: f64,
    /// |ρ(first half) − ρ(second half)| of the record window (drift).
    #[serde(deserialize_with = "nan_null::de")]
    pub rho_drift: f64,
    /// |Vx(first half) − Vx(second half)|.
    #[serde(deserialize_with = "nan_null::de")]
    pub vx_drift: f64,
}

/// The measured means of one stop.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StopResult {
    /// Frames used.
    pub frames: usize,
    /// Order parameter ρ = ⟨Z_s⟩/⟨Z⟩ (ratio of averages).
    pub rho: Estimate,
    /// Contacts in the region per frame.
    pub z: Estimate,
    /// Total stress σ (xx, yy, xy, yx).
    pub sigma: [Estimate; 4],
    /// Fluid part σ^f (xx, yy, xy, yx).
    pub sigma_fluid: [Estimate; 4],
    /// Normalised shear stress δ = −σ_yx / P_ext.
    pub delta: Estimate,
    /// q = σ^f_yx / σ_yx.
    pub q: Estimate,
    /// q_x = σ^f_xx / σ_xx.
    pub q_x: Estimate,
    /// q_y = σ^f_yy / σ_yy.
    pub q_y: Estimate,
    /// Strain rate γ̇ = ∂Vx/∂y in the bulk.
    pub gamma_dot: Estimate,
    /// Bulk area fraction ν.
    pub nu: Estimate,
    /// Region height.
    pub height: Estimate,
    /// Mean x-velocity of the bottom and the top plate (NaN with fewer than
    /// two plates; NaN in records written before it was measured).
    #[serde(default = "no_plates")]
    pub plate_vx: [Estimate; 2],
    /// Stationarity of the per-frame ρ.
    pub drift_rho: Drift,
    /// Stationarity of γ̇.
    pub drift_gamma_dot: Drift,
    /// Both stationary.
    pub stationary: bool,
    /// Why the errors are null, when the stop has too few frames to
    /// estimate them (fewer than [`MIN_ERROR_FRAMES`]); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unestimated: Option<String>,
    /// The quantities whose blocking found no plateau, so that their error
    /// is a lower bound (`stats::Blocking::converged`; a stop of too few
    /// frames is `unestimated` instead); absent in records made before
    /// 2026-12-24, which did not record it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower_bound_errors: Option<Vec<String>>,
    /// y-profile (absent in the compacted partial-window records).
    #[serde(default)]
    pub profile: Vec<ProfileBin>,
    /// ρ(t) in up to [`RHO_WINDOWS`] windows of equal sample count.
    #[serde(default)]
    pub rho_t: Vec<RhoWindow>,
}

const NAN_ESTIMATE: Estimate = Estimate {
    mean: f64::NAN,
    err: f64::NAN,
};

fn no_plates() -> [Estimate; 2] {
    [NAN_ESTIMATE; 2]
}

impl StopResult {
    /// A stop of no frames: every estimate NaN, drifts NaN and not
    /// relaxing, not stationary, no profile. The template of synthetic
    /// stops (tests of the analysis set the fields they exercise).
    pub fn blank() -> Self {
        let drift = Drift {
            first: NAN_ESTIMATE,
            second: NAN_ESTIMATE,
            z_halves: f64::NAN,
            trend: NAN_ESTIMATE,
            z_trend: f64::NAN,
            relaxing: false,
        };
        StopResult {
            frames: 0,
            rho: NAN_ESTIMATE,
            z: NAN_ESTIMATE,
            sigma: [NAN_ESTIMATE; 4],
            sigma_fluid: [NAN_ESTIMATE; 4],
            delta: NAN_ESTIMATE,
            q: NAN_ESTIMATE,
            q_x: NAN_ESTIMATE,
            q_y: NAN_ESTIMATE,
            gamma_dot: NAN_ESTIMATE,
            nu: NAN_ESTIMATE,
            height: NAN_ESTIMATE,
            plate_vx: no_plates(),
            drift_rho: drift,
            drift_gamma_dot: drift,
            stationary: false,
            unestimated: None,
            lower_bound_errors: None,
            profile: Vec::new(),
            rho_t: Vec::new(),
        }
    }
}

/// Each plate's (mean y, mean x-velocity), lowest first (plates are atom
/// types ≥ 2).
fn plates_of(frame: &Snapshot) -> Vec<(f64, f64)> {
    let mut kinds: Vec<u32> = frame
        .grains
        .iter()
        .map(|g| g.kind)
        .filter(|&k| k >= 2)
        .collect();
    kinds.sort_unstable();
    kinds.dedup();
    let mut v: Vec<(f64, f64)> = kinds
        .iter()
        .map(|&kind| {
            let (sy, sv, n) = frame
                .grains
                .iter()
                .filter(|g| g.kind == kind)
                .fold((0.0, 0.0, 0.0), |(sy, sv, n), g| {
                    (sy + g.x[1], sv + g.v[0], n + 1.0)
                });
            (sy / n, sv / n)
        })
        .collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v
}

fn region_of(frame: &Snapshot, region: Region, plates: &[(f64, f64)]) -> (f64, f64) {
    match region {
        Region::Fixed(a, b) => (a, b),
        Region::Plates => match plates {
            [] => (frame.geom.ylo, frame.geom.yhi),
            [one] => (one.0, frame.geom.yhi),
            [first, .., last] => (first.0, last.0),
        },
    }
}

impl StopAccumulator {
    /// A new stop.
    pub fn new(settings: StopSettings) -> Self {
        Self {
            settings,
            ages: AgeTracker::default(),
            warmup_until: None,
            first_step: None,
            series: Series::default(),
            bins: Vec::new(),
            bin_y: Vec::new(),
        }
    }

    /// Add a frame. With reconstructed ages, frames within t_c of the stop's
    /// first frame only prime the age tracker (their contacts' ages are unknown).
    pub fn push(&mut self, frame: &Snapshot) {
        let s = self.settings;
        let ages = self.ages.ages(frame, s.dt);
        self.first_step.get_or_insert(frame.step);
        let exact = frame.contacts.iter().all(|c| c.age.is_some());
        let until = *self
            .warmup_until
            .get_or_insert(frame.step + (s.classifier.t_c / s.dt).ceil() as u64);
        if !exact && frame.step < until {
            return;
        }
        if self
            .settings
            .sample_every
            .is_some_and(|n| !frame.step.is_multiple_of(n))
        {
            return;
        }
        let plates = plates_of(frame);
        let (y0, y1) = region_of(frame, s.region, &plates);
        let layout = Layout {
            y0,
            y1,
            nbins: s.nbins,
            lx: frame.geom.lx,
        };
        let bins = bin_frame(frame, &layout, &s.classifier, &ages);
        let t = total(&bins);
        let se = &mut self.series;
        se.z.push(t.z);
        se.z_solid.push(t.z_solid);
        let sig = comps(&t.stress());
        let sig_f = comps(&t.stress_fluid());
        for k in 0..4 {
            se.sigma[k].push(sig[k]);
            se.sigma_f[k].push(sig_f[k]);
        }
        if let Some(g) = strain_rate(&bins, &layout, s.edge) {
            se.gamma_dot.push(g);
        }
        // bulk area fraction: bins whose centres are at least `edge` inside
        let mut bulk = BinSums::default();
        for (k, b) in bins.iter().enumerate() {
            let (lo, hi) = layout.edges(k);
            let yc = 0.5 * (lo + hi);
            if yc >= y0 + s.edge && yc <= y1 - s.edge {
                bulk.add(b);
            }
        }
        if bulk.area > 0.0 {
            se.nu.push(bulk.grain_area / bulk.area);
        }
        se.height.push(y1 - y0);
        if let [first, .., last] = plates.as_slice() {
            se.plate_vx[0].push(first.1);
            se.plate_vx[1].push(last.1);
        }
        se.grains.push(t.grains);
        se.step.push(frame.step);
        self.bin_y.push(
            (0..layout.nbins())
                .map(|k| {
                    let (lo, hi) = layout.edges(k);
                    0.5 * (lo + hi)
                })
                .collect(),
        );
        self.bins.push(bins);
    }

    /// Frames used so far.
    pub fn frames(&self) -> usize {
        self.series.z.len()
    }

    /// The stop's means and errors; None without frames.
    pub fn finish(&self) -> Option<StopResult> {
        self.finish_fraction(1.0)
    }

    /// The stop measured on the first `fraction` of its frames (error and
    /// bias against averaging time).
    pub fn finish_fraction(&self, fraction: f64) -> Option<StopResult> {
        let n = self.series.z.len();
        let k = ((fraction.clamp(0.0, 1.0) * n as f64).ceil() as usize).min(n);
        if k == 0 {
            return None;
        }
        if k == n {
            return self.finish_series(&self.series, &self.bins, &self.bin_y);
        }
        let s = &self.series;
        let cut = |v: &Vec<f64>| v[..k.min(v.len())].to_vec();
        let part = Series {
            z: cut(&s.z),
            z_solid: cut(&s.z_solid),
            sigma: std::array::from_fn(|c| cut(&s.sigma[c])),
            sigma_f: std::array::from_fn(|c| cut(&s.sigma_f[c])),
            gamma_dot: cut(&s.gamma_dot),
            nu: cut(&s.nu),
            height: cut(&s.height),
            plate_vx: std::array::from_fn(|k| cut(&s.plate_vx[k])),
            grains: cut(&s.grains),
            step: s.step[..k.min(s.step.len())].to_vec(),
        };
        self.finish_series(&part, &self.bins[..k], &self.bin_y[..k])
    }

    fn rho_windows(&self, se: &Series) -> Vec<RhoWindow> {
        let n = se.z.len();
        let w = RHO_WINDOWS.min(n / 4);
        let t0 = self.first_step.unwrap_or(0);
        (0..w)
            .filter_map(|k| {
                let (a, b) = (k * n / w, (k + 1) * n / w);
                let r = ratio_of_means(&se.z_solid[a..b], &se.z[a..b]);
                let mid = 0.5 * (se.step[a] + se.step[b - 1]) as f64;
                r.mean.is_finite().then_some(RhoWindow {
                    t: (mid - t0 as f64) * self.settings.dt,
                    rho: r.mean,
                    err: r.err,
                })
            })
            .collect()
    }

    fn finish_series(
        &self,
        se: &Series,
        bins: &[Vec<BinSums>],
        bin_y: &[Vec<f64>],
    ) -> Option<StopResult> {
        if se.z.is_empty() {
            return None;
        }
        let mut low = LowerBounds::default();
        let sigma: [Estimate; 4] =
            std::array::from_fn(|k| low.est(&format!("sigma_{}", COMPONENTS[k]), &se.sigma[k]));
        let sigma_fluid: [Estimate; 4] =
            std::array::from_fn(|k| low.est(&format!("sigma_f_{}", COMPONENTS[k]), &se.sigma_f[k]));
        let p = self.settings.p_ext.unwrap_or(f64::NAN);
        let delta = Estimate {
            mean: -sigma[3].mean / p,
            err: sigma[3].err / p.abs(),
        };
        let per_frame_rho: Vec<f64> = se
            .z_solid
            .iter()
            .zip(&se.z)
            .filter(|(_, &z)| z > 0.0)
            .map(|(s, z)| s / z)
            .collect();
        let drift_rho = drift(&per_frame_rho, self.settings.rho_floor);
        let drift_gamma_dot = drift(&se.gamma_dot, 0.0);
        let profile = profile_of(bins, bin_y);
        let n = se.z.len();
        let few = (n < MIN_ERROR_FRAMES).then(|| {
            format!(
                "{n} frame(s): errors and the drift test need at least {MIN_ERROR_FRAMES} \
                 (blocking needs a scatter, the drift test two halves); record longer"
            )
        });
        let rho = low.ratio("rho", &se.z_solid, &se.z);
        let z = low.est("z", &se.z);
        let q = low.ratio("q", &se.sigma_f[3], &se.sigma[3]);
        let q_x = low.ratio("q_x", &se.sigma_f[0], &se.sigma[0]);
        let q_y = low.ratio("q_y", &se.sigma_f[1], &se.sigma[1]);
        let gamma_dot = low.est("gamma_dot", &se.gamma_dot);
        let nu = low.est("nu", &se.nu);
        let height = low.est("height", &se.height);
        let plate_vx = [
            low.est("plate_vx_bottom", &se.plate_vx[0]),
            low.est("plate_vx_top", &se.plate_vx[1]),
        ];
        let mut result = StopResult {
            frames: n,
            rho,
            z,
            q,
            q_x,
            q_y,
            sigma,
            sigma_fluid,
            delta,
            gamma_dot,
            nu,
            height,
            plate_vx,
            stationary: few.is_none() && !drift_rho.relaxing && !drift_gamma_dot.relaxing,
            lower_bound_errors: few.is_none().then_some(low.0),
            unestimated: few,
            drift_rho,
            drift_gamma_dot,
            profile,
            rho_t: self.rho_windows(se),
        };
        if result.unestimated.is_some() {
            result.forget_errors();
        }
        Some(result)
    }
}

impl StopResult {
    /// Null every error and profile drift of an unestimated stop: blocking
    /// two or three frames returns the largest level's error (|x1 − x2|/2
    /// for two), a number without a scatter behind it that a fit would
    /// weigh like any other, and one frame has no halves to drift between.
    fn forget_errors(&mut self) {
        let mut estimates: Vec<&mut Estimate> = vec![
            &mut self.rho,
            &mut self.z,
            &mut self.q,
            &mut self.q_x,
            &mut self.q_y,
            &mut self.delta,
            &mut self.gamma_dot,
            &mut self.nu,
            &mut self.height,
        ];
        estimates.extend(self.sigma.iter_mut());
        estimates.extend(self.sigma_fluid.iter_mut());
        estimates.extend(self.plate_vx.iter_mut());
        for bin in &mut self.profile {
            estimates.extend([&mut bin.rho, &mut bin.vx, &mut bin.nu]);
            bin.rho_drift = f64::NAN;
            bin.vx_drift = f64::NAN;
        }
        for e in estimates {
            e.err = f64::NAN;
        }
    }
}

/// The names of a stop's quantities whose blocking error did not converge.
#[derive(Default)]
struct LowerBounds(Vec<String>);

impl LowerBounds {
    /// The blocking estimate of `x` (NaN for an empty series), noting
    /// `name` when its error is a lower bound (a NaN series, e.g. no
    /// plates, is not noted).
    fn est(&mut self, name: &str, x: &[f64]) -> Estimate {
        let b = blocking(x);
        self.note(name, b.converged || !b.estimate.mean.is_finite());
        b.estimate
    }

    /// [`ratio_of_means`], noting `name` likewise.
    fn ratio(&mut self, name: &str, a: &[f64], b: &[f64]) -> Estimate {
        let (e, converged) = ratio_of_means_blocked(a, b);
        self.note(name, converged || !e.mean.is_finite());
        e
    }

    fn note(&mut self, name: &str, fine: bool) {
        if !fine {
            self.0.push(name.to_string());
        }
    }
}

/// The stop's profile: per bin its mean height, ρ and Vx as ratios of the
/// frames' sums, their half-window drifts, the area fraction and the mean
/// contact count.
fn profile_of(bins: &[Vec<BinSums>], bin_y: &[Vec<f64>]) -> Vec<ProfileBin> {
    let nb = bins[0].len();
    (0..nb)
        .map(|k| {
            let zs: Vec<f64> = bins.iter().map(|b| b[k].z_solid).collect();
            let z: Vec<f64> = bins.iter().map(|b| b[k].z).collect();
            let px: Vec<f64> = bins.iter().map(|b| b[k].momentum[0]).collect();
            let m: Vec<f64> = bins.iter().map(|b| b[k].mass).collect();
            let nu: Vec<f64> = bins.iter().map(|b| b[k].grain_area / b[k].area).collect();
            let y = bin_y.iter().map(|v| v[k]).sum::<f64>() / bin_y.len() as f64;
            let h = zs.len() / 2;
            let halves = |a: &[f64], b: &[f64]| {
                if h == 0 {
                    0.0
                } else {
                    (ratio_of_means(&a[..h], &b[..h]).mean - ratio_of_means(&a[h..], &b[h..]).mean)
                        .abs()
                }
            };
            ProfileBin {
                rho_drift: halves(&zs, &z),
                vx_drift: halves(&px, &m),
                y,
                rho: ratio_of_means(&zs, &z),
                vx: ratio_of_means(&px, &m),
                nu: blocking(&nu).estimate,
                z: z.iter().sum::<f64>() / z.len() as f64,
            }
        })
        .collect()
}
