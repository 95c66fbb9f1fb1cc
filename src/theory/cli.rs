//! `granflow theory …` subcommands: the homogeneous bifurcation diagram and the thick-layer profile.
//!
//! Outputs are written atomically (temporary file in the target directory, then rename).
//!
//! - `granflow theory bifurcation [--params FILE] --out DIR` writes `bifurcation.json`
//!   (thresholds closed/numeric, ramp jump points, sensitivity table), `branches.csv`,
//!   `hysteresis.csv`, `sensitivity.csv` and the plot `bifurcation.png`.
//! - `granflow theory layer --p-ext 50 (--v 5 | --tau T | --force F) --d 5 [--params FILE] [--n N] --out DIR`
//!   writes `layer.json` (all stable solutions, τ, V, eigenvalues, thresholds τ_c) and
//!   `layer_profile.csv` with the plots `layer_rho.png`, `layer_vx.png`; with `--branch` also
//!   `layer_branch.csv` (fluid branch traced in V).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::Serialize;

use super::homogeneous::{self, Stability};
use super::layer::{Layer, LayerSolution};
use super::params::TheoryParams;
use crate::plot;

/// The `theory` subcommands.
#[derive(clap::Subcommand, Debug)]
pub enum TheoryCommand {
    /// Homogeneous (thin Couette) bifurcation diagram, thresholds, hysteresis ramp and its sensitivity.
    Bifurcation(BifurcationArgs),
    /// Thick layer under gravity: steady ρ(y), Vx(y) for a velocity- or force-driven plate.
    #[command(group(clap::ArgGroup::new("drive").required(true).args(["v", "force", "tau"])))]
    Layer(LayerArgs),
}

/// The options of `theory bifurcation`.
#[derive(clap::Args, Debug)]
pub struct BifurcationArgs {
    /// Params file (TOML, or JSON if it ends in .json); defaults are the Letter's values.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of δ points of the branch table.
    #[arg(long, default_value_t = 401)]
    pub points: usize,
    /// Skip the (slower) sensitivity table.
    #[arg(long)]
    pub no_sensitivity: bool,
}

/// The options of `theory layer`.
#[derive(clap::Args, Debug)]
pub struct LayerArgs {
    /// Plate weight per length P_ext.
    #[arg(long)]
    pub p_ext: f64,
    /// Plate velocity V (velocity-driven plate; τ is solved for).
    #[arg(long)]
    pub v: Option<f64>,
    /// Total plate force F (force-driven plate; τ = F/Lx).
    #[arg(long)]
    pub force: Option<f64>,
    /// Shear stress τ directly (force-driven plate).
    #[arg(long)]
    pub tau: Option<f64>,
    /// OP diffusion coefficient D.
    #[arg(long)]
    pub d: f64,
    /// Params file (TOML, or JSON if it ends in .json).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Grid points (overrides layer.n of the params file).
    #[arg(long)]
    pub n: Option<usize>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Also trace the fluid branch τ(V) and write layer_branch.csv.
    #[arg(long)]
    pub branch: bool,
}

/// Write `bytes` to `path` atomically: temporary file in the same directory,
/// fsync, rename; refused when `path` exists and is not a regular file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    crate::dump::writer::refuse_non_regular(path)?;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .context("output path has no file name")?
        .to_string_lossy()
        .to_string();
    let tmp = dir.join(format!(".{name}.tmp.{}", std::process::id()));
    {
        let mut f =
            std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        f.write_all(bytes)
            .with_context(|| format!("writing {}", tmp.display()))?;
        f.sync_all().ok();
    }
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    let mut s = serde_json::to_string_pretty(value)?;
    s.push('\n');
    write_atomic(path, s.as_bytes())
}

/// Largest grid of `theory layer`: the bordered Newton solve costs O(n) per
/// iteration; at this n a velocity-driven solve took 10.7 s and 58 MB
/// (load 11 on 2 cores; docs/stability.md), and a larger one is refused
/// before anything is allocated.
pub const MAX_LAYER_N: usize = 200_000;

/// Largest `theory bifurcation --points`: a row of the table per point.
pub const MAX_BRANCH_POINTS: usize = 1_000_000;

/// Peak memory per grid point of a layer solve (58 MB at n = 200,000).
const LAYER_BYTES_PER_POINT: f64 = 300.0;

/// Smallest width of the solid/fluid front in grid cells
/// ([`Layer::front_cells`]): below it the front is not resolved.
pub const MIN_FRONT_CELLS: f64 = 2.0;

/// Refuse non-finite or non-positive `--p-ext`/`--d`, a non-finite drive and
/// a grid beyond [`MAX_LAYER_N`], naming the option.
fn check_layer_args(
    p_ext: f64,
    d: f64,
    n: usize,
    drives: [(&str, Option<f64>); 3],
) -> anyhow::Result<()> {
    for (name, v) in [("--p-ext", p_ext), ("--d", d)] {
        if !(v.is_finite() && v > 0.0) {
            anyhow::bail!("{name} must be a finite number > 0, got {v}");
        }
    }
    for (name, v) in drives {
        if let Some(v) = v.filter(|v| !(v.is_finite() && *v > 0.0)) {
            anyhow::bail!(
                "{name} must be a finite number > 0 (the top plate drives the layer in +x), got {v}"
            );
        }
    }
    if n > MAX_LAYER_N {
        anyhow::bail!(
            "{n} grid points (--n, or layer.n of the params file) exceed the limit of {MAX_LAYER_N} \
             (≈ {:.0} MiB and minutes of Newton iterations beyond it); use a smaller --n",
            (n as f64) * LAYER_BYTES_PER_POINT / (1u64 << 20) as f64
        );
    }
    Ok(())
}

/// Refuse a D whose front spans fewer than [`MIN_FRONT_CELLS`] cells of the
/// grid, naming the n that resolves it (or saying that none within the limit does).
fn check_front_resolved(layer: &Layer, d: f64) -> anyhow::Result<()> {
    let cells = layer.front_cells();
    if cells >= MIN_FRONT_CELLS || !cells.is_finite() {
        return Ok(());
    }
    let n = layer.n();
    let needed = ((n - 1) as f64 * MIN_FRONT_CELLS / cells).ceil() + 1.0;
    if needed <= MAX_LAYER_N as f64 {
        anyhow::bail!(
            "--d {d:e}: the solid/fluid front is {cells:.3e} grid cells wide at n = {n} (fewer \
             than {MIN_FRONT_CELLS}: unresolved); use --n {needed:.0} or more, or a larger --d"
        );
    }
    anyhow::bail!(
        "--d {d:e}: the solid/fluid front is {cells:.3e} grid cells wide at n = {n}; resolving it \
         needs n ≥ {needed:.3e}, above the limit of {MAX_LAYER_N}; use a larger --d"
    )
}

fn opt(x: Option<f64>) -> String {
    x.map_or(String::new(), |v| format!("{v:.12e}"))
}

#[derive(Serialize)]
struct BifurcationReport<'a> {
    params: &'a TheoryParams,
    op_equation: &'static str,
    thresholds: homogeneous::Thresholds,
    ramp: RampSummary,
    relaxation: Vec<homogeneous::RelaxationRates>,
    sensitivity: Option<Vec<homogeneous::SensitivityRow>>,
}

#[derive(Serialize)]
struct RampSummary {
    delta_up: Option<f64>,
    delta_down: Option<f64>,
    mark: f64,
    steps: usize,
}

#[derive(Serialize)]
struct LayerReport<'a> {
    params: &'a TheoryParams,
    p_ext: f64,
    d: f64,
    n: usize,
    drive: String,
    tau_solid_threshold: Option<f64>,
    solutions: Vec<SolutionSummary>,
}

#[derive(Serialize)]
struct SolutionSummary {
    branch: super::layer::Branch,
    tau: f64,
    v_top: f64,
    lambda_max: f64,
    stability: Stability,
    front_y: Option<f64>,
    front_cells: f64,
    iterations: usize,
    note: &'static str,
}

fn summary(s: &LayerSolution, note: &'static str) -> SolutionSummary {
    SolutionSummary {
        branch: s.branch,
        tau: s.tau,
        v_top: s.v_top,
        lambda_max: s.lambda_max,
        stability: s.stability,
        front_y: s.front_y,
        front_cells: s.front_cells,
        iterations: s.iterations,
        note,
    }
}

fn profile_csv(layer: &Layer, sols: &[&LayerSolution]) -> String {
    let m = &layer.model;
    let mut s = String::from("solution,branch,y,sigma_yy,delta,rho,q,qx,qy,gdot,vx\n");
    for (k, sol) in sols.iter().enumerate() {
        for i in 0..sol.y.len() {
            let r = sol.rho[i];
            s.push_str(&format!(
                "{k},{:?},{:.10e},{:.10e},{:.10e},{:.12e},{:.10e},{:.10e},{:.10e},{:.10e},{:.10e}\n",
                sol.branch,
                sol.y[i],
                sol.sigma_yy[i],
                sol.delta[i],
                r,
                m.q(r),
                m.qx(r),
                m.qy(r),
                sol.gdot[i],
                sol.vx[i]
            ));
        }
    }
    s
}

fn line(label: &str, color: plot::RGBColor, points: Vec<(f64, f64, f64)>) -> plot::Series {
    plot::Series {
        label: label.into(),
        color,
        points,
        line: true,
    }
}

/// `bifurcation.png`: the stable solid state, the fluid branch ρ−, the
/// unstable middle branch ρ+, and the ramp's hysteresis loop.
fn bifurcation_plot(
    path: &Path,
    br: &[homogeneous::BranchPoint],
    ramp: &[homogeneous::RampSample],
    th: &homogeneous::Thresholds,
) -> anyhow::Result<()> {
    plot::register_font()?;
    let solid: Vec<_> = br
        .iter()
        .filter(|b| b.solid != Stability::Unstable)
        .map(|b| (b.delta, 1.0, 0.0))
        .collect();
    let minus: Vec<_> = br
        .iter()
        .filter_map(|b| b.rho_minus.map(|r| (b.delta, r, 0.0)))
        .collect();
    let plus: Vec<_> = br
        .iter()
        .filter_map(|b| b.rho_plus.filter(|&r| r <= 1.0).map(|r| (b.delta, r, 0.0)))
        .collect();
    let up: Vec<_> = ramp
        .iter()
        .filter(|s| s.up)
        .map(|s| (s.delta, s.rho, 0.0))
        .collect();
    let down: Vec<_> = ramp
        .iter()
        .filter(|s| !s.up)
        .map(|s| (s.delta, s.rho, 0.0))
        .collect();
    let title = format!(
        "OP bifurcation: no fluid branch below {:.3}, solid unstable above {}",
        th.delta_fluid_closed,
        th.delta_solid_closed
            .map_or("never".into(), |d| format!("{d:.3}"))
    );
    plot::chart(
        path,
        &title,
        "δ = −σ_yx/σ_yy",
        "ρ",
        &[
            line("solid ρ = 1 (stable)", plot::NATIVE, solid),
            line("fluid branch ρ− (stable)", plot::THEORY, minus),
            line("middle branch ρ+ (unstable)", plot::LETTER, plus),
            line("ramp up", plot::LAMMPS, up),
            line("ramp down", plot::OTHER, down),
        ],
        false,
    )
}

/// `layer_rho.png` and `layer_vx.png`: ρ(y) and Vx(y) of every reported solution.
fn layer_plots(out: &Path, sols: &[&LayerSolution]) -> anyhow::Result<()> {
    plot::register_font()?;
    let colors = [plot::THEORY, plot::NATIVE, plot::LAMMPS, plot::OTHER];
    for (name, title, label, pick) in [
        ("layer_rho.png", "steady OP profile", "ρ", 0usize),
        ("layer_vx.png", "steady velocity profile", "Vx", 1),
    ] {
        let series: Vec<plot::Series> = sols
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let v = if pick == 0 { &s.rho } else { &s.vx };
                line(
                    &format!("solution {k} ({:?})", s.branch),
                    colors[k % colors.len()],
                    s.y.iter().zip(v).map(|(&y, &x)| (y, x, 0.0)).collect(),
                )
            })
            .collect();
        plot::chart(&out.join(name), title, "y", label, &series, false)?;
    }
    Ok(())
}

/// Run a `theory` subcommand.
pub fn run(cmd: TheoryCommand) -> anyhow::Result<()> {
    match cmd {
        TheoryCommand::Bifurcation(a) => bifurcation(a),
        TheoryCommand::Layer(a) => layer(a),
    }
}

/// branches.csv: the homogeneous branches at each δ.
fn branches_csv(br: &[homogeneous::BranchPoint]) -> String {
    let mut csv =
        String::from("delta,rate_solid,solid_stability,rho_minus,rate_minus,rho_plus,rate_plus\n");
    for b in br {
        csv.push_str(&format!(
            "{:.10e},{:.10e},{:?},{},{},{},{}\n",
            b.delta,
            b.rate_solid,
            b.solid,
            opt(b.rho_minus),
            opt(b.rate_minus),
            opt(b.rho_plus),
            opt(b.rate_plus)
        ));
    }
    csv
}

/// sensitivity.csv: the ramp's jump points against noise and ramp rate.
fn sensitivity_csv(rows: &[homogeneous::SensitivityRow]) -> String {
    let mut csv = String::from(
        "kind,level,rate,delta_up,delta_up_std,delta_up_predicted,delta_down,delta_down_std,delta_down_predicted,jumped,runs\n",
    );
    for r in rows {
        csv.push_str(&format!(
            "{:?},{:e},{:e},{},{:.3e},{},{},{:.3e},{:.10e},{},{}\n",
            r.kind,
            r.level,
            r.rate,
            opt(r.delta_up),
            r.delta_up_std,
            opt(r.delta_up_predicted),
            opt(r.delta_down),
            r.delta_down_std,
            r.delta_down_predicted,
            r.jumped.0,
            r.jumped.1
        ));
    }
    csv
}

/// `theory bifurcation`: branches, thresholds, the hysteresis ramp and its
/// sensitivity, as CSV, JSON and a plot.
fn bifurcation(a: BifurcationArgs) -> anyhow::Result<()> {
    let BifurcationArgs {
        params,
        out,
        points,
        no_sensitivity,
    } = a;
    let p = TheoryParams::load_or_default(params.as_deref())?;
    if points > MAX_BRANCH_POINTS {
        anyhow::bail!(
            "--points {points} exceeds the limit of {MAX_BRANCH_POINTS} δ points of the \
             branch table; use fewer"
        );
    }
    let m = &p.model;
    let th = homogeneous::thresholds(m)?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let (d0, d1) = (p.ramp.delta_min, p.ramp.delta_max);
    let k = points.max(2);
    let deltas: Vec<f64> = (0..k)
        .map(|i| d0 + (d1 - d0) * i as f64 / (k - 1) as f64)
        .collect();
    let br = homogeneous::branches(m, &deltas);
    write_atomic(&out.join("branches.csv"), branches_csv(&br).as_bytes())?;
    let ramp = homogeneous::ramp(m, &p.ramp)?;
    let mut csv = String::from("delta,rho,up\n");
    for s in &ramp.samples {
        csv.push_str(&format!("{:.10e},{:.12e},{}\n", s.delta, s.rho, s.up));
    }
    write_atomic(&out.join("hysteresis.csv"), csv.as_bytes())?;
    let sensitivity = if no_sensitivity {
        None
    } else {
        let rows = homogeneous::ramp_sensitivity(m, &p.ramp)?;
        write_atomic(
            &out.join("sensitivity.csv"),
            sensitivity_csv(&rows).as_bytes(),
        )?;
        Some(rows)
    };
    let relaxation = [0.2, 0.25, 0.27, 0.28, 0.29, 0.3, 0.32, 0.35, 0.4]
        .iter()
        .map(|&d| homogeneous::relaxation_rates(m, d))
        .collect();
    let report = BifurcationReport {
        params: &p,
        op_equation: "d rho/dt = D lap rho + F(rho, delta)",
        thresholds: th.clone(),
        ramp: RampSummary {
            delta_up: ramp.delta_up,
            delta_down: ramp.delta_down,
            mark: ramp.mark,
            steps: ramp.steps,
        },
        relaxation,
        sensitivity,
    };
    write_json(&out.join("bifurcation.json"), &report)?;
    bifurcation_plot(&out.join("bifurcation.png"), &br, &ramp.samples, &th)?;
    Ok(())
}

/// `theory layer`: the thick-layer profiles at a plate speed or force.
fn layer(a: LayerArgs) -> anyhow::Result<()> {
    let LayerArgs {
        p_ext,
        v,
        force,
        tau,
        d,
        params,
        n,
        out,
        branch,
    } = a;
    let mut p = TheoryParams::load_or_default(params.as_deref())?;
    if let Some(n) = n {
        p.layer.n = n;
    }
    check_layer_args(
        p_ext,
        d,
        p.layer.n,
        [("--v", v), ("--force", force), ("--tau", tau)],
    )?;
    let layer = Layer::new(p.model.clone(), p.layer.clone(), p_ext, d)?;
    check_front_resolved(&layer, d)?;
    // every refusal above leaves no output directory
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let tau_c = layer.tau_solid_threshold().ok();
    let (drive, owned) = match v {
        Some(v) => velocity_solution(&layer, v)?,
        None => {
            let t = match (tau, force) {
                (Some(t), _) => t,
                (None, Some(f)) => layer.tau_from_force(f),
                (None, None) => anyhow::bail!("one of --v, --tau, --force is required"),
            };
            force_solutions(&layer, t)?
        }
    };
    let refs: Vec<&LayerSolution> = owned.iter().map(|(s, _)| s).collect();
    write_atomic(
        &out.join("layer_profile.csv"),
        profile_csv(&layer, &refs).as_bytes(),
    )?;
    if branch {
        let v_ref = owned.first().map_or(1.0, |(s, _)| s.v_top.max(1e-3));
        write_atomic(
            &out.join("layer_branch.csv"),
            branch_csv(&layer, v_ref)?.as_bytes(),
        )?;
    }
    let report = LayerReport {
        params: &p,
        p_ext,
        d,
        n: layer.n(),
        drive,
        tau_solid_threshold: tau_c,
        solutions: owned.iter().map(|(s, note)| summary(s, note)).collect(),
    };
    write_json(&out.join("layer.json"), &report)?;
    layer_plots(&out, &refs)?;
    Ok(())
}

/// Solutions of a layer with their notes, and how it is driven.
type Solutions = (String, Vec<(LayerSolution, &'static str)>);

/// The velocity-driven layer: its unique solution with Vx(H) = `v`.
fn velocity_solution(layer: &Layer, v: f64) -> anyhow::Result<Solutions> {
    let sol = layer.solve_velocity(v)?;
    let note = if sol.stability == Stability::Stable {
        "velocity-driven: the unique fluid-branch solution with Vx(H) = V (force-stable)"
    } else {
        "velocity-driven: unique solution with Vx(H) = V, on the force-unstable part of the branch (below the fold); stable under rigid velocity control"
    };
    Ok((format!("velocity V = {v}"), vec![(sol, note)]))
}

/// The force-driven layer at shear stress `t`: its most fluid steady state
/// and the solid one, the stable ones only (an unstable solid only if it
/// is the only one).
fn force_solutions(layer: &Layer, t: f64) -> anyhow::Result<Solutions> {
    let fs = layer.solve_force(t)?;
    let mut v = Vec::new();
    if let Some(f) = fs.fluid {
        v.push((f, "force-driven: most fluid steady state"));
    }
    v.push((
        fs.solid,
        "force-driven: solid state rho = 1 (exact solution)",
    ));
    let any_stable = v.iter().any(|(s, _)| s.stability != Stability::Unstable);
    if any_stable {
        v.retain(|(s, _)| s.stability != Stability::Unstable);
    }
    Ok((format!("force tau = {t}"), v))
}

/// The fluid branch τ(V) over five decades of V around `v_ref`, as CSV.
fn branch_csv(layer: &Layer, v_ref: f64) -> anyhow::Result<String> {
    let vs: Vec<f64> = (0..=40)
        .map(|i| v_ref * 10f64.powf(-3.0 + 5.0 * i as f64 / 40.0))
        .collect();
    let pts = layer.trace_branch(&vs)?;
    let mut csv = String::from("v,tau,lambda_max,stability,front_y,rho_top\n");
    for b in &pts {
        csv.push_str(&format!(
            "{:.10e},{:.10e},{:.6e},{:?},{},{:.10e}\n",
            b.v,
            b.tau,
            b.lambda_max,
            b.stability,
            opt(b.front_y),
            b.rho_top
        ));
    }
    Ok(csv)
}
