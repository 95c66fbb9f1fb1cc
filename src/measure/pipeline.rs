//! A run measured stop by stop: settings derived from the scene, frames fed
//! from the native engine in memory or from dumps, one [`StopRow`] per
//! recorded segment.

use crate::engine::System;
use crate::run::FrameObserver;
use crate::scene::{Drive, Scene, Segment, SegmentKind};

use super::contacts::Classifier;
use super::snapshot::Snapshot;
use super::stop::{Region, StopAccumulator, StopResult, StopSettings};

/// Relative tolerance of the Coulomb-cap test |Ft| ≥ μ|Fn|(1 − tol) when a
/// dump has no sliding flag (LAMMPS). LAMMPS' per-contact output comes from
/// `single()` (end-of-step velocities in the tangential damping), so a
/// contact capped in the step shows |Ft|/μ|Fn| slightly below 1: measured on
/// a flowing Couette cell (native run with `contact_values = "single"`, whose
/// dump also carries the exact flag; 16,476 contacts), a tolerance of 1e-9
/// missed 76% of the sliding contacts (ρ biased high), 0.018 balances missed
/// and false sliding contacts (205 vs 203, 2.5% misclassified).
/// tests/measure_native.rs checks the ρ this gives against the exact flags.
pub const SLIDE_TOL: f64 = 0.018;

/// Measurement settings for a scene: t_c of a pair of mean grains
/// (meff = m/2), μ of the scene, P_ext from the top plate's applied y force
/// (−F_y / Lx), the region between the plates, bins about one diameter high,
/// 2 d excluded at each boundary from the bulk fits.
pub fn settings_for(scene: &Scene) -> StopSettings {
    let m = scene.grain_mass(0.5);
    let t_c = scene.contact.collision(0.5 * m).contact_time;
    let p_ext = scene.p_ext.unwrap_or_else(|| {
        scene
            .plates
            .iter()
            .filter_map(|p| match p.drive[1] {
                Drive::Force { force, .. } if force < 0.0 => Some(-force / scene.domain.lx),
                _ => None,
            })
            .next()
            .unwrap_or(1.0)
    });
    let region = if scene.plates.len() >= 2 {
        Region::Plates
    } else {
        Region::Fixed(scene.domain.ylo, scene.domain.yhi)
    };
    let gap = match scene.plates.len() {
        n if n >= 2 => {
            let ys: Vec<f64> = scene.plates.iter().map(|p| p.y).collect();
            let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            // initial plates are apart; the packed layer is ~70% of it
            0.7 * (hi - lo)
        }
        _ => scene.domain.ly(),
    };
    StopSettings {
        classifier: Classifier {
            t_c,
            mu: scene.contact.mu,
            slide_tol: SLIDE_TOL,
        },
        dt: scene.dt,
        p_ext,
        region,
        nbins: gap.round().max(1.0) as usize,
        edge: 2.0,
        rho_floor: 0.01,
        sample_every: None,
    }
}

/// One measured stop.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StopRow {
    /// Segment index in the scene.
    pub segment: usize,
    /// Stage index.
    pub stage: usize,
    /// Stop within a ramp.
    pub stop: Option<usize>,
    /// Imposed δ (plate forces).
    pub delta_set: f64,
    /// The measurement.
    #[serde(flatten)]
    pub result: StopResult,
}

/// Measures a run stop by stop from frames tagged with their segment.
#[derive(Debug, Clone)]
pub struct RunMeasure {
    settings: StopSettings,
    segments: Vec<(usize, Segment)>,
    current: Option<(usize, StopAccumulator)>,
    rows: Vec<StopRow>,
    fractions: Vec<f64>,
    partial: Vec<Vec<StopRow>>,
}

impl RunMeasure {
    /// For a scene, with explicit settings.
    pub fn new(scene: &Scene, settings: StopSettings) -> Self {
        Self {
            settings,
            segments: scene
                .segments
                .iter()
                .enumerate()
                .filter(|(_, s)| s.kind == SegmentKind::Record)
                .map(|(i, s)| (i, s.clone()))
                .collect(),
            current: None,
            rows: Vec::new(),
            fractions: Vec::new(),
            partial: Vec::new(),
        }
    }

    /// Also measure every stop on the first `fractions` of its frames
    /// (returned by [`RunMeasure::finish_all`]).
    pub fn with_fractions(mut self, fractions: &[f64]) -> Self {
        self.fractions = fractions.to_vec();
        self.partial = vec![Vec::new(); fractions.len()];
        self
    }

    /// Add a frame of segment `segment`.
    pub fn push(&mut self, segment: usize, frame: &Snapshot) {
        if !self.segments.iter().any(|s| s.0 == segment) {
            return;
        }
        if self.current.as_ref().is_some_and(|(s, _)| *s != segment) {
            self.close();
        }
        let mut settings = self.settings;
        settings.sample_every = self
            .segments
            .iter()
            .find(|s| s.0 == segment)
            .and_then(|(_, s)| s.burst.map(|_| s.dump_every));
        let acc = &mut self
            .current
            .get_or_insert_with(|| (segment, StopAccumulator::new(settings)))
            .1;
        acc.push(frame);
    }

    fn close(&mut self) {
        if let Some((segment, acc)) = self.current.take() {
            let (_, seg) = self
                .segments
                .iter()
                .find(|s| s.0 == segment)
                .expect("known segment");
            let row = |result| StopRow {
                segment,
                stage: seg.stage,
                stop: seg.stop,
                delta_set: seg.delta,
                result,
            };
            if let Some(result) = acc.finish() {
                self.rows.push(row(result));
            }
            for (k, &f) in self.fractions.iter().enumerate() {
                if let Some(result) = acc.finish_fraction(f) {
                    self.partial[k].push(row(result));
                }
            }
        }
    }

    /// All stops measured, and the stops measured on each fraction of their frames.
    pub fn finish_all(mut self) -> (Vec<StopRow>, Vec<Vec<StopRow>>) {
        self.close();
        (self.rows, self.partial)
    }

    /// All stops measured.
    pub fn finish(mut self) -> Vec<StopRow> {
        self.close();
        self.rows
    }
}

impl FrameObserver for RunMeasure {
    fn frame(&mut self, sys: &System, segment: usize) {
        self.push(segment, &Snapshot::from_system(sys));
    }
}

/// One-line summary table of stops (for the CLI).
pub fn table(rows: &[StopRow]) -> String {
    let mut s = String::from(
        "seg  δ_set    δ_meas ± err        ρ ± err             γ̇ ± err            q ± err          ν        frames stationary\n",
    );
    for r in rows {
        let x = &r.result;
        s.push_str(&format!(
            "{:>3} {:>6.3} {:>8.4} ± {:<8.4} {:>7.4} ± {:<8.4} {:>8.4} ± {:<8.4} {:>7.4} ± {:<7.4} {:>7.4} {:>6} {}\n",
            r.segment,
            r.delta_set,
            x.delta.mean,
            x.delta.err,
            x.rho.mean,
            x.rho.err,
            x.gamma_dot.mean,
            x.gamma_dot.err,
            x.q.mean,
            x.q.err,
            x.nu.mean,
            x.frames,
            if x.stationary { "yes" } else { "NO" }
        ));
    }
    s
}
