//! A run measured stop by stop: settings derived from the scene, frames fed
//! from the native engine in memory or from dumps, one [`StopRow`] per
//! recorded segment.

use crate::engine::System;
use crate::run::FrameObserver;
use crate::scene::{Drive, Scene, Segment, SegmentKind};

use super::contacts::Classifier;
use super::snapshot::Snapshot;
use super::stats::Estimate;
use super::stop::{ProfileBin, Region, StopAccumulator, StopResult, StopSettings};
use crate::table::Table;

/// Relative tolerance of the Coulomb-cap test |Ft| ≥ μ|Fn|(1 − tol) when a
/// dump has no sliding flag (LAMMPS). LAMMPS' per-contact output comes from
/// `single()` (end-of-step velocities in the tangential damping), so a
/// contact capped in the step shows |Ft|/μ|Fn| slightly below 1: measured on
/// a flowing Couette cell (native run with `contact_values = "single"`, whose
/// dump also carries the exact flag; 16,476 contacts), a tolerance of 1e-9
/// missed 76% of the sliding contacts (ρ biased high), 0.018 balances missed
/// and false sliding contacts (205 vs 203, 2.5% misclassified).
/// tests/suite/measure_native.rs checks the ρ this gives against the exact flags.
pub const SLIDE_TOL: f64 = 0.018;

/// The normal load P_ext of a scene: its `p_ext`, else the first plate
/// pushed down by a force (its force / Lx); None for a scene without one,
/// whose stops then have no δ = −σ_yx / P_ext.
pub fn normal_load(scene: &Scene) -> Option<f64> {
    scene.p_ext.or_else(|| {
        scene.plates.iter().find_map(|p| match p.drive[1] {
            Drive::Force { force, .. } if force < 0.0 => Some(-force / scene.domain.lx),
            _ => None,
        })
    })
}

/// Measurement settings for a scene: t_c of a pair of mean grains
/// (meff = m/2), μ of the scene, P_ext from [`normal_load`], the region
/// between the plates, bins about one diameter high, 2 d excluded at each
/// boundary from the bulk fits.
pub fn settings_for(scene: &Scene) -> StopSettings {
    let m = scene.grain_mass(0.5);
    let t_c = scene.contact.collision(0.5 * m).contact_time;
    let p_ext = normal_load(scene);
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
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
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

/// The columns of `stops.csv`, one row per recorded stop (docs/measurement.md).
pub const STOPS_CSV_HEADER: &str = "segment,stage,stop,delta_set,frames,delta,delta_err,rho,rho_err,z,z_err,sigma_xx,sigma_xx_err,sigma_yy,sigma_yy_err,sigma_xy,sigma_xy_err,sigma_yx,sigma_yx_err,sigma_f_xx,sigma_f_xx_err,sigma_f_yy,sigma_f_yy_err,sigma_f_xy,sigma_f_xy_err,sigma_f_yx,sigma_f_yx_err,q,q_err,q_x,q_x_err,q_y,q_y_err,gamma_dot,gamma_dot_err,nu,nu_err,height,height_err,plate_vx_bottom,plate_vx_bottom_err,plate_vx_top,plate_vx_top_err,drift_rho_z,drift_gamma_dot_z,stationary";

/// The columns of the profiles table, one row per stop and y-bin.
pub const PROFILES_CSV_HEADER: &str =
    "segment,bin,y,rho,rho_err,vx,vx_err,nu,nu_err,z,rho_drift,vx_drift";

/// The columns of the ρ(t) table, one row per stop and window.
pub const RHO_T_CSV_HEADER: &str = "segment,window,t,rho,rho_err";

/// The stops table: every stop's means and errors (columns
/// [`STOPS_CSV_HEADER`]).
pub fn stops_table(rows: &[StopRow]) -> Table {
    let mut t = Table::default();
    let int = |f: fn(&StopRow) -> usize| rows.iter().map(move |r| Some(f(r) as i64));
    t.ints("segment", int(|r| r.segment))
        .ints("stage", int(|r| r.stage))
        .ints("stop", rows.iter().map(|r| r.stop.map(|k| k as i64)))
        .floats("delta_set", rows.iter().map(|r| r.delta_set))
        .ints("frames", int(|r| r.result.frames));
    let mut est = |name: &str, e: &dyn Fn(&StopResult) -> &Estimate| {
        t.floats(name, rows.iter().map(|r| e(&r.result).mean));
        t.floats(
            &format!("{name}_err"),
            rows.iter().map(|r| e(&r.result).err),
        );
    };
    est("delta", &|x| &x.delta);
    est("rho", &|x| &x.rho);
    est("z", &|x| &x.z);
    for (k, c) in ["xx", "yy", "xy", "yx"].iter().enumerate() {
        est(&format!("sigma_{c}"), &|x| &x.sigma[k]);
    }
    for (k, c) in ["xx", "yy", "xy", "yx"].iter().enumerate() {
        est(&format!("sigma_f_{c}"), &|x| &x.sigma_fluid[k]);
    }
    est("q", &|x| &x.q);
    est("q_x", &|x| &x.q_x);
    est("q_y", &|x| &x.q_y);
    est("gamma_dot", &|x| &x.gamma_dot);
    est("nu", &|x| &x.nu);
    est("height", &|x| &x.height);
    est("plate_vx_bottom", &|x| &x.plate_vx[0]);
    est("plate_vx_top", &|x| &x.plate_vx[1]);
    let drift = |d: &super::stats::Drift| d.z_halves.max(d.z_trend);
    t.floats(
        "drift_rho_z",
        rows.iter().map(|r| drift(&r.result.drift_rho)),
    )
    .floats(
        "drift_gamma_dot_z",
        rows.iter().map(|r| drift(&r.result.drift_gamma_dot)),
    )
    .bools("stationary", rows.iter().map(|r| r.result.stationary));
    t
}

/// `stops.csv`: the stops table (NaN written as `NaN`).
pub fn stops_csv(rows: &[StopRow]) -> String {
    stops_table(rows).csv()
}

/// Every stop's items (y-bins, ρ(t) windows) in order, each with its stop's
/// segment and its index within the stop: the rows of a per-item table.
fn per_stop<T>(rows: &[StopRow], items: fn(&StopResult) -> &[T]) -> Vec<(usize, usize, &T)> {
    rows.iter()
        .flat_map(|r| {
            items(&r.result)
                .iter()
                .enumerate()
                .map(move |(k, x)| (r.segment, k, x))
        })
        .collect()
}

/// The profiles table: every stop's y-bins (columns [`PROFILES_CSV_HEADER`]).
pub fn profiles_table(rows: &[StopRow]) -> Table {
    let bins = per_stop(rows, |x| &x.profile);
    let mut t = Table::default();
    let float = |f: fn(&ProfileBin) -> f64| bins.iter().map(move |(_, _, b)| f(b));
    t.ints("segment", bins.iter().map(|(s, _, _)| Some(*s as i64)))
        .ints("bin", bins.iter().map(|(_, k, _)| Some(*k as i64)))
        .floats("y", float(|b| b.y))
        .floats("rho", float(|b| b.rho.mean))
        .floats("rho_err", float(|b| b.rho.err))
        .floats("vx", float(|b| b.vx.mean))
        .floats("vx_err", float(|b| b.vx.err))
        .floats("nu", float(|b| b.nu.mean))
        .floats("nu_err", float(|b| b.nu.err))
        .floats("z", float(|b| b.z))
        .floats("rho_drift", float(|b| b.rho_drift))
        .floats("vx_drift", float(|b| b.vx_drift));
    t
}

/// The profiles table as CSV.
pub fn profiles_csv(rows: &[StopRow]) -> String {
    profiles_table(rows).csv()
}

/// The ρ(t) table: every stop's windows (columns [`RHO_T_CSV_HEADER`]).
pub fn rho_t_table(rows: &[StopRow]) -> Table {
    let wins = per_stop(rows, |x| &x.rho_t);
    let mut t = Table::default();
    t.ints("segment", wins.iter().map(|(s, _, _)| Some(*s as i64)))
        .ints("window", wins.iter().map(|(_, k, _)| Some(*k as i64)))
        .floats("t", wins.iter().map(|(_, _, w)| w.t))
        .floats("rho", wins.iter().map(|(_, _, w)| w.rho))
        .floats("rho_err", wins.iter().map(|(_, _, w)| w.err));
    t
}

/// The ρ(t) table as CSV.
pub fn rho_t_csv(rows: &[StopRow]) -> String {
    rho_t_table(rows).csv()
}

/// Write the measurement of a run: the JSON summary at `json` and beside it
/// `<stem>.csv` (stops), `<stem>-profiles.csv` and `<stem>-rho-t.csv` (and
/// `.parquet` twins with the `parquet` feature), each atomically. Returns the
/// paths written.
pub fn write_outputs(
    rows: &[StopRow],
    json: &std::path::Path,
) -> crate::Result<Vec<std::path::PathBuf>> {
    use crate::dump::writer::write_atomic;
    let text = serde_json::to_vec_pretty(rows).map_err(|e| crate::Error::SceneParse {
        file: json.to_path_buf(),
        message: format!("cannot serialise the measurement: {e}"),
    })?;
    write_atomic(json, &text)?;
    let stem = json
        .file_stem()
        .map_or("stops".into(), |s| s.to_string_lossy().into_owned());
    let dir = json.parent().unwrap_or(std::path::Path::new("."));
    let mut out = vec![json.to_path_buf()];
    for (suffix, table) in [
        ("", stops_table(rows)),
        ("-profiles", profiles_table(rows)),
        ("-rho-t", rho_t_table(rows)),
    ] {
        out.extend(crate::table::write_table(
            dir,
            &format!("{stem}{suffix}"),
            &table,
        )?);
    }
    Ok(out)
}
