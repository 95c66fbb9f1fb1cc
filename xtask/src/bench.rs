//! `cargo xtask bench [--prepare] [--contended] [--repeat N] [--case NAME]...
//! [--out DIR]`: the native engine against LAMMPS (serial and `mpirun -np
//! 2`, with the validation deck and a tuned one) on the same scenes, from
//! the same initial state, with the same dump and thermo cadence; with
//! `--contended` also beside one busy process and beside one per core
//! (docs/performance.md).
//!
//! Cases:
//! - `couette`: scenes/bench/couette.toml (550 grains from the quick tier's
//!   prepared packing of couette-p20 seed 1: the last 0.5 τ of its
//!   compression, then the flowing stop at δ = 0.4);
//! - `thick-5k`: the 5,100-grain thick layer after its 20 τ settle
//!   (scenes/bench/thick-settle.toml, settled once natively; the final state is
//!   written as a data file read by a scene (`grains.data`,
//!   target/bench/scenes/thick-5k.{toml,data}), which
//!   both engines start from; `--prepare` redoes it);
//! - `thick-20k`: that settled state tiled 4 times along x (20,000 free grains,
//!   Lx = 200).
//!
//! Each engine runs as a child process under `/usr/bin/time` (peak RSS; for
//! MPI the sum over the ranks). Speed is the integration loop, the same span
//! in both: LAMMPS' summed `Loop time` lines (each `run`'s steps with their
//! output; its setup, with the neighbour build, the setup force call and
//! the first frame, comes before the timer starts), and the native
//! `summary.json` `loop_s` (the same span of each segment). Writes
//! `target/bench/bench.json` and prints a table.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use granflow::dump::writer::write_atomic;
use granflow::engine::System;
use granflow::reference::{write_deck, Engine};
use granflow::run::RunSummary;
use granflow::scene::Scene;
use serde_json::json;

/// One bench case.
struct Case {
    name: &'static str,
    /// Scene file.
    scene: PathBuf,
    grains: usize,
    steps: u64,
}

/// The bench protocol appended to a prepared state: one hold.
const THICK_BENCH_STEPS: u64 = 4000;
const THICK_20K_STEPS: u64 = 2000;
/// Each measurement is repeated this often, the configurations of a case
/// interleaved (native 1T, 2T, LAMMPS serial, MPI, then again), so that a
/// slow phase of the host hits all of them; the fastest counts. On this
/// kind of host (2 shared vCPUs) single runs vary by ±20% within minutes
/// (7 rather than 5 since the loop became 3× faster: more runs per phase).
const REPEAT: usize = 7;
/// The neighbour skin of the tuned LAMMPS deck: the fastest of a sweep
/// (docs/performance.md, "A fair anchor").
const TUNED_SKIN: f64 = 0.3;

/// Run the prep scene natively to its end and return the final system.
fn settle(scene: &Scene) -> granflow::Result<System> {
    let mut sys = System::new(scene)?;
    for seg in &scene.segments {
        sys.setup(seg.delta);
        for _ in 0..seg.steps {
            sys.step();
        }
    }
    Ok(sys)
}

/// A LAMMPS data file (`atom_style sphere`) of the free grains of `sys`,
/// tiled `tile` times along x (read back through `grains.data`).
fn data_file(sys: &System, tile: usize, lx0: f64) -> String {
    use std::fmt::Write as _;
    let g = &sys.grains;
    let num = granflow::reference::num;
    let free: Vec<usize> = (0..g.len())
        .filter(|&i| g.group[i] == granflow::engine::Group::Free)
        .collect();
    let mut s = String::from("LAMMPS data file written by cargo xtask bench (settled state)\n\n");
    let _ = writeln!(s, "{} atoms\n1 atom types\n", free.len() * tile);
    let _ = writeln!(s, "0.0 {} xlo xhi\n", num(lx0 * tile as f64));
    s.push_str("Atoms # sphere\n\n");
    let mut id = 0;
    for k in 0..tile {
        for &i in &free {
            id += 1;
            let r = g.radius[i];
            let rho = granflow::reference::lammps::exact_density(g.mass[i], r);
            let _ = writeln!(
                s,
                "{id} 1 {} {} {} {} 0.0",
                num(2.0 * r),
                num(rho),
                num(g.x[i].x + k as f64 * lx0),
                num(g.x[i].y)
            );
        }
    }
    s.push_str("\nVelocities\n\n");
    id = 0;
    for _ in 0..tile {
        for &i in &free {
            id += 1;
            let _ = writeln!(
                s,
                "{id} {} {} 0.0 0.0 0.0 {}",
                num(g.v[i].x),
                num(g.v[i].y),
                num(g.omega[i])
            );
        }
    }
    s
}

/// A scene whose grains are `data` (the free grains of `sys`, tiled `tile`
/// times along x), plates at their final heights, and a single hold of `steps`.
fn listed_scene(
    prep: &Path,
    sys: &System,
    tile: usize,
    steps: u64,
    name: &str,
    data: &str,
) -> Result<String> {
    let resolved = Scene::resolved_text(prep)?;
    let mut v: toml::Value = toml::from_str(&resolved)?;
    let scene = Scene::load(prep)?;
    let t = v.as_table_mut().context("scene table")?;
    t.insert("name".into(), toml::Value::String(name.into()));
    let lx0 = scene.domain.lx;
    let bx = t
        .get_mut("box")
        .and_then(|b| b.as_table_mut())
        .context("[box]")?;
    bx.insert("lx".into(), toml::Value::Float(lx0 * tile as f64));
    let g = &sys.grains;
    let gr = t
        .get_mut("grains")
        .and_then(|b| b.as_table_mut())
        .context("[grains]")?;
    for key in ["count", "packing", "placement", "region_y", "velocity"] {
        gr.remove(key);
    }
    gr.insert("data".into(), toml::Value::String(data.into()));
    let plates = t
        .get_mut("plates")
        .and_then(|p| p.as_array_mut())
        .context("[[plates]]")?;
    for (p, body) in plates.iter_mut().zip(&sys.plates) {
        let n = body.range.len() as f64;
        let y = body.range.clone().map(|i| g.x[i].y).sum::<f64>() / n;
        p.as_table_mut()
            .context("plate")?
            .insert("y".into(), toml::Value::Float(y));
    }
    let mut hold = toml::map::Map::new();
    hold.insert("kind".into(), "hold".into());
    hold.insert(
        "duration".into(),
        toml::Value::Float(steps as f64 * scene.dt),
    );
    hold.insert("dump_every".into(), toml::Value::Integer(1000));
    t.insert(
        "protocol".into(),
        toml::Value::Array(vec![toml::Value::Table(hold)]),
    );
    let head = format!(
        "# Generated by `cargo xtask bench` from {} (settled natively{}); do not edit.\n",
        prep.display(),
        if tile > 1 {
            format!(", tiled {tile}× along x")
        } else {
            String::new()
        }
    );
    Ok(head + &toml::to_string(&v)?)
}

/// Settle the thick layer once and write the 5k and 20k bench scenes.
fn prepare(root: &Path, dir: &Path) -> Result<()> {
    let prep = root.join("scenes/bench/thick-settle.toml");
    let scene = Scene::load(&prep)?;
    eprintln!(
        "bench: settling {} natively ({} steps, once)...",
        prep.display(),
        scene.total_steps()
    );
    let t = Instant::now();
    // one thread: the fused serial path (the state is the same for any count)
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let sys = pool.install(|| settle(&scene))?;
    eprintln!("bench: settled in {:.1} s", t.elapsed().as_secs_f64());
    std::fs::create_dir_all(dir)?;
    for (file, tile, steps) in [
        ("thick-5k.toml", 1, THICK_BENCH_STEPS),
        ("thick-20k.toml", 4, THICK_20K_STEPS),
    ] {
        let stem = file.trim_end_matches(".toml");
        let data = format!("{stem}.data");
        write_atomic(
            &dir.join(&data),
            data_file(&sys, tile, scene.domain.lx).as_bytes(),
        )?;
        let text = listed_scene(&prep, &sys, tile, steps, &format!("bench-{stem}"), &data)?;
        write_atomic(&dir.join(file), text.as_bytes())?;
    }
    Ok(())
}

/// The LAMMPS deck a user tuning LAMMPS for speed would run, from the
/// validation deck `deck` (same physics, initial state and dump cadence):
/// default atom sorting (every 1000 steps) instead of `sort 0 0.0`, the
/// neighbour skin `skin` (chosen by measurement, docs/performance.md), and
/// constant plate forces: each `fix aveforce` driven by an equal-style
/// variable `(a+b*v_delta)/n` is redefined before each `run` with the
/// value for that segment's δ (a fix redefined under its own ID keeps its
/// place in LAMMPS' fix list, so the force order is unchanged).
fn tuned_deck(deck: &str, skin: f64) -> Result<String> {
    let num = granflow::reference::num;
    // plate force variables: name -> (a, b, n)
    let mut vars: Vec<(String, [f64; 3])> = Vec::new();
    // aveforce fixes: (id, group, args with variables)
    let mut fixes: Vec<(String, String, Vec<String>)> = Vec::new();
    let mut delta = 0.0;
    let mut out = String::with_capacity(deck.len());
    let value = |arg: &str, vars: &[(String, [f64; 3])], delta: f64| -> Result<String> {
        match arg.strip_prefix("v_") {
            None => Ok(arg.to_string()),
            Some(name) => {
                let [a, b, n] = vars
                    .iter()
                    .find(|(v, _)| v == name)
                    .map(|(_, c)| *c)
                    .with_context(|| format!("tuned deck: no plate variable {name}"))?;
                Ok(num((a + b * delta) / n))
            }
        }
    };
    for line in deck.lines() {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["atom_modify", rest @ ..] => {
                let kept: Vec<&str> = match rest.iter().position(|&x| x == "sort") {
                    Some(k) => rest[..k]
                        .iter()
                        .chain(rest.get(k + 3..).unwrap_or(&[]))
                        .copied()
                        .collect(),
                    None => rest.to_vec(),
                };
                if !kept.is_empty() {
                    out.push_str(&format!("atom_modify {}\n", kept.join(" ")));
                }
                continue;
            }
            ["neighbor", _, style] => {
                out.push_str(&format!("neighbor {} {style}\n", num(skin)));
                continue;
            }
            ["variable", "delta", "equal", d] => {
                delta = d
                    .parse()
                    .with_context(|| format!("tuned deck: delta `{d}`"))?;
                out.push_str(line);
                out.push('\n');
                for (id, group, args) in &fixes {
                    let args: Vec<String> = args
                        .iter()
                        .map(|a| value(a, &vars, delta))
                        .collect::<Result<_>>()?;
                    out.push_str(&format!("fix {id} {group} aveforce {}\n", args.join(" ")));
                }
                continue;
            }
            ["variable", name, "equal", formula] if name.starts_with("plate_") => {
                if let Some(c) = plate_formula(formula) {
                    vars.push((name.to_string(), c));
                    continue;
                }
            }
            ["fix", id, group, "aveforce", args @ ..] => {
                let args: Vec<String> = args.iter().map(|a| a.to_string()).collect();
                if args.iter().any(|a| a.starts_with("v_")) {
                    let now: Vec<String> = args
                        .iter()
                        .map(|a| value(a, &vars, delta))
                        .collect::<Result<_>>()?;
                    out.push_str(&format!("fix {id} {group} aveforce {}\n", now.join(" ")));
                    fixes.push((id.to_string(), group.to_string(), args));
                    continue;
                }
            }
            _ => {}
        }
        out.push_str(line);
        out.push('\n');
    }
    Ok(out)
}

/// `(a+b*v_delta)/n` (as the validation deck writes a plate's force per
/// grain) as [a, b, n]; `None` for any other formula.
fn plate_formula(f: &str) -> Option<[f64; 3]> {
    let (sum, n) = f.strip_prefix('(')?.split_once(")/")?;
    let (a, rest) = sum.split_once('+')?;
    let b = rest.strip_suffix("*v_delta")?;
    Some([a.parse().ok()?, b.parse().ok()?, n.parse().ok()?])
}

/// The native engine's vector kernels as one label: what this host runs
/// with the given environment (`GRANFLOW_SCALAR`, `GRANFLOW_NO_AVX512`).
fn kernels(env: &[(&str, &str)]) -> &'static str {
    let has = |k: &str| env.iter().any(|(e, _)| *e == k);
    #[cfg(target_arch = "x86_64")]
    {
        if has("GRANFLOW_SCALAR") || !std::is_x86_feature_detected!("avx2") {
            "scalar"
        } else if has("GRANFLOW_NO_AVX512") || !std::is_x86_feature_detected!("avx512f") {
            "avx2"
        } else {
            "avx512"
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = has;
        "scalar"
    }
}

/// Busy processes competing for the cores while they live: each is a shell
/// loop that ends by itself when this process is gone (it polls its parent
/// with `kill -0`), and dropping the guard kills them by pid, so neither an
/// error, a Ctrl-C (which reaches the whole process group) nor a killed
/// bench leaves one running.
struct Busy(Vec<std::process::Child>);

impl Busy {
    fn start(n: usize) -> Result<Busy> {
        let mut b = Busy(Vec::with_capacity(n));
        for _ in 0..n {
            let child = Command::new("sh")
                .args(["-c", "while kill -0 $PPID 2>/dev/null; do :; done"])
                .stdin(std::process::Stdio::null())
                .spawn()
                .context("starting a busy process (sh)")?;
            b.0.push(child);
        }
        Ok(b)
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Peak RSS in kB written by `/usr/bin/time -f %M -o FILE`.
fn read_kb(path: &Path) -> Result<u64> {
    let s = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    s.lines()
        .rev()
        .find_map(|l| l.trim().parse().ok())
        .with_context(|| format!("no peak RSS in {}", path.display()))
}

/// One measurement.
#[derive(Debug, Clone)]
struct Measured {
    loop_s: f64,
    process_s: f64,
    peak_kb: u64,
    /// A native run's share of steps on its team of threads.
    team_share: Option<f64>,
}

fn native(
    bin: &Path,
    scene: &Path,
    out: &Path,
    threads: usize,
    env: &[(&str, &str)],
) -> Result<Measured> {
    let _ = std::fs::remove_dir_all(out);
    std::fs::create_dir_all(out)?;
    let mem = out.join("peak_rss_kb");
    let t = Instant::now();
    let st = Command::new("/usr/bin/time")
        .arg("-f")
        .arg("%M")
        .arg("-o")
        .arg(&mem)
        .arg(bin)
        .arg("--threads")
        .arg(threads.to_string())
        .arg("run")
        .arg(scene)
        .arg("--out")
        .arg(out.join("run"))
        .arg("--quiet")
        .envs(env.iter().copied())
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .status()?;
    let process_s = t.elapsed().as_secs_f64();
    if !st.success() {
        bail!("native run of {} failed: {st}", scene.display());
    }
    let path = out.join("run/summary.json");
    let summary: RunSummary = serde_json::from_slice(&std::fs::read(&path)?)
        .with_context(|| format!("{}", path.display()))?;
    Ok(Measured {
        loop_s: summary.loop_s,
        process_s,
        peak_kb: read_kb(&mem)?,
        team_share: Some(summary.team_steps as f64 / summary.steps.max(1) as f64),
    })
}

/// LAMMPS on `scene_path` with `ranks` processes: the validation deck, or
/// with `tuned`, [`tuned_deck`] of it.
fn lammps(scene_path: &Path, out: &Path, ranks: usize, tuned: bool) -> Result<Measured> {
    let _ = std::fs::remove_dir_all(out);
    let scene = Scene::load(scene_path)?;
    let files = write_deck(
        &scene,
        Engine::Lammps,
        out,
        &scene_path.display().to_string(),
    )?;
    if tuned {
        let deck = std::fs::read_to_string(&files.deck)?;
        write_atomic(&files.deck, tuned_deck(&deck, TUNED_SKIN)?.as_bytes())?;
    }
    let inner = "/usr/bin/time -f %M -o peak_rss_kb.${OMPI_COMM_WORLD_RANK:-0} \
                 lmp -in in.deck -log log.lammps -screen none";
    let t = Instant::now();
    let st = if ranks == 1 {
        Command::new("sh")
            .arg("-c")
            .arg(inner)
            .current_dir(&files.dir)
            .status()?
    } else {
        Command::new("mpirun")
            .args(["--allow-run-as-root", "-np", &ranks.to_string()])
            .args(["sh", "-c", inner])
            .current_dir(&files.dir)
            .stdout(std::process::Stdio::null())
            .status()?
    };
    let process_s = t.elapsed().as_secs_f64();
    if !st.success() {
        bail!(
            "lmp ({ranks} ranks) on {} failed: {st}",
            files.dir.display()
        );
    }
    let log = std::fs::read_to_string(files.dir.join("log.lammps"))?;
    let loop_s: f64 = log
        .lines()
        .filter_map(|l| l.strip_prefix("Loop time of "))
        .filter_map(|r| r.split_whitespace().next()?.parse::<f64>().ok())
        .sum();
    let mut peak_kb = 0;
    for r in 0..ranks {
        peak_kb += read_kb(&files.dir.join(format!("peak_rss_kb.{r}")))?;
    }
    Ok(Measured {
        loop_s,
        process_s,
        peak_kb,
        team_share: None,
    })
}

/// The fastest of several measurements (its own peak RSS) and the median
/// loop time.
fn best_and_median(ms: &[Measured]) -> Result<(Measured, f64)> {
    let best = ms
        .iter()
        .min_by(|a, b| a.loop_s.total_cmp(&b.loop_s))
        .context("no measurement")?;
    let t: Vec<f64> = ms.iter().map(|m| m.loop_s).collect();
    Ok((best.clone(), median(t).context("no measurement")?))
}

/// The median of `v` (`None` if empty).
fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

/// The speed ratio of each round: LAMMPS' loop over the native loop of the
/// same round. The configurations of a round run back to back, so a slow
/// phase of the host slows both sides of a round's ratio, where the
/// best-of ratio pairs two runs that may be minutes apart; their spread
/// is the error bar of the ratio.
#[derive(Debug, Clone)]
struct RoundRatios {
    rounds: Vec<f64>,
    median: f64,
    min: f64,
    max: f64,
}

impl RoundRatios {
    fn of(lammps: &[Measured], native: &[Measured]) -> Option<RoundRatios> {
        let rounds: Vec<f64> = lammps
            .iter()
            .zip(native)
            .map(|(l, n)| l.loop_s / n.loop_s)
            .collect();
        Some(RoundRatios {
            median: median(rounds.clone())?,
            min: rounds.iter().copied().fold(f64::INFINITY, f64::min),
            max: rounds.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            rounds,
        })
    }

    fn json(&self) -> serde_json::Value {
        json!({
            "rounds": self.rounds,
            "median": self.median,
            "min": self.min,
            "max": self.max,
        })
    }

    /// "median (min–max)".
    fn cell(r: &Option<RoundRatios>) -> String {
        r.as_ref().map_or("–".to_string(), |r| {
            format!("{:.2} ({:.2}–{:.2})", r.median, r.min, r.max)
        })
    }
}

/// 1-minute load average (other work on the cores skews the numbers).
fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// What one configuration of a case runs.
#[derive(Debug, Clone)]
enum Kind {
    /// The native binary with these environment variables.
    Native(Vec<(&'static str, &'static str)>),
    /// LAMMPS with the validation deck, or (`true`) the tuned one.
    Lammps(bool),
}

#[derive(Debug, Clone)]
struct Config {
    label: String,
    workers: usize,
    /// Busy processes beside it (0: uncontended).
    busy: usize,
    kind: Kind,
}

impl Config {
    fn dir(&self, case: &Path) -> PathBuf {
        let what = match &self.kind {
            Kind::Native(env) if env.is_empty() => "native".to_string(),
            Kind::Native(_) => "native-env".to_string(),
            Kind::Lammps(false) => "lammps".to_string(),
            Kind::Lammps(true) => "lammps-tuned".to_string(),
        };
        case.join(format!("{what}-{}", self.workers))
    }

    fn run(&self, bin: &Path, scene: &Path, case: &Path) -> Result<Measured> {
        match &self.kind {
            Kind::Native(env) => native(bin, scene, &self.dir(case), self.workers, env),
            Kind::Lammps(tuned) => lammps(scene, &self.dir(case), self.workers, *tuned),
        }
    }

    fn is_native(&self) -> bool {
        matches!(self.kind, Kind::Native(_))
    }
}

/// The configurations of a case: uncontended, every engine and kernel set;
/// with `contended`, the native default and LAMMPS' validation deck (1 and
/// 2 workers) again beside one busy process, and beside one per core.
fn configs(have_lmp: bool, contended: bool, cores: usize) -> Vec<Config> {
    let mut out = Vec::new();
    let mut modes = vec![0];
    if contended {
        modes.push(1);
        if cores > 1 {
            modes.push(cores);
        }
    }
    let avx2 = kernels(&[]) == "avx512";
    for busy in modes {
        let tag = if busy == 0 {
            String::new()
        } else {
            format!(" +{busy} busy")
        };
        for workers in [1, 2] {
            let mut add = |label: String, kind| {
                out.push(Config {
                    label: format!("{label}{tag}"),
                    workers,
                    busy,
                    kind,
                })
            };
            add(format!("native {workers}T"), Kind::Native(Vec::new()));
            if busy == 0 && avx2 {
                add(
                    format!("native {workers}T avx2"),
                    Kind::Native(vec![("GRANFLOW_NO_AVX512", "1")]),
                );
            }
            if have_lmp {
                let lmp = if workers == 1 {
                    "lammps serial".to_string()
                } else {
                    format!("lammps mpi {workers}")
                };
                add(lmp.clone(), Kind::Lammps(false));
                if busy == 0 {
                    add(format!("{lmp} tuned"), Kind::Lammps(true));
                }
            }
        }
    }
    out
}

const USAGE: &str =
    "cargo xtask bench [--prepare] [--contended] [--repeat N] [--case NAME]... [--out DIR]";

/// The options of `cargo xtask bench`.
struct Options {
    force_prepare: bool,
    contended: bool,
    repeat: usize,
    only: Vec<String>,
    out: PathBuf,
}

impl Options {
    fn parse(root: &Path, args: &[String]) -> Result<Options> {
        let mut o = Options {
            force_prepare: false,
            contended: false,
            repeat: REPEAT,
            only: Vec::new(),
            out: root.join("target/bench"),
        };
        let mut it = args.iter();
        while let Some(a) = it.next() {
            match a.as_str() {
                "--prepare" => o.force_prepare = true,
                "--contended" => o.contended = true,
                "--repeat" => {
                    let n = it.next().context("--repeat needs a count")?;
                    o.repeat = n
                        .parse()
                        .ok()
                        .filter(|&n: &usize| n > 0)
                        .with_context(|| format!("--repeat {n}: give a positive integer"))?;
                }
                "--case" => o
                    .only
                    .push(it.next().context("--case needs a name")?.clone()),
                "--out" => o.out = PathBuf::from(it.next().context("--out needs a directory")?),
                other => bail!("unknown option {other}; usage: {USAGE}"),
            }
        }
        Ok(o)
    }
}

/// `cargo build --release --bin granflow` in `root`; the binary.
fn build_native(root: &Path) -> Result<PathBuf> {
    let st = Command::new("cargo")
        .args(["build", "--release", "--bin", "granflow"])
        .current_dir(root)
        .status()?;
    if !st.success() {
        bail!("cargo build --release --bin granflow failed");
    }
    Ok(root.join("target/release/granflow"))
}

/// The cases `o` asks for (all without `--case`), the thick layers' scenes
/// prepared first if absent or with `--prepare`.
fn cases(root: &Path, o: &Options) -> Result<Vec<Case>> {
    let scenes = root.join("target/bench/scenes");
    if o.force_prepare || !scenes.join("thick-20k.toml").exists() {
        prepare(root, &scenes)?;
    }
    let all_cases = [
        ("couette", root.join("scenes/bench/couette.toml")),
        ("thick-5k", scenes.join("thick-5k.toml")),
        ("thick-20k", scenes.join("thick-20k.toml")),
    ];
    if let Some(bad) = o
        .only
        .iter()
        .find(|n| all_cases.iter().all(|(c, _)| c != n))
    {
        bail!("--case {bad}: no such case; the cases are couette, thick-5k, thick-20k");
    }
    let mut cases = Vec::new();
    for (name, path) in all_cases {
        if !o.only.is_empty() && !o.only.iter().any(|n| n == name) {
            continue;
        }
        let sc = Scene::load(&path)?;
        cases.push(Case {
            name,
            grains: sc.total_grains(),
            steps: sc.total_steps(),
            scene: path,
        });
    }
    Ok(cases)
}

/// Every configuration of case `c`, `repeat` rounds of them in turn (one
/// contention mode at a time, its busy processes alive only while its
/// configurations run): per configuration its measurements in round order.
fn measure_case(
    c: &Case,
    configs: &[Config],
    repeat: usize,
    bin: &Path,
    dir: &Path,
) -> Result<Vec<Vec<Measured>>> {
    let mut all: Vec<Vec<Measured>> = vec![Vec::new(); configs.len()];
    for rep in 0..repeat {
        let mut k = 0;
        while k < configs.len() {
            let busy = configs[k].busy;
            let _busy = Busy::start(busy)?;
            while k < configs.len() && configs[k].busy == busy {
                let cf = &configs[k];
                eprintln!("bench: {} {} ({}/{repeat})", c.name, cf.label, rep + 1);
                all[k].push(cf.run(bin, &c.scene, dir)?);
                k += 1;
            }
        }
    }
    Ok(all)
}

/// One configuration's result: its best and median, and for a native one
/// its ratios against LAMMPS with as many processes as it has threads,
/// under the same contention (validation deck and tuned).
struct Row<'a> {
    cf: &'a Config,
    best: Measured,
    median: f64,
    speed: Option<f64>,
    speed_tuned: Option<f64>,
    per_round: Option<RoundRatios>,
    per_round_tuned: Option<RoundRatios>,
    mem: Option<f64>,
    /// A native multi-thread row's share of steps on the team of threads:
    /// of its best run, and the least over its runs.
    team: Option<(f64, f64)>,
}

/// The rows of configurations `configs` measured as `all`.
fn rows<'a>(configs: &'a [Config], all: &[Vec<Measured>]) -> Result<Vec<Row<'a>>> {
    let best: Vec<(Measured, f64)> = all
        .iter()
        .map(|ms| best_and_median(ms))
        .collect::<Result<_>>()?;
    let partner = |cf: &Config, tuned: bool| {
        configs
            .iter()
            .position(|l| {
                matches!(l.kind, Kind::Lammps(t) if t == tuned)
                    && l.workers == cf.workers
                    && l.busy == cf.busy
            })
            .filter(|_| cf.is_native())
    };
    Ok(configs
        .iter()
        .enumerate()
        .map(|(k, cf)| {
            let m = &best[k].0;
            let ratio = |tuned| partner(cf, tuned).map(|l| best[l].0.loop_s / m.loop_s);
            let rounds = |tuned| partner(cf, tuned).and_then(|l| RoundRatios::of(&all[l], &all[k]));
            Row {
                cf,
                best: m.clone(),
                median: best[k].1,
                speed: ratio(false),
                speed_tuned: ratio(true),
                per_round: rounds(false),
                per_round_tuned: rounds(true),
                mem: partner(cf, false).map(|l| m.peak_kb as f64 / best[l].0.peak_kb as f64),
                team: team_shares(cf, m, &all[k]),
            }
        })
        .collect())
}

/// For a native row with more than one thread: the share of steps its
/// best run took on the team of threads, and the least over its runs (a
/// run whose governor chose one thread timed one thread).
fn team_shares(cf: &Config, best: &Measured, runs: &[Measured]) -> Option<(f64, f64)> {
    let share = best.team_share.filter(|_| cf.workers > 1)?;
    let least = runs
        .iter()
        .filter_map(|m| m.team_share)
        .fold(f64::INFINITY, f64::min);
    Some((share, least))
}

/// The header of the printed table.
const TABLE_HEAD: &str = "| case | grains | steps | engine | loop s (best) | loop s (median) | spread | steps/s | particle-steps/s | peak RSS MB | speed native/LAMMPS | native/LAMMPS tuned | per round: median (min–max) | tuned, per round | memory native/LAMMPS | steps on the team: best run (least) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";

impl Row<'_> {
    fn steps_per_s(&self, c: &Case) -> f64 {
        c.steps as f64 / self.best.loop_s
    }

    /// The row's line of the printed table.
    fn line(&self, c: &Case) -> String {
        let (m, sps) = (&self.best, self.steps_per_s(c));
        let f = |x: Option<f64>| x.map_or("–".to_string(), |v| format!("{v:.2}"));
        format!(
            "| {} | {} | {} | {} | {:.3} | {:.3} | {:.2} | {:.0} | {:.3e} | {:.1} | {} | {} | {} | {} | {} | {} |\n",
            c.name,
            c.grains,
            c.steps,
            self.cf.label,
            m.loop_s,
            self.median,
            self.median / m.loop_s,
            sps,
            sps * c.grains as f64,
            m.peak_kb as f64 / 1024.0,
            f(self.speed),
            f(self.speed_tuned),
            RoundRatios::cell(&self.per_round),
            RoundRatios::cell(&self.per_round_tuned),
            f(self.mem),
            self.team.map_or("–".to_string(), |(b, l)| format!(
                "{:.0} % ({:.0} %)",
                100.0 * b,
                100.0 * l
            ))
        )
    }

    /// The row's record in bench.json.
    fn json(&self, c: &Case, root: &Path) -> serde_json::Value {
        let (cf, m, sps) = (self.cf, &self.best, self.steps_per_s(c));
        let (kern, deck) = match &cf.kind {
            Kind::Native(env) => (Some(kernels(env)), None),
            Kind::Lammps(t) => (None, Some(if *t { "tuned" } else { "validation" })),
        };
        json!({
            "case": c.name,
            "scene": c.scene.strip_prefix(root).unwrap_or(&c.scene).display().to_string(),
            "grains": c.grains,
            "steps": c.steps,
            "engine": cf.label,
            "threads_or_ranks": cf.workers,
            "contended": cf.busy > 0,
            "busy_processes": cf.busy,
            "kernels": kern,
            "lammps_deck": deck,
            "loop_s": m.loop_s,
            "loop_s_median": self.median,
            "spread_median_over_best": self.median / m.loop_s,
            "process_s": m.process_s,
            "steps_per_s": sps,
            "particle_steps_per_s": sps * c.grains as f64,
            "peak_rss_kb": m.peak_kb,
            "speed_ratio_native_over_lammps": self.speed,
            "speed_ratio_native_over_lammps_tuned": self.speed_tuned,
            "speed_ratio_per_round": self.per_round.as_ref().map(RoundRatios::json),
            "speed_ratio_tuned_per_round": self.per_round_tuned.as_ref().map(RoundRatios::json),
            "memory_ratio_native_over_lammps": self.mem,
            "team_steps_share": self.team.map(|t| t.0),
            "team_steps_share_least": self.team.map(|t| t.1),
        })
    }
}

/// How much faster each engine runs a case on two workers than on one
/// (best loop at 1 over best loop at 2, uncontended): the ratio at two
/// workers is the ratio at one times `native / lammps_tuned`, so a 2-worker
/// ratio below the 1-worker one is the native engine scaling less than
/// LAMMPS on this host, not a slower kernel.
struct Scaling {
    native: Option<f64>,
    lammps: Option<f64>,
    lammps_tuned: Option<f64>,
}

/// The header of the printed scaling table.
const SCALING_HEAD: &str = "| case | native: 2 threads over 1 | LAMMPS: 2 ranks over 1 | tuned LAMMPS: 2 ranks over 1 | ratio at 2 workers over ratio at 1 (tuned) |\n|---|---|---|---|---|\n";

impl Scaling {
    fn of(rows: &[Row]) -> Scaling {
        let best = |workers: usize, native: bool, tuned: bool| {
            rows.iter()
                .find(|r| {
                    r.cf.workers == workers
                        && r.cf.busy == 0
                        && match &r.cf.kind {
                            Kind::Native(env) => native && env.is_empty(),
                            Kind::Lammps(t) => !native && *t == tuned,
                        }
                })
                .map(|r| r.best.loop_s)
        };
        let gain = |native, tuned| Some(best(1, native, tuned)? / best(2, native, tuned)?);
        Scaling {
            native: gain(true, false),
            lammps: gain(false, false),
            lammps_tuned: gain(false, true),
        }
    }

    fn relative(&self) -> Option<f64> {
        Some(self.native? / self.lammps_tuned?)
    }

    fn line(&self, c: &Case) -> String {
        let f = |x: Option<f64>| x.map_or("–".to_string(), |v| format!("{v:.2}"));
        format!(
            "| {} | {} | {} | {} | {} |\n",
            c.name,
            f(self.native),
            f(self.lammps),
            f(self.lammps_tuned),
            f(self.relative())
        )
    }

    fn json(&self, c: &Case) -> serde_json::Value {
        json!({
            "case": c.name,
            "native_2_threads_over_1": self.native,
            "lammps_2_ranks_over_1": self.lammps,
            "lammps_tuned_2_ranks_over_1": self.lammps_tuned,
            "ratio_at_2_over_ratio_at_1_tuned": self.relative(),
        })
    }
}

/// Entry point of the subcommand.
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    let o = Options::parse(root, args)?;
    let bin = build_native(root)?;
    let have_lmp = granflow::reference::runner::available(Engine::Lammps);
    let cases = cases(root, &o)?;
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let load_before = load_average();
    let (mut records, mut table) = (Vec::new(), String::from(TABLE_HEAD));
    let (mut scaling, mut scaling_table) = (Vec::new(), String::from(SCALING_HEAD));
    let configs = configs(have_lmp, o.contended, cores);
    for c in &cases {
        let all = measure_case(c, &configs, o.repeat, &bin, &o.out.join(c.name))?;
        let rows = rows(&configs, &all)?;
        for row in &rows {
            table.push_str(&row.line(c));
            records.push(row.json(c, root));
        }
        let s = Scaling::of(&rows);
        scaling_table.push_str(&s.line(c));
        scaling.push(s.json(c));
    }
    std::fs::create_dir_all(&o.out)?;
    let doc = json!({
        "lammps": if have_lmp { "lmp (live)" } else { "not installed: native only" },
        "host_cores": cores,
        "host_kernels": kernels(&[]),
        "lammps_tuned_skin": TUNED_SKIN,
        "repeat_best_of": o.repeat,
        "load_average_1min_before": load_before,
        "load_average_1min_after": load_average(),
        "records": records,
        "scaling": scaling,
    });
    write_atomic(&o.out.join("bench.json"), &serde_json::to_vec_pretty(&doc)?)?;
    println!("{table}");
    println!("{scaling_table}");
    println!("wrote {}", o.out.join("bench.json").display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const DECK: &str = "atom_modify map array sort 0 0.0\n\
        neighbor 0.3 bin\n\
        variable delta equal 0.0\n\
        variable plate_top_fx equal (0.0+1000.0*v_delta)/50\n\
        variable plate_top_fy equal (-1000.0+0.0*v_delta)/50\n\
        fix plate_top_ave plate_top aveforce v_plate_top_fx v_plate_top_fy NULL\n\
        fix gf_2d all enforce2d\n\
        variable delta equal 0.4\n\
        run 20000\n";

    #[test]
    fn the_tuned_deck_sorts_by_default_and_drives_the_plates_by_constants() {
        let t = tuned_deck(DECK, 0.2).unwrap();
        assert!(
            t.starts_with("atom_modify map array\nneighbor 0.2 bin\n"),
            "{t}"
        );
        assert!(!t.contains("v_plate"), "{t}");
        assert!(!t.contains("variable plate"), "{t}");
        // the fix at its place for δ = 0, redefined for the segment's δ = 0.4
        assert!(
            t.contains("fix plate_top_ave plate_top aveforce 0.0 -20.0 NULL\nfix gf_2d"),
            "{t}"
        );
        assert!(t.contains("variable delta equal 0.4\nfix plate_top_ave plate_top aveforce 8.0 -20.0 NULL\nrun 20000"), "{t}");
    }

    #[test]
    fn a_plate_formula_of_another_form_is_left_to_lammps() {
        assert_eq!(
            plate_formula("(0.0+-1000.0*v_delta)/50"),
            Some([0.0, -1000.0, 50.0])
        );
        assert_eq!(plate_formula("v_a*2"), None);
        let deck = "variable plate_x equal v_a*2\nfix a b aveforce v_plate_x NULL NULL\n";
        // the variable stays, so the fix cannot be made constant: an error
        assert!(tuned_deck(deck, 0.3).is_err());
    }

    fn m(loop_s: f64) -> Measured {
        Measured {
            loop_s,
            process_s: loop_s,
            peak_kb: 0,
            team_share: None,
        }
    }

    #[test]
    fn scaling_divides_each_engines_one_worker_time_by_its_two_worker_time() {
        let configs = configs(true, false, 2);
        let loop_of = |cf: &Config| match (&cf.kind, cf.workers) {
            (Kind::Native(env), 1) if env.is_empty() => 0.4,
            (Kind::Native(env), 2) if env.is_empty() => 0.25,
            (Kind::Native(_), _) => 9.0,
            (Kind::Lammps(false), w) => [2.0, 1.0][w - 1],
            (Kind::Lammps(true), w) => [1.8, 1.2][w - 1],
        };
        let all: Vec<Vec<Measured>> = configs
            .iter()
            .map(|cf| {
                // a slower run, half of it on one thread
                let mut run = m(1.1 * loop_of(cf));
                run.team_share = cf.is_native().then_some(0.5);
                let mut best = m(loop_of(cf));
                best.team_share = cf.is_native().then_some(1.0);
                vec![run, best.clone(), best]
            })
            .collect();
        let rows = rows(&configs, &all).unwrap();
        let s = Scaling::of(&rows);
        let near = |a: Option<f64>, b: f64| (a.unwrap() - b).abs() < 1e-12;
        assert!(near(s.native, 1.6) && near(s.lammps, 2.0) && near(s.lammps_tuned, 1.5));
        // the 2-worker ratio (1.2 / 0.25) over the 1-worker one (1.8 / 0.4)
        assert!(near(s.relative(), (1.2 / 0.25) / (1.8 / 0.4)));
        // team shares on the native 2-thread rows only: best run, least run
        for r in &rows {
            let want = (r.cf.is_native() && r.cf.workers == 2).then_some((1.0, 0.5));
            assert_eq!(r.team, want, "{}", r.cf.label);
        }
    }

    #[test]
    fn the_ratio_of_each_round_pairs_the_runs_of_that_round() {
        let lmp = [m(2.0), m(8.0), m(3.0), m(2.2)];
        let native = [m(1.0), m(2.0), m(1.0), m(1.1)];
        let r = RoundRatios::of(&lmp, &native).unwrap();
        assert_eq!(r.rounds, vec![2.0, 4.0, 3.0, 2.0]);
        // even count: the mean of the middle two
        assert_eq!((r.median, r.min, r.max), (2.5, 2.0, 4.0));
        assert_eq!(RoundRatios::cell(&Some(r)), "2.50 (2.00–4.00)");
        assert!(RoundRatios::of(&[], &[]).is_none());
        assert_eq!(median(vec![3.0, 1.0, 2.0]), Some(2.0));
    }

    #[test]
    fn busy_processes_end_with_their_guard() {
        let pids: Vec<u32> = {
            let b = Busy::start(2).unwrap();
            b.0.iter().map(|c| c.id()).collect()
        };
        for pid in pids {
            assert!(
                !Path::new(&format!("/proc/{pid}")).exists(),
                "busy {pid} still runs"
            );
        }
    }
}
