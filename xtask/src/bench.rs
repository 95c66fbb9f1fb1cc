//! `cargo xtask bench [--prepare] [--out DIR]`: the native engine against
//! LAMMPS (serial and `mpirun -np 2`) on the same scenes, from the same
//! initial state, with the same dump and thermo cadence (docs/performance.md).
//!
//! Cases:
//! - `couette`: scenes/bench/couette.toml (550 grains: a short compression,
//!   then the flowing stop at δ = 0.4);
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
use granflow::engine::System;
use granflow::reference::{write_deck, Engine};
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
const THICK_20K_STEPS: u64 = 1000;
/// Each measurement is repeated this often, the configurations of a case
/// interleaved (native 1T, 2T, LAMMPS serial, MPI, then again), so that a
/// slow phase of the host hits all of them; the fastest counts. On this
/// kind of host (2 shared vCPUs) single runs vary by ±20% within minutes
/// (7 rather than 5 since the loop became 3× faster: more runs per phase).
const REPEAT: usize = 7;

/// Run the prep scene natively to its end and return the final system.
fn settle(scene: &Scene) -> System {
    let mut sys = System::new(scene).expect("initial state");
    for seg in &scene.segments {
        sys.setup(seg.delta);
        for _ in 0..seg.steps {
            sys.step();
        }
    }
    sys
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
    let sys = pool.install(|| settle(&scene));
    eprintln!("bench: settled in {:.1} s", t.elapsed().as_secs_f64());
    std::fs::create_dir_all(dir)?;
    for (file, tile, steps) in [
        ("thick-5k.toml", 1, THICK_BENCH_STEPS),
        ("thick-20k.toml", 4, THICK_20K_STEPS),
    ] {
        let stem = file.trim_end_matches(".toml");
        let data = format!("{stem}.data");
        std::fs::write(dir.join(&data), data_file(&sys, tile, scene.domain.lx))?;
        let text = listed_scene(&prep, &sys, tile, steps, &format!("bench-{stem}"), &data)?;
        std::fs::write(dir.join(file), text)?;
    }
    Ok(())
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
}

fn native(bin: &Path, scene: &Path, out: &Path, threads: usize) -> Result<Measured> {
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
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .status()?;
    let process_s = t.elapsed().as_secs_f64();
    if !st.success() {
        bail!("native run of {} failed: {st}", scene.display());
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("run/summary.json"))?)?;
    Ok(Measured {
        loop_s: summary["loop_s"].as_f64().context("loop_s")?,
        process_s,
        peak_kb: read_kb(&mem)?,
    })
}

fn lammps(scene_path: &Path, out: &Path, ranks: usize) -> Result<Measured> {
    let _ = std::fs::remove_dir_all(out);
    let scene = Scene::load(scene_path)?;
    let files = write_deck(
        &scene,
        Engine::Lammps,
        out,
        &scene_path.display().to_string(),
    )?;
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
    })
}

/// The fastest of several measurements (its own peak RSS) and the median
/// loop time.
fn best_and_median(ms: &[Measured]) -> Result<(Measured, f64)> {
    let best = ms
        .iter()
        .min_by(|a, b| a.loop_s.total_cmp(&b.loop_s))
        .context("no measurement")?;
    let mut t: Vec<f64> = ms.iter().map(|m| m.loop_s).collect();
    t.sort_by(f64::total_cmp);
    let median = if t.len() % 2 == 1 {
        t[t.len() / 2]
    } else {
        0.5 * (t[t.len() / 2 - 1] + t[t.len() / 2])
    };
    Ok((best.clone(), median))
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

/// Entry point of the subcommand.
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    let mut force_prepare = false;
    let mut out = root.join("target/bench");
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--prepare" => force_prepare = true,
            "--out" => out = PathBuf::from(it.next().context("--out needs a directory")?),
            other => {
                bail!("unknown option {other}; usage: cargo xtask bench [--prepare] [--out DIR]")
            }
        }
    }
    let st = Command::new("cargo")
        .args(["build", "--release", "--bin", "granflow"])
        .current_dir(root)
        .status()?;
    if !st.success() {
        bail!("cargo build --release --bin granflow failed");
    }
    let bin = root.join("target/release/granflow");
    let have_lmp = granflow::reference::runner::available(Engine::Lammps);
    let scenes = root.join("target/bench/scenes");
    if force_prepare || !scenes.join("thick-20k.toml").exists() {
        prepare(root, &scenes)?;
    }
    let mut cases = Vec::new();
    for (name, path) in [
        ("couette", root.join("scenes/bench/couette.toml")),
        ("thick-5k", scenes.join("thick-5k.toml")),
        ("thick-20k", scenes.join("thick-20k.toml")),
    ] {
        let sc = Scene::load(&path)?;
        cases.push(Case {
            name,
            grains: sc.total_grains(),
            steps: sc.total_steps(),
            scene: path,
        });
    }
    let load_before = load_average();
    let mut records = Vec::new();
    let mut table = String::from(
        "| case | grains | steps | engine | loop s (best) | loop s (median) | steps/s | particle-steps/s | peak RSS MB | speed native/LAMMPS | memory native/LAMMPS |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for c in &cases {
        let dir = out.join(c.name);
        // (label, workers, is LAMMPS)
        let mut configs: Vec<(String, usize, bool)> = vec![
            ("native 1T".into(), 1, false),
            ("native 2T".into(), 2, false),
        ];
        if have_lmp {
            configs.push(("lammps serial".into(), 1, true));
            configs.push(("lammps mpi 2".into(), 2, true));
        }
        let mut all: Vec<Vec<Measured>> = vec![Vec::new(); configs.len()];
        for rep in 0..REPEAT {
            for ((label, n, lmp), ms) in configs.iter().zip(all.iter_mut()) {
                eprintln!("bench: {} {label} ({}/{REPEAT})", c.name, rep + 1);
                ms.push(if *lmp {
                    lammps(&c.scene, &dir.join(format!("lammps-{n}")), *n)?
                } else {
                    native(&bin, &c.scene, &dir.join(format!("native-{n}")), *n)?
                });
            }
        }
        let mut runs: Vec<(String, usize, Measured, f64)> = Vec::new();
        for ((label, n, _), ms) in configs.into_iter().zip(&all) {
            let (m, median) = best_and_median(ms)?;
            runs.push((label, n, m, median));
        }
        for (label, procs, m, median) in &runs {
            let sps = c.steps as f64 / m.loop_s;
            // the LAMMPS run with as many processes as this native run has threads
            let partner = runs
                .iter()
                .find(|(l, p, _, _)| l.starts_with("lammps") && p == procs);
            let (speed, mem) = match (label.starts_with("native"), partner) {
                (true, Some((_, _, l, _))) => (
                    Some(l.loop_s / m.loop_s),
                    Some(m.peak_kb as f64 / l.peak_kb as f64),
                ),
                _ => (None, None),
            };
            let f = |x: Option<f64>| x.map_or("–".to_string(), |v| format!("{v:.2}"));
            table.push_str(&format!(
                "| {} | {} | {} | {label} | {:.3} | {:.3} | {:.0} | {:.3e} | {:.1} | {} | {} |\n",
                c.name,
                c.grains,
                c.steps,
                m.loop_s,
                median,
                sps,
                sps * c.grains as f64,
                m.peak_kb as f64 / 1024.0,
                f(speed),
                f(mem)
            ));
            records.push(json!({
                "case": c.name,
                "scene": c.scene.strip_prefix(root).unwrap_or(&c.scene).display().to_string(),
                "grains": c.grains,
                "steps": c.steps,
                "engine": label,
                "threads_or_ranks": procs,
                "loop_s": m.loop_s,
                "loop_s_median": median,
                "process_s": m.process_s,
                "steps_per_s": sps,
                "particle_steps_per_s": sps * c.grains as f64,
                "peak_rss_kb": m.peak_kb,
                "speed_ratio_native_over_lammps": speed,
                "memory_ratio_native_over_lammps": mem,
            }));
        }
    }
    std::fs::create_dir_all(&out)?;
    let doc = json!({
        "lammps": if have_lmp { "lmp (live)" } else { "not installed: native only" },
        "host_cores": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        "repeat_best_of": REPEAT,
        "load_average_1min_before": load_before,
        "load_average_1min_after": load_average(),
        "records": records,
    });
    std::fs::write(out.join("bench.json"), serde_json::to_vec_pretty(&doc)?)?;
    println!("{table}");
    println!("wrote {}", out.join("bench.json").display());
    Ok(())
}
