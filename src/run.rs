//! Executes a scene's protocol with the native engine and writes a run
//! directory: `grains.dump`, `contacts.dump`, `thermo.txt`, `protocol.json`,
//! `summary.json`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::dump::writer::{write_atomic, AtomicFile};
use crate::dump::DumpWriter;
use crate::engine::{Group, System};
use crate::error::{Error, Result};
use crate::scene::{Scene, Segment};

/// Options of a native run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Output directory (created).
    pub out: PathBuf,
    /// Stop after this many protocol steps (a quick look); output stays complete.
    pub max_steps: Option<u64>,
    /// Show a progress bar on stderr (when it is a terminal).
    pub progress: bool,
    /// Write grains.dump / contacts.dump (false: frames go to the observer only).
    pub write_dumps: bool,
}

/// One protocol segment as executed, for `protocol.json` (the measurement
/// pipeline selects frames by these step ranges).
#[derive(Debug, Clone, serde::Serialize)]
pub struct SegmentRecord {
    /// The scene segment.
    #[serde(flatten)]
    pub segment: Segment,
    /// First step (the setup step).
    pub start_step: u64,
    /// Last step reached.
    pub end_step: u64,
}

/// What a run did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunSummary {
    /// Scene name.
    pub scene: String,
    /// Engine identifier.
    pub engine: String,
    /// Steps integrated.
    pub steps: u64,
    /// Simulated time.
    pub time: f64,
    /// Grains including plate grains.
    pub grains: usize,
    /// Wall-clock seconds of the integration loop.
    pub wall_s: f64,
    /// Steps per second.
    pub steps_per_s: f64,
    /// Grain-steps per second.
    pub particle_steps_per_s: f64,
    /// Rayon threads.
    pub threads: usize,
    /// Dump frames written.
    pub frames: u64,
    /// Neighbour-list builds.
    pub rebuilds: u64,
    /// Touching contacts at the end.
    pub final_contacts: usize,
    /// Candidate (neighbour-list) pairs at the end.
    pub final_pairs: usize,
    /// The run stopped early because of `--steps`.
    pub truncated: bool,
}

/// Thermo columns (also the header of `thermo.txt`).
fn thermo_header(sys: &System) -> String {
    let mut h = String::from("step time ke contacts");
    for p in &sys.plates {
        let n = &p.spec.name;
        let _ = write!(h, " {n}_x {n}_y {n}_vx {n}_vy {n}_fx {n}_fy");
    }
    h
}

fn thermo_line(sys: &System, out: &mut String) {
    let _ = write!(
        out,
        "{} {:?} {:?} {}",
        sys.step,
        sys.time(),
        sys.kinetic_energy(),
        sys.contacts.touching()
    );
    for p in &sys.plates {
        let g = &sys.grains;
        let n = p.range.len() as f64;
        let mean_x: f64 = p.range.clone().map(|i| g.x[i].x).sum::<f64>() / n;
        let mean_y: f64 = p.range.clone().map(|i| g.x[i].y).sum::<f64>() / n;
        let fx: f64 = p.range.clone().map(|i| g.f[i].x).sum();
        let fy: f64 = p.range.clone().map(|i| g.f[i].y).sum();
        let v = p.velocity(g);
        let _ = write!(
            out,
            " {mean_x:?} {mean_y:?} {:?} {:?} {fx:?} {fy:?}",
            v.x, v.y
        );
    }
    out.push('\n');
}

/// Check the state for blow-ups: non-finite values, grains outside a bounded y.
pub fn check_state(sys: &System, scene: &Scene) -> Result<()> {
    let g = &sys.grains;
    let d = &scene.domain;
    for i in 0..g.len() {
        let finite = g.x[i].iter().all(|v| v.is_finite())
            && g.v[i].iter().all(|v| v.is_finite())
            && g.omega[i].is_finite();
        if !finite {
            return Err(unstable(
                scene,
                sys,
                i,
                "a non-finite position or velocity (NaN/Inf)",
            ));
        }
        if !d.periodic_y && (g.x[i].y < d.ylo || g.x[i].y > d.yhi) {
            return Err(unstable(
                scene,
                sys,
                i,
                &format!("the grain left the box through y (y = {:.6})", g.x[i].y),
            ));
        }
    }
    Ok(())
}

fn unstable(scene: &Scene, sys: &System, i: usize, what: &str) -> Error {
    let kind = match sys.grains.group[i] {
        Group::Free => "free grain".to_string(),
        Group::Plate(p) => format!("grain of plate {:?}", scene.plates[p as usize].name),
    };
    Error::SceneInvalid {
        file: scene.source.clone(),
        field: "dt".into(),
        message: format!(
            "unstable at step {}: {kind} id {} has {what}; likely causes: dt too large for the \
             contact stiffness (see `granflow check`), an initial overlap, or a plate force \
             without a counter-force. The frames written so far are kept.",
            sys.step,
            i + 1
        ),
    }
}

/// Receives every dumped frame of a native run in memory (the measurement
/// pipeline's in-memory path; it sees exactly the frames the dumps hold).
pub trait FrameObserver {
    /// Called after each dump frame; `segment` indexes `scene.segments`.
    fn frame(&mut self, sys: &System, segment: usize);
}

/// No observer.
impl FrameObserver for () {
    fn frame(&mut self, _: &System, _: usize) {}
}

/// Run a scene's protocol natively and write the run directory.
pub fn run_scene(scene: &Scene, opts: &RunOptions) -> Result<RunSummary> {
    run_scene_with(scene, opts, &mut ())
}

/// [`run_scene`] with an observer of the dumped frames.
pub fn run_scene_with(
    scene: &Scene,
    opts: &RunOptions,
    observer: &mut dyn FrameObserver,
) -> Result<RunSummary> {
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    let mut sys = System::new(scene)?;
    let mut dumps = if opts.write_dumps {
        DumpWriter::create(&opts.out, scene.domain, scene.dump_contacts)?
            .with_contact_values(scene.contact_values)
    } else {
        DumpWriter::disabled(scene.domain)
    };
    let mut thermo = AtomicFile::create(&opts.out.join("thermo.txt"))?;
    let mut line = thermo_header(&sys);
    line.push('\n');
    thermo.write_all(line.as_bytes())?;

    let total = opts
        .max_steps
        .map_or(scene.total_steps(), |m| m.min(scene.total_steps()));
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(total);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} steps ({per_sec}, ETA {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };

    let mut records = Vec::new();
    let started = Instant::now();
    let mut done: u64 = 0;
    let mut truncated = false;
    let result = (|| -> Result<()> {
        for (seg_index, seg) in scene.segments.iter().enumerate() {
            if done >= total {
                truncated = true;
                break;
            }
            sys.setup(seg.delta);
            let start_step = sys.step;
            if seg.dumps_at(sys.step) && dumps.last_step != Some(sys.step) {
                dumps.frame(&sys)?;
                observer.frame(&sys, seg_index);
            }
            if done == 0 {
                line.clear();
                thermo_line(&sys, &mut line);
                thermo.write_all(line.as_bytes())?;
            }
            let n = seg.steps.min(total - done);
            for _ in 0..n {
                sys.step();
                done += 1;
                if seg.dumps_at(sys.step) {
                    check_state(&sys, scene)?;
                    dumps.frame(&sys)?;
                    observer.frame(&sys, seg_index);
                }
                if sys.step % seg.thermo_every == 0 {
                    check_state(&sys, scene)?;
                    line.clear();
                    thermo_line(&sys, &mut line);
                    thermo.write_all(line.as_bytes())?;
                }
                if done % 256 == 0 {
                    bar.set_position(done);
                }
            }
            records.push(SegmentRecord {
                segment: seg.clone(),
                start_step,
                end_step: sys.step,
            });
            if n < seg.steps {
                truncated = true;
                break;
            }
        }
        check_state(&sys, scene)?;
        if dumps.last_step != Some(sys.step) {
            dumps.frame(&sys)?;
        }
        if sys.step % scene.segments.last().map_or(1, |s| s.thermo_every) != 0 {
            line.clear();
            thermo_line(&sys, &mut line);
            thermo.write_all(line.as_bytes())?;
        }
        Ok(())
    })();
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    // Keep what was written, also on failure.
    let frames = dumps.frames;
    dumps.finish()?;
    thermo.finish()?;
    let protocol = serde_json::to_vec_pretty(&records).expect("serializable");
    write_atomic(&opts.out.join("protocol.json"), &protocol)?;
    result?;
    let steps = sys.step;
    let summary = RunSummary {
        scene: scene.name.clone(),
        engine: "granflow-native".into(),
        steps,
        time: sys.time(),
        grains: sys.grains.len(),
        wall_s,
        steps_per_s: steps as f64 / wall_s.max(1e-12),
        particle_steps_per_s: (steps as f64 * sys.grains.len() as f64) / wall_s.max(1e-12),
        threads: rayon::current_num_threads(),
        frames,
        rebuilds: sys.stats.rebuilds,
        final_contacts: sys.contacts.touching(),
        final_pairs: sys.contacts.pairs.len(),
        truncated,
    };
    let mut json = serde_json::to_vec_pretty(&summary).expect("serializable");
    json.push(b'\n');
    write_atomic(&opts.out.join("summary.json"), &json)?;
    Ok(summary)
}

/// Write the initial state of a scene as a LAMMPS data file (`atom_style
/// sphere`: id type diameter density x y z, then velocities and spins). The
/// densities reproduce the native masses under LAMMPS' sphere convention
/// ρ·4π/3 r³ wherever a double allows it; the decks of
/// [`crate::reference`] add `set atom ID mass` for the others.
pub fn write_data_file(scene: &Scene, path: &Path) -> Result<()> {
    let sys = System::new(scene)?;
    let text =
        crate::reference::lammps::data_file(scene, &sys, &scene.source.display().to_string());
    write_atomic(path, text.as_bytes())
}
