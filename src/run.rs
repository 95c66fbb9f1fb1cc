//! Executes a scene's protocol with the native engine and writes a run
//! directory: `grains.dump`, `contacts.dump`, `thermo.txt`, `protocol.json`,
//! `summary.json`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::checkpoint::{self, Checkpoint, DoneSegment};
use crate::dump::writer::{write_atomic, AtomicFile};
use crate::dump::DumpWriter;
use crate::engine::System;
use crate::error::{Error, Result};
use crate::monitor::Monitor;
use crate::scene::{Scene, Segment};

/// Options of a native run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Output directory (created; its parent must exist).
    pub out: PathBuf,
    /// Stop after this many protocol steps (a quick look); output stays complete.
    pub max_steps: Option<u64>,
    /// Show a progress bar on stderr (when it is a terminal).
    pub progress: bool,
    /// Write `checkpoint.json` every this many steps (global steps that are
    /// multiples of it).
    pub checkpoint_every: Option<u64>,
    /// Continue from the checkpoint in `out`.
    pub resume: bool,
    /// Test hook: abort the process (as a crash or SIGKILL would) right after
    /// this step's outputs and checkpoint.
    pub abort_at_step: Option<u64>,
    /// Do not write grains.dump / contacts.dump (frames go to the observer
    /// only: runs measured in memory).
    pub no_dumps: bool,
}

impl RunOptions {
    /// Defaults (no progress bar, no checkpoints) writing to `out`.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            ..Self::default()
        }
    }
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
    /// Wall-clock seconds of the whole run: setup, steps and output.
    pub wall_s: f64,
    /// Wall-clock seconds of the steps alone, with the output they write:
    /// each segment's setup (neighbour build, the setup force call and the
    /// first frame) excluded, as from LAMMPS' `Loop time`, which starts after
    /// `integrate->setup` (run.cpp). The bench compares this with it.
    pub loop_s: f64,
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

/// Check the state for blow-ups (non-finite values, grains outside a
/// bounded y, overlaps beyond [`crate::monitor::OVERLAP_LIMIT`]).
pub fn check_state(sys: &System, scene: &Scene) -> Result<()> {
    let m = Monitor::new(scene);
    match m.full_scan(sys) {
        None => Ok(()),
        Some(p) => Err(m.error(sys, &p, "")),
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

/// Prepare the output directory: created with its missing parents (the
/// README's `--out out/couette` relies on it), refused with a hint when it
/// names a file or cannot be created or written. Nothing in it is touched.
fn prepare_out(out: &Path) -> Result<()> {
    let hint = |message: String| Error::io(out, std::io::Error::other(message));
    if out.exists() && !out.is_dir() {
        return Err(hint(
            "exists and is not a directory; hint: give --out a directory path".into(),
        ));
    }
    std::fs::create_dir_all(out).map_err(|e| {
        hint(format!(
            "cannot create the output directory ({e}); hint: check the --out path: a parent \
             may be a file or not writable"
        ))
    })?;
    let probe = out.join(".granflow-write-probe.partial");
    std::fs::write(&probe, b"").map_err(|e| {
        hint(format!(
            "cannot write in the output directory ({e}); hint: choose a writable --out"
        ))
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Refuse a fresh run into a directory holding an interrupted run (a
/// checkpoint or `.partial` outputs): starting would delete what `--resume`
/// or `salvage` can still continue or keep. The CLI asks this unless
/// `--force`; [`run_scene`] itself overwrites (the validation suite reruns
/// killed runs afresh).
pub fn refuse_interrupted(out: &Path) -> Result<()> {
    let checkpoint = checkpoint::path_in(out);
    let partial = ["grains.dump", "contacts.dump", "frames.idx", "thermo.txt"]
        .iter()
        .map(|n| out.join(format!("{n}.partial")))
        .find(|p| p.exists());
    let (file, how) = if checkpoint.exists() {
        (
            checkpoint,
            "continue it with `granflow run SCENE --out DIR --resume`",
        )
    } else if let Some(p) = partial {
        (p, "keep its complete frames with `granflow salvage DIR`")
    } else {
        return Ok(());
    };
    Err(Error::Checkpoint {
        file,
        message: format!(
            "{} holds an interrupted run; {how}, or pass --force to overwrite it",
            out.display()
        ),
    })
}

/// The open output files of a run.
struct Outputs {
    dumps: DumpWriter,
    thermo: AtomicFile,
}

/// [`run_scene`] with an observer of the dumped frames.
pub fn run_scene_with(
    scene: &Scene,
    opts: &RunOptions,
    observer: &mut dyn FrameObserver,
) -> Result<RunSummary> {
    // everything that can refuse the scene runs before the directory is made
    crate::scene::derived::check_memory(scene)?;
    let mut sys = System::new(scene)?;
    prepare_out(&opts.out)?;
    let mut monitor = Monitor::new(scene);
    let hash = checkpoint::scene_hash(scene);
    // with a second core, the frames of a system that steps on one thread
    // are written while it steps on (DumpWriter)
    let background = rayon::current_num_threads() > 1;
    let (mut progress, mut outs) = if opts.resume {
        let cp = Checkpoint::load(&opts.out, scene)?;
        sys.restore(&cp.engine)
            .map_err(|message| Error::Checkpoint {
                file: checkpoint::path_in(&opts.out),
                message,
            })?;
        monitor.energy = cp.monitor_energy;
        let outs = Outputs {
            dumps: DumpWriter::resume(&opts.out, scene.domain, &cp.dumps)?
                .with_contact_values(scene.contact_values)
                .in_background(background),
            thermo: AtomicFile::resume(&opts.out.join("thermo.txt"), cp.thermo_bytes)?,
        };
        (cp.progress, outs)
    } else {
        // a fresh run: a checkpoint left by an earlier run here is stale
        for stale in [checkpoint::CHECKPOINT_FILE, checkpoint::LAST_GOOD_FILE] {
            let _ = std::fs::remove_file(opts.out.join(stale));
        }
        let mut outs = Outputs {
            dumps: if opts.no_dumps {
                DumpWriter::disabled(scene.domain)
            } else {
                DumpWriter::create(&opts.out, scene.domain, scene.dump_contacts)?
                    .with_contact_values(scene.contact_values)
                    .in_background(background)
            },
            thermo: AtomicFile::create(&opts.out.join("thermo.txt"))?,
        };
        let mut head = thermo_header(&sys);
        head.push('\n');
        outs.thermo.write_all(head.as_bytes())?;
        let progress = checkpoint::Progress {
            segment: 0,
            steps_in_segment: 0,
            segment_start: 0,
            done: 0,
            records: Vec::new(),
        };
        (progress, outs)
    };
    let mut line = String::new();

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
        b.set_position(progress.done);
        b
    } else {
        indicatif::ProgressBar::hidden()
    };

    let started = Instant::now();
    let mut in_loop = std::time::Duration::ZERO;
    let start_done = progress.done;
    let mut truncated = false;
    // The state at the last thermo output that passed every check.
    let mut last_good: Option<Checkpoint> = None;
    let snapshot = |sys: &System,
                    progress: &checkpoint::Progress,
                    outs: &Outputs,
                    monitor: &Monitor|
     -> Checkpoint {
        Checkpoint {
            format: checkpoint::FORMAT,
            scene: scene.name.clone(),
            scene_hash: hash.clone(),
            progress: progress.clone(),
            dumps: outs.dumps.offsets(),
            thermo_bytes: outs.thermo.len(),
            monitor_energy: monitor.energy,
            engine: sys.state(),
        }
    };
    let result = (|| -> Result<()> {
        while progress.segment < scene.segments.len() {
            let seg_index = progress.segment;
            let seg = &scene.segments[seg_index];
            if progress.steps_in_segment > 0 && progress.steps_in_segment >= seg.steps {
                // resumed from a checkpoint at the end of this segment
                progress.records.push(DoneSegment {
                    segment: seg_index,
                    start_step: progress.segment_start,
                    end_step: sys.step,
                });
                progress.segment += 1;
                progress.steps_in_segment = 0;
                continue;
            }
            if progress.done >= total {
                truncated = true;
                break;
            }
            if progress.steps_in_segment == 0 {
                // LAMMPS semantics: a setup force call at each segment start
                // only (never when resuming inside a segment).
                sys.setup(seg.delta);
                progress.segment_start = sys.step;
                if let Some(p) = monitor.scan(&sys) {
                    return Err(monitor.error(&sys, &p, ""));
                }
                if seg.dumps_at(sys.step) && outs.dumps.last_step != Some(sys.step) {
                    outs.dumps.frame(&sys)?;
                    observer.frame(&sys, seg_index);
                }
                if progress.done == 0 {
                    line.clear();
                    thermo_line(&sys, &mut line);
                    outs.thermo.write_all(line.as_bytes())?;
                    outs.thermo.flush()?;
                    if let Some(p) = monitor.energy_check(&sys) {
                        return Err(monitor.error(&sys, &p, ""));
                    }
                }
            }
            let n = (seg.steps - progress.steps_in_segment).min(total - progress.done);
            let loop_start = Instant::now();
            for _ in 0..n {
                sys.step();
                progress.done += 1;
                progress.steps_in_segment += 1;
                if let Some(p) = monitor.scan(&sys) {
                    return Err(monitor.error(&sys, &p, ""));
                }
                let mut thermo_step = false;
                let dump_step = seg.dumps_at(sys.step);
                let output_step = dump_step || sys.step % seg.thermo_every == 0;
                if output_step {
                    if let Some(p) = monitor.full_scan(&sys) {
                        return Err(monitor.error(&sys, &p, ""));
                    }
                }
                if dump_step {
                    outs.dumps.frame(&sys)?;
                    observer.frame(&sys, seg_index);
                }
                if sys.step % seg.thermo_every == 0 {
                    line.clear();
                    thermo_line(&sys, &mut line);
                    outs.thermo.write_all(line.as_bytes())?;
                    outs.thermo.flush()?;
                    if let Some(p) = monitor.energy_check(&sys) {
                        return Err(monitor.error(&sys, &p, ""));
                    }
                    thermo_step = true;
                }
                if thermo_step {
                    last_good = Some(snapshot(&sys, &progress, &outs, &monitor));
                }
                if opts
                    .checkpoint_every
                    .is_some_and(|c| c > 0 && sys.step % c == 0)
                {
                    outs.dumps.sync()?;
                    outs.thermo.sync()?;
                    snapshot(&sys, &progress, &outs, &monitor)
                        .save(&checkpoint::path_in(&opts.out))?;
                }
                if opts.abort_at_step == Some(sys.step) {
                    std::process::abort();
                }
                if progress.done % 256 == 0 {
                    bar.set_position(progress.done);
                }
            }
            in_loop += loop_start.elapsed();
            if progress.steps_in_segment < seg.steps {
                progress.records.push(DoneSegment {
                    segment: seg_index,
                    start_step: progress.segment_start,
                    end_step: sys.step,
                });
                truncated = true;
                break;
            }
            progress.records.push(DoneSegment {
                segment: seg_index,
                start_step: progress.segment_start,
                end_step: sys.step,
            });
            progress.segment += 1;
            progress.steps_in_segment = 0;
        }
        if let Some(p) = monitor.full_scan(&sys) {
            return Err(monitor.error(&sys, &p, ""));
        }
        if outs.dumps.last_step != Some(sys.step) {
            outs.dumps.frame(&sys)?;
        }
        if sys.step % scene.segments.last().map_or(1, |s| s.thermo_every) != 0 {
            line.clear();
            thermo_line(&sys, &mut line);
            outs.thermo.write_all(line.as_bytes())?;
        }
        Ok(())
    })();
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    // Keep what was written, also on failure.
    let frames = outs.dumps.frames;
    let last_frame = outs.dumps.last_step;
    outs.dumps.finish()?;
    outs.thermo.finish()?;
    let records: Vec<SegmentRecord> = progress
        .records
        .iter()
        .map(|r| SegmentRecord {
            segment: scene.segments[r.segment].clone(),
            start_step: r.start_step,
            end_step: r.end_step,
        })
        .collect();
    let protocol = serde_json::to_vec_pretty(&records).expect("serializable");
    write_atomic(&opts.out.join("protocol.json"), &protocol)?;
    if let Err(Error::Unstable {
        file,
        step,
        message,
    }) = result
    {
        let mut kept = format!(
            "Kept in {}: dumps with {frames} complete frames{} and thermo.txt up to the failure.",
            opts.out.display(),
            last_frame.map_or(String::new(), |s| format!(" (last at step {s})"))
        );
        if let Some(cp) = &last_good {
            let path = opts.out.join(checkpoint::LAST_GOOD_FILE);
            cp.save(&path)?;
            let _ = write!(
                kept,
                " The last state that passed every check (step {}) is in {}.",
                cp.engine.step,
                path.display()
            );
        }
        return Err(Error::Unstable {
            file,
            step,
            message: format!("{message}{kept}"),
        });
    }
    result?;
    // A finished run needs no checkpoint; --resume then says it completed.
    let _ = std::fs::remove_file(checkpoint::path_in(&opts.out));
    let steps = sys.step;
    let stepped = progress.done - start_done;
    let summary = RunSummary {
        scene: scene.name.clone(),
        engine: "granflow-native".into(),
        steps,
        time: sys.time(),
        grains: sys.grains.len(),
        wall_s,
        loop_s: in_loop.as_secs_f64(),
        steps_per_s: stepped as f64 / wall_s.max(1e-12),
        particle_steps_per_s: (stepped as f64 * sys.grains.len() as f64) / wall_s.max(1e-12),
        threads: rayon::current_num_threads(),
        frames,
        rebuilds: sys.stats.rebuilds,
        final_contacts: sys.contacts.touching(),
        final_pairs: sys.contacts.pairs().len(),
        truncated,
    };
    let mut json = serde_json::to_vec_pretty(&summary).expect("serializable");
    json.push(b'\n');
    write_atomic(&opts.out.join("summary.json"), &json)?;
    Ok(summary)
}

pub use crate::reference::datafile::write_data_file;

/// What [`salvage`] kept of a killed run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Salvage {
    /// Complete frames kept in the dumps.
    pub frames: u64,
    /// Step of the last kept frame.
    pub last_frame_step: Option<u64>,
    /// Bytes cut from the end of `grains.dump` (a frame torn by the kill).
    pub grains_bytes_cut: u64,
    /// Bytes cut from the end of `thermo.txt` (a torn line).
    pub thermo_bytes_cut: u64,
}

/// Keep what a killed run (no checkpoint) wrote: cut `grains.dump.partial`
/// and `contacts.dump.partial` to the last frame named in
/// `frames.idx.partial`, `thermo.txt.partial` to its last whole line, rename
/// them into place and write `salvage.json`. Refused when the directory
/// holds a checkpoint (resume it instead) or no interrupted run.
pub fn salvage(dir: &Path) -> Result<Salvage> {
    let cp = checkpoint::path_in(dir);
    let refuse = |file: PathBuf, message: &str| Error::Checkpoint {
        file,
        message: message.into(),
    };
    if cp.exists() {
        return Err(refuse(
            cp,
            "the run has a checkpoint: continue it with `granflow run SCENE --out DIR --resume` \
             (or delete checkpoint.json to salvage the frames instead)",
        ));
    }
    let part = |name: &str| dir.join(format!("{name}.partial"));
    let idx_path = part("frames.idx");
    let index = std::fs::read_to_string(&idx_path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => refuse(
            idx_path.clone(),
            "no interrupted run here (no frames.idx.partial): nothing to salvage",
        ),
        _ => Error::io(&idx_path, e),
    })?;
    // the index itself may end in a torn line: keep whole, parsable lines
    let mut rows: Vec<(u64, u64, u64)> = Vec::new();
    let mut index_keep = 0usize;
    for line in index.split_inclusive('\n') {
        if !line.ends_with('\n') {
            break;
        }
        if !line.starts_with('#') {
            let v: Vec<u64> = line
                .split_whitespace()
                .filter_map(|t| t.parse().ok())
                .collect();
            if v.len() != 3 {
                break;
            }
            rows.push((v[0], v[1], v[2]));
        }
        index_keep += line.len();
    }
    let (last_step, g_end, c_end) = match rows.last() {
        Some(&(s, g, c)) => (Some(s), g, c),
        None => (None, 0, 0),
    };
    let cut = |name: &str, len: u64| -> Result<u64> {
        let p = part(name);
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(&p)
            .map_err(|e| Error::io(&p, e))?;
        let have = f.metadata().map_err(|e| Error::io(&p, e))?.len();
        if have < len {
            return Err(refuse(
                p,
                "is shorter than its frame index says; the directory was changed after the run",
            ));
        }
        f.set_len(len).map_err(|e| Error::io(&p, e))?;
        f.sync_all().map_err(|e| Error::io(&p, e))?;
        Ok(have - len)
    };
    let grains_bytes_cut = cut("grains.dump", g_end)?;
    if part("contacts.dump").exists() {
        cut("contacts.dump", c_end)?;
    }
    cut("frames.idx", index_keep as u64)?;
    let thermo = part("thermo.txt");
    let mut thermo_bytes_cut = 0;
    if thermo.exists() {
        let t = std::fs::read(&thermo).map_err(|e| Error::io(&thermo, e))?;
        let keep = t.iter().rposition(|&b| b == b'\n').map_or(0, |k| k + 1);
        thermo_bytes_cut = cut("thermo.txt", keep as u64)?;
    }
    for name in ["grains.dump", "contacts.dump", "frames.idx", "thermo.txt"] {
        let p = part(name);
        if p.exists() {
            std::fs::rename(&p, dir.join(name)).map_err(|e| Error::io(&p, e))?;
        }
    }
    // a checkpoint that the kill interrupted while it was being written is
    // incomplete by construction (it would have been renamed into place)
    for name in [checkpoint::CHECKPOINT_FILE, checkpoint::LAST_GOOD_FILE] {
        let p = part(name);
        if p.exists() {
            std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
        }
    }
    let report = Salvage {
        frames: rows.len() as u64,
        last_frame_step: last_step,
        grains_bytes_cut,
        thermo_bytes_cut,
    };
    let mut json = serde_json::to_vec_pretty(&report).expect("serializable");
    json.push(b'\n');
    write_atomic(&dir.join("salvage.json"), &json)?;
    Ok(report)
}
