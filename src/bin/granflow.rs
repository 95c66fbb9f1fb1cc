//! The `granflow` command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use granflow::measure::pipeline::{settings_for, RunMeasure};
use granflow::reference::runner::{run_deck_with, Launcher};
use granflow::reference::stage::Stage;
use granflow::reference::{deck_texts, DeckFiles, DeckOptions, DeckTexts, Engine};
use granflow::run::{run_scene, run_scene_with, write_data_file, RunOptions};
use granflow::scene::{derived, Scene};

#[derive(Parser, Debug)]
#[command(
    name = "granflow",
    version,
    about = "Granular shear-flow validation harness"
)]
struct Cli {
    /// Threads (default: all cores): the engine's parallel passes, and the dump writer of a system that steps on one. Output is identical for any count.
    #[arg(long, global = true, value_parser = positive::<usize>, allow_hyphen_values = true, value_name = "N")]
    threads: Option<usize>,
    /// Test hook: panic before the command runs (a real panic keeps its backtrace).
    #[arg(long, global = true, hide = true)]
    panic_for_test: bool,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run a scene natively and write a run directory.
    Run(RunArgs),
    /// Measure a run directory of either engine (grains.dump + contacts.dump)
    /// stop by stop; writes stops.json.
    Measure {
        /// Run directory (native `run` output or a deck directory after `--run`).
        dir: PathBuf,
        /// Scene file (default: DIR/scene.toml, written by `run` and `deck`).
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Output JSON (default: DIR/stops.json).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Keep the complete frames of a killed run without checkpoint (cut to the
    /// frame index, rename into place).
    Salvage {
        /// Run directory of the killed run.
        dir: PathBuf,
    },
    /// Validate a scene and print derived numbers (contact times, restitution, memory).
    Check {
        /// Scene file (TOML).
        scene: PathBuf,
    },
    /// Continuum order-parameter theory: bifurcation diagram, thick-layer profiles.
    Theory {
        #[command(subcommand)]
        cmd: granflow::theory::cli::TheoryCommand,
    },
    /// Write a LAMMPS or LIGGGHTS input deck and data file reproducing the native run.
    Deck(DeckArgs),
    /// Write the initial state of a scene as a LAMMPS data file.
    Data {
        /// Scene file (TOML).
        scene: PathBuf,
        /// Output data file.
        #[arg(long)]
        out: PathBuf,
    },
}

/// The options of `granflow run`.
#[derive(clap::Args, Debug)]
struct RunArgs {
    /// Scene file (TOML).
    scene: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Stop after N protocol steps (output stays complete, with a final frame).
    #[arg(long, value_parser = positive::<u64>, allow_hyphen_values = true, value_name = "N")]
    steps: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Measure every recorded stop in memory and write stops.json.
    #[arg(long)]
    measure: bool,
    /// Do not write dumps (with --measure: measure in memory only).
    #[arg(long)]
    no_dumps: bool,
    /// Write DIR/checkpoint.json every N steps (global steps that are multiples of N).
    #[arg(long, value_parser = positive::<u64>, allow_hyphen_values = true, value_name = "N")]
    checkpoint_every: Option<u64>,
    /// Continue the interrupted run in DIR from its checkpoint (byte-identical output).
    #[arg(long)]
    resume: bool,
    /// Start afresh in a directory that holds an interrupted run (its
    /// checkpoint and partial files are overwritten).
    #[arg(long, conflicts_with = "resume")]
    force: bool,
    /// Test hook: abort the process right after step N (simulates a crash).
    #[arg(long, hide = true, value_name = "N")]
    abort_at_step: Option<u64>,
    /// Write the final state to FILE when the run completes: a LAMMPS data
    /// file of every atom, which a scene starts from with `grains.state`.
    #[arg(long, value_name = "FILE")]
    state_out: Option<PathBuf>,
}

/// The options of `granflow deck`.
#[derive(clap::Args, Debug)]
struct DeckArgs {
    /// Scene file (TOML).
    scene: PathBuf,
    /// Reference engine: lammps or liggghts.
    #[arg(long, default_value = "lammps")]
    engine: String,
    /// Output directory (created): in.deck, data.grains; dumps when run.
    #[arg(long)]
    out: PathBuf,
    /// Run the engine on the deck (in --out) and stream its output.
    #[arg(long)]
    run: bool,
    /// With --run: do not echo the engine's output.
    #[arg(long)]
    quiet: bool,
    /// With --run: the command that starts the engine, e.g. "mpirun -np 8
    /// lmp" (default: $GRANFLOW_LMP / $GRANFLOW_LIGGGHTS, else the serial
    /// binary on PATH).
    #[arg(long)]
    lmp: Option<String>,
}

/// A positive integer option (`--steps`, `--threads`, ...), with a message
/// that says so for `-1` or `0` (clap would suggest `-- -1`).
fn positive<T: std::str::FromStr + PartialOrd + Default>(s: &str) -> Result<T, String> {
    match s.parse::<T>() {
        Ok(v) if v > T::default() => Ok(v),
        _ => Err(format!("must be a positive integer, got `{s}`")),
    }
}

/// A user error prints its message and cause chain only, whatever
/// RUST_BACKTRACE says (anyhow would append a captured backtrace); a panic
/// keeps the standard hook and its backtrace.
fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let top = e.to_string();
            eprintln!("Error: {top}");
            // a cause whose text the message already holds (an I/O error
            // wrapped with its file) is not repeated
            let causes: Vec<String> = e
                .chain()
                .skip(1)
                .map(|c| c.to_string())
                .filter(|c| !top.contains(c.as_str()))
                .collect();
            if !causes.is_empty() {
                eprintln!("\nCaused by:");
                for c in causes {
                    eprintln!("    {c}");
                }
            }
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    if cli.panic_for_test {
        panic!("test panic requested by --panic-for-test");
    }
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = cli.threads {
        pool = pool.num_threads(n);
    }
    let pool = pool.build().context("setting up the rayon thread pool")?;
    // The pool's size is the thread count the engine's team and the dump
    // writer read (rayon::current_num_threads: engine::threads); the
    // command runs on one of its workers.
    pool.install(|| command(cli))
}

fn command(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Run(a) => run_cmd(a)?,
        Cmd::Measure { dir, scene, out } => {
            granflow::measure::files::require_dumps(&dir)?;
            let path = scene.unwrap_or_else(|| dir.join("scene.toml"));
            let sc = Scene::load(&path)
                .with_context(|| format!("no scene for {}: pass --scene SCENE", dir.display()))?;
            granflow::measure::files::check_recorded(&sc, &dir)?;
            let rows = granflow::measure::files::measure_dir(&sc, &dir)?;
            print!("{}", granflow::measure::pipeline::table(&rows));
            let out = out.unwrap_or_else(|| dir.join("stops.json"));
            for p in granflow::measure::pipeline::write_outputs(&rows, &out)? {
                println!("wrote {}", p.display());
            }
        }
        Cmd::Check { scene } => check_cmd(&scene)?,
        Cmd::Salvage { dir } => {
            let s = granflow::run::salvage(&dir)?;
            println!(
                "{}: kept {} complete frames{}; cut {} bytes of a torn frame, {} of a torn thermo line",
                dir.display(),
                s.frames,
                s.last_frame_step
                    .map_or(String::new(), |st| format!(" (last at step {st})")),
                s.grains_bytes_cut,
                s.thermo_bytes_cut
            );
        }
        Cmd::Theory { cmd } => granflow::theory::cli::run(cmd)?,
        Cmd::Deck(a) => deck_cmd(a)?,
        Cmd::Data { scene, out } => {
            let sc = Scene::load(&scene)?;
            write_data_file(&sc, &out)?;
            println!("wrote {}", out.display());
        }
    }
    Ok(())
}

/// `granflow run`: a scene natively into a run directory (with --measure,
/// measured in memory).
fn run_cmd(a: RunArgs) -> Result<()> {
    let RunArgs {
        scene,
        out,
        steps,
        quiet,
        measure,
        no_dumps,
        checkpoint_every,
        resume,
        force,
        abort_at_step,
        state_out,
    } = a;
    let sc = Scene::load(&scene)?;
    if !resume && !force {
        granflow::run::refuse_interrupted(&out)?;
    }
    if measure && resume {
        anyhow::bail!(
            "--measure with --resume: the in-memory measurement would miss the frames \
             written before the checkpoint; measure a fresh run (drop --resume)"
        );
    }
    for w in derived::timestep_warnings(&sc) {
        eprintln!("warning: {w}");
    }
    let opts = RunOptions {
        out: out.clone(),
        max_steps: steps,
        progress: !quiet,
        no_dumps,
        checkpoint_every,
        resume,
        abort_at_step,
        state_out,
    };
    let mut meas = RunMeasure::new(&sc, settings_for(&sc));
    let s = if measure {
        run_scene_with(&sc, &opts, &mut meas)?
    } else {
        run_scene(&sc, &opts)?
    };
    // a self-contained copy of the scene, for `granflow measure DIR`
    granflow::dump::writer::write_atomic(
        &out.join("scene.toml"),
        Scene::resolved_text(&scene)?.as_bytes(),
    )?;
    if measure {
        let rows = meas.finish();
        print!("{}", granflow::measure::pipeline::table(&rows));
        granflow::measure::pipeline::write_outputs(&rows, &out.join("stops.json"))?;
    }
    println!(
        "{}: {} steps ({:.4} τ) of {} grains in {:.2} s: {:.0} steps/s, {:.3e} particle-steps/s, {} threads{}",
        s.scene,
        s.steps,
        s.time,
        s.grains,
        s.wall_s,
        s.steps_per_s,
        s.particle_steps_per_s,
        s.threads,
        if s.truncated { " (stopped early by --steps)" } else { "" }
    );
    println!("output in {}", out.display());
    Ok(())
}

/// `granflow check`: validate a scene as `run` would and print its derived numbers.
fn check_cmd(scene: &std::path::Path) -> Result<()> {
    let sc = Scene::load(scene)?;
    // what `run` refuses before its first step: memory, then placement
    derived::check_memory(&sc)?;
    granflow::engine::System::new(&sc)?;
    println!("scene {} ({}): valid", sc.name, scene.display());
    println!(
        "grains: {} flowing + {} plate = {}",
        sc.grain_count(),
        sc.total_grains() - sc.grain_count(),
        sc.total_grains()
    );
    println!(
        "dt = {:e}; protocol: {} segments, {} steps",
        sc.dt,
        sc.segments.len(),
        sc.total_steps()
    );
    println!(
        "{:<24} {:>12} {:>14} {:>12} {:>14} {:>14}",
        "contact kind", "meff", "t_c", "e", "steps/contact", "t_tangential"
    );
    for c in derived::contact_report(&sc) {
        println!(
            "{:<24} {:>12.6} {:>14.6e} {:>12.6} {:>14.1} {:>14.6e}",
            c.kind,
            c.meff,
            c.collision.contact_time,
            c.collision.restitution,
            c.steps_per_contact,
            c.tangential_time
        );
    }
    for w in derived::timestep_warnings(&sc) {
        println!("warning: {w}");
    }
    println!(
        "memory estimate: {:.1} MiB",
        derived::memory_estimate(&sc) as f64 / (1u64 << 20) as f64
    );
    Ok(())
}

/// `granflow deck`: a reference engine's deck of a scene, and with --run its run.
fn deck_cmd(a: DeckArgs) -> Result<()> {
    let DeckArgs {
        scene,
        engine,
        out,
        run,
        quiet,
        lmp,
    } = a;
    let eng = Engine::parse(&engine).with_context(|| {
        format!("unknown engine {engine:?}: use `--engine lammps` or `--engine liggghts`")
    })?;
    let sc = Scene::load(&scene)?;
    let source = scene.display().to_string();
    let texts = deck_texts(&sc, eng, &source, DeckOptions::default())?;
    let resolved = Scene::resolved_text(&scene)?;
    if !run {
        let files = write_deck_files(&texts, &resolved, &out)?;
        println!(
            "wrote {} and {}",
            files.deck.display(),
            files.data.display()
        );
        return Ok(());
    }
    // the run is made in OUT/.run.partial and replaces OUT's files only
    // once it passed its checks (reference::stage)
    let stage = Stage::begin(&out)?;
    if stage.finished_earlier {
        println!("moved an interrupted earlier run's files into place first");
    }
    write_deck_files(&texts, &resolved, stage.dir())?;
    let launcher = Launcher::choose(eng, lmp.as_deref())?;
    let run = run_deck_with(eng, &launcher, stage.dir(), |line| {
        if !quiet {
            eprintln!("{}: {line}", eng.binary());
        }
    });
    // lost atoms, or NaN / deep overlaps / energy growth in what
    // the run wrote (LAMMPS does not stop on NaN by itself)
    let report = match granflow::reference::check::check_run(&sc, eng, stage.dir(), run) {
        Ok(r) => r,
        Err(e) => {
            eprintln!(
                "note: {} keeps its previous output; this run's files are in {}",
                out.display(),
                stage.dir().display()
            );
            return Err(e.into());
        }
    };
    stage.publish()?;
    println!(
        "{} finished in {:.2} s; its deck, data file and dumps in {}",
        eng.binary(),
        report.wall_s,
        out.display()
    );
    Ok(())
}

/// The deck, the data file and the resolved scene in `dir`.
fn write_deck_files(texts: &DeckTexts, resolved: &str, dir: &Path) -> Result<DeckFiles> {
    let files = texts.write(dir)?;
    granflow::dump::writer::write_atomic(&dir.join("scene.toml"), resolved.as_bytes())?;
    Ok(files)
}
