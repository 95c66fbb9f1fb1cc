//! The `granflow` command line.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use granflow::measure::pipeline::{settings_for, RunMeasure};
use granflow::run::{run_scene, run_scene_with, write_data_file, RunOptions};
use granflow::scene::{derived, Scene};

#[derive(Parser, Debug)]
#[command(
    name = "granflow",
    version,
    about = "Granular shear-flow validation harness"
)]
struct Cli {
    /// Rayon worker threads (default: all cores). Output is identical for any count.
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run a scene natively and write a run directory.
    Run {
        /// Scene file (TOML).
        scene: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Stop after N protocol steps (output stays complete, with a final frame).
        #[arg(long)]
        steps: Option<u64>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Measure every recorded stop in memory and write stops.json.
        #[arg(long)]
        measure: bool,
        /// Write DIR/checkpoint.json every N steps (global steps that are multiples of N).
        #[arg(long, value_name = "N")]
        checkpoint_every: Option<u64>,
        /// Continue the interrupted run in DIR from its checkpoint (byte-identical output).
        #[arg(long)]
        resume: bool,
        /// Test hook: abort the process right after step N (simulates a crash).
        #[arg(long, hide = true, value_name = "N")]
        abort_at_step: Option<u64>,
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
    /// Write the initial state of a scene as a LAMMPS data file.
    Data {
        /// Scene file (TOML).
        scene: PathBuf,
        /// Output data file.
        #[arg(long)]
        out: PathBuf,
    },
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("setting up the rayon thread pool")?;
    }
    match cli.cmd {
        Cmd::Run {
            scene,
            out,
            steps,
            quiet,
            measure,
            checkpoint_every,
            resume,
            abort_at_step,
        } => {
            let sc = Scene::load(&scene)?;
            if measure && resume {
                anyhow::bail!(
                    "--measure with --resume: the in-memory measurement would miss the frames \
                     written before the checkpoint; measure a fresh run (drop --resume)"
                );
            }
            if checkpoint_every == Some(0) {
                anyhow::bail!("--checkpoint-every 0: give a positive number of steps");
            }
            for w in derived::timestep_warnings(&sc) {
                eprintln!("warning: {w}");
            }
            let opts = RunOptions {
                out: out.clone(),
                max_steps: steps,
                progress: !quiet,
                checkpoint_every,
                resume,
                abort_at_step,
            };
            let mut meas = RunMeasure::new(&sc, settings_for(&sc));
            let s = if measure {
                run_scene_with(&sc, &opts, &mut meas)?
            } else {
                run_scene(&sc, &opts)?
            };
            if measure {
                let rows = meas.finish();
                print!("{}", granflow::measure::pipeline::table(&rows));
                let json = serde_json::to_vec_pretty(&rows)?;
                granflow::dump::writer::write_atomic(&out.join("stops.json"), &json)?;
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
        }
        Cmd::Check { scene } => {
            let sc = Scene::load(&scene)?;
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
        }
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
        Cmd::Data { scene, out } => {
            let sc = Scene::load(&scene)?;
            write_data_file(&sc, &out)?;
            println!("wrote {}", out.display());
        }
    }
    Ok(())
}
