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
    /// Write the final state here (a LAMMPS data file of every atom, for a
    /// scene's `grains.state`) when the run completes.
    pub state_out: Option<PathBuf>,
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

/// What a run did (`summary.json`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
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
    /// Steps of this process on the team of threads' parallel paths (the
    /// rest on one thread: `engine::Stats::team_steps`); with `threads` > 1
    /// it says whether the run used them.
    pub team_steps: u64,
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
    let mut run = Run::open(scene, opts, observer)?;
    crate::engine::start_run(crate::host::busy_for(rayon::current_num_threads()));
    let started = Instant::now();
    let start_done = run.progress.done;
    let result = run.segments().and_then(|()| run.final_output());
    run.bar.finish_and_clear();
    run.close(result, started.elapsed().as_secs_f64(), start_done)
}

/// A native run in progress: the system, its monitor, the open outputs and
/// how far the protocol has come. Every output it writes goes through
/// `outs` (atomic files), so a kill leaves complete frames only.
struct Run<'a> {
    scene: &'a Scene,
    opts: &'a RunOptions,
    observer: &'a mut dyn FrameObserver,
    sys: System,
    monitor: Monitor,
    outs: Outputs,
    progress: checkpoint::Progress,
    hash: String,
    line: String,
    /// Steps this invocation may reach (`--steps` caps the scene's).
    total: u64,
    bar: indicatif::ProgressBar,
    in_loop: std::time::Duration,
    truncated: bool,
    /// The state at the last thermo output that passed every check.
    last_good: Option<Checkpoint>,
}

impl<'a> Run<'a> {
    /// Everything that can refuse the scene runs before the directory is
    /// made; then a fresh start or the checkpoint's state (`--resume`).
    fn open(
        scene: &'a Scene,
        opts: &'a RunOptions,
        observer: &'a mut dyn FrameObserver,
    ) -> Result<Self> {
        crate::scene::derived::check_memory(scene)?;
        let mut sys = System::new(scene)?;
        prepare_out(&opts.out)?;
        let mut monitor = Monitor::new(scene);
        let (progress, outs) = if opts.resume {
            resume(scene, opts, &mut sys, &mut monitor)?
        } else {
            fresh(scene, opts, &sys)?
        };
        let total = opts
            .max_steps
            .map_or(scene.total_steps(), |m| m.min(scene.total_steps()));
        let bar = progress_bar(opts.progress, total, progress.done);
        Ok(Run {
            scene,
            opts,
            observer,
            sys,
            monitor,
            outs,
            progress,
            hash: checkpoint::scene_hash(scene),
            line: String::new(),
            total,
            bar,
            in_loop: std::time::Duration::ZERO,
            truncated: false,
            last_good: None,
        })
    }

    /// The run's state as a checkpoint.
    fn snapshot(&self) -> Checkpoint {
        Checkpoint {
            format: checkpoint::FORMAT,
            scene: self.scene.name.clone(),
            scene_hash: self.hash.clone(),
            progress: self.progress.clone(),
            dumps: self.outs.dumps.offsets(),
            thermo_bytes: self.outs.thermo.len(),
            monitor_energy: self.monitor.energy,
            engine: self.sys.state(),
        }
    }

    /// The monitor's finding as the run's error.
    fn check(&self, p: Option<crate::monitor::Problem>) -> Result<()> {
        match p {
            Some(p) => Err(self.monitor.error(&self.sys, &p, "")),
            None => Ok(()),
        }
    }

    /// One thermo line at the current step.
    fn thermo(&mut self) -> Result<()> {
        self.line.clear();
        thermo_line(&self.sys, &mut self.line);
        self.outs.thermo.write_all(self.line.as_bytes())?;
        Ok(())
    }

    /// The protocol's segments from where the run stands, until the end or
    /// the step cap.
    fn segments(&mut self) -> Result<()> {
        let scene = self.scene;
        while self.progress.segment < scene.segments.len() {
            let k = self.progress.segment;
            let seg = &scene.segments[k];
            if self.progress.steps_in_segment > 0 && self.progress.steps_in_segment >= seg.steps {
                // resumed from a checkpoint at the end of this segment
                self.end_segment(k);
                continue;
            }
            if self.progress.done >= self.total {
                self.truncated = true;
                return Ok(());
            }
            if self.progress.steps_in_segment == 0 {
                self.begin_segment(k, seg)?;
            }
            let n =
                (seg.steps - self.progress.steps_in_segment).min(self.total - self.progress.done);
            let loop_start = Instant::now();
            for i in 0..n {
                self.step(k, seg, i + 1 == n)?;
            }
            self.in_loop += loop_start.elapsed();
            if self.progress.steps_in_segment < seg.steps {
                self.progress.records.push(self.done_segment(k));
                self.truncated = true;
                return Ok(());
            }
            self.end_segment(k);
        }
        Ok(())
    }

    fn done_segment(&self, k: usize) -> DoneSegment {
        DoneSegment {
            segment: k,
            start_step: self.progress.segment_start,
            end_step: self.sys.step,
        }
    }

    fn end_segment(&mut self, k: usize) {
        self.progress.records.push(self.done_segment(k));
        self.progress.segment += 1;
        self.progress.steps_in_segment = 0;
    }

    /// LAMMPS semantics: a setup force call at each segment start only
    /// (never when resuming inside a segment), then its first frame and, at
    /// the very start, the first thermo line.
    fn begin_segment(&mut self, k: usize, seg: &Segment) -> Result<()> {
        self.sys.setup(seg.delta);
        self.progress.segment_start = self.sys.step;
        self.check(self.monitor.scan(&self.sys))?;
        if seg.dumps_at(self.sys.step) && self.outs.dumps.last_step != Some(self.sys.step) {
            self.outs.dumps.frame(&self.sys)?;
            self.observer.frame(&self.sys, k);
        }
        if self.progress.done == 0 {
            self.thermo()?;
            self.outs.thermo.flush()?;
            let p = self.monitor.energy_check(&self.sys);
            self.check(p)?;
        }
        Ok(())
    }

    /// One step with its checks and outputs; `last` of this loop over the
    /// segment (a segment end, the step cap or a resume point follows).
    fn step(&mut self, k: usize, seg: &Segment, last: bool) -> Result<()> {
        if !last && self.quiet_after(seg, self.sys.step + 1) {
            // nothing reads the state after this step: the engine may begin
            // the next one in the same pass (System::fuse_next_drift)
            self.sys.fuse_next_drift();
        }
        self.sys.step();
        self.progress.done += 1;
        self.progress.steps_in_segment += 1;
        self.check(self.monitor.scan(&self.sys))?;
        let step = self.sys.step;
        let dump_step = seg.dumps_at(step);
        let thermo_step = step.is_multiple_of(seg.thermo_every);
        if dump_step || thermo_step {
            self.check(self.monitor.full_scan(&self.sys))?;
        }
        if dump_step {
            self.outs.dumps.frame(&self.sys)?;
            self.observer.frame(&self.sys, k);
        }
        if thermo_step {
            self.thermo()?;
            self.outs.thermo.flush()?;
            let p = self.monitor.energy_check(&self.sys);
            self.check(p)?;
            // the old copy goes first: one copy of the state at a time
            // (two were the 20k layer's peak memory, above LAMMPS':
            // docs/performance.md, "Peak memory: one copy of the last good state")
            self.last_good = None;
            self.last_good = Some(self.snapshot());
        }
        if self.checkpoint_at(step) {
            self.outs.dumps.sync()?;
            self.outs.thermo.sync()?;
            self.snapshot().save(&checkpoint::path_in(&self.opts.out))?;
        }
        if self.opts.abort_at_step == Some(step) {
            std::process::abort();
        }
        if self.progress.done.is_multiple_of(256) {
            self.bar.set_position(self.progress.done);
        }
        Ok(())
    }

    /// Whether nothing reads the system after step `step` of segment `seg`:
    /// no frame, thermo line, checkpoint or test abort there (the checks of
    /// [`Run::step`] read only the engine's per-step flags).
    fn quiet_after(&self, seg: &Segment, step: u64) -> bool {
        !(seg.dumps_at(step)
            || step.is_multiple_of(seg.thermo_every)
            || self.checkpoint_at(step)
            || self.opts.abort_at_step == Some(step))
    }

    /// Whether a checkpoint is written after step `step` (`--checkpoint-every`).
    fn checkpoint_at(&self, step: u64) -> bool {
        self.opts
            .checkpoint_every
            .is_some_and(|c| c > 0 && step.is_multiple_of(c))
    }

    /// The last state's checks, frame and thermo line, unless already written.
    fn final_output(&mut self) -> Result<()> {
        self.check(self.monitor.full_scan(&self.sys))?;
        if self.outs.dumps.last_step != Some(self.sys.step) {
            self.outs.dumps.frame(&self.sys)?;
        }
        let every = self.scene.segments.last().map_or(1, |s| s.thermo_every);
        if !self.sys.step.is_multiple_of(every) {
            self.thermo()?;
        }
        Ok(())
    }

    /// Close the outputs (kept also on failure), write protocol.json and,
    /// on success, summary.json; an unstable run's error says what was kept.
    fn close(self, result: Result<()>, wall_s: f64, start_done: u64) -> Result<RunSummary> {
        let frames = self.outs.dumps.frames;
        let last_frame = self.outs.dumps.last_step;
        self.outs.dumps.finish()?;
        self.outs.thermo.finish()?;
        write_protocol(self.scene, &self.progress, &self.opts.out)?;
        if let Err(Error::Unstable {
            file,
            step,
            message,
        }) = result
        {
            let kept = kept_after_failure(&self.opts.out, frames, last_frame, &self.last_good)?;
            return Err(Error::Unstable {
                file,
                step,
                message: format!("{message}{kept}"),
            });
        }
        result?;
        // A finished run needs no checkpoint; --resume then says it completed.
        let _ = std::fs::remove_file(checkpoint::path_in(&self.opts.out));
        let sys = &self.sys;
        if let Some(path) = &self.opts.state_out {
            crate::reference::datafile::write_state(self.scene, sys, path)?;
        }
        let stepped = self.progress.done - start_done;
        let summary = RunSummary {
            scene: self.scene.name.clone(),
            engine: "granflow-native".into(),
            steps: sys.step,
            time: sys.time(),
            grains: sys.grains.len(),
            wall_s,
            loop_s: self.in_loop.as_secs_f64(),
            steps_per_s: stepped as f64 / wall_s.max(1e-12),
            particle_steps_per_s: (stepped as f64 * sys.grains.len() as f64) / wall_s.max(1e-12),
            threads: rayon::current_num_threads(),
            frames,
            rebuilds: sys.stats.rebuilds,
            team_steps: sys.stats.team_steps,
            final_contacts: sys.contacts.touching(),
            final_pairs: sys.contacts.pairs().len(),
            truncated: self.truncated,
        };
        let mut json = serde_json::to_vec_pretty(&summary).expect("serializable");
        json.push(b'\n');
        write_atomic(&self.opts.out.join("summary.json"), &json)?;
        Ok(summary)
    }
}

/// The outputs and progress of a run resumed from its checkpoint.
fn resume(
    scene: &Scene,
    opts: &RunOptions,
    sys: &mut System,
    monitor: &mut Monitor,
) -> Result<(checkpoint::Progress, Outputs)> {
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
            .in_background(background()),
        thermo: AtomicFile::resume(&opts.out.join("thermo.txt"), cp.thermo_bytes)?,
    };
    Ok((cp.progress, outs))
}

/// The outputs and progress of a fresh run (a checkpoint left by an earlier
/// run in the directory is stale and removed).
fn fresh(
    scene: &Scene,
    opts: &RunOptions,
    sys: &System,
) -> Result<(checkpoint::Progress, Outputs)> {
    for stale in [checkpoint::CHECKPOINT_FILE, checkpoint::LAST_GOOD_FILE] {
        let _ = std::fs::remove_file(opts.out.join(stale));
    }
    let mut outs = Outputs {
        dumps: if opts.no_dumps {
            DumpWriter::disabled(scene.domain)
        } else {
            DumpWriter::create(&opts.out, scene.domain, scene.dump_contacts)?
                .with_contact_values(scene.contact_values)
                .in_background(background())
        },
        thermo: AtomicFile::create(&opts.out.join("thermo.txt"))?,
    };
    let mut head = thermo_header(sys);
    head.push('\n');
    outs.thermo.write_all(head.as_bytes())?;
    let progress = checkpoint::Progress {
        segment: 0,
        steps_in_segment: 0,
        segment_start: 0,
        done: 0,
        records: Vec::new(),
    };
    Ok((progress, outs))
}

/// With a second core, the frames of a system that steps on one thread are
/// written while it steps on (DumpWriter).
fn background() -> bool {
    rayon::current_num_threads() > 1
}

fn progress_bar(show: bool, total: u64, done: u64) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(total);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} steps ({per_sec}, ETA {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    b.set_position(done);
    b
}

/// protocol.json: each finished (or cut) segment with its steps.
fn write_protocol(scene: &Scene, progress: &checkpoint::Progress, out: &Path) -> Result<()> {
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
    write_atomic(&out.join("protocol.json"), &protocol)
}

/// What an unstable run left: its complete frames, thermo.txt, and the last
/// state that passed every check (saved as the last-good checkpoint).
fn kept_after_failure(
    out: &Path,
    frames: u64,
    last_frame: Option<u64>,
    last_good: &Option<Checkpoint>,
) -> Result<String> {
    let mut kept = format!(
        "Kept in {}: dumps with {frames} complete frames{} and thermo.txt up to the failure.",
        out.display(),
        last_frame.map_or(String::new(), |s| format!(" (last at step {s})"))
    );
    if let Some(cp) = last_good {
        let path = out.join(checkpoint::LAST_GOOD_FILE);
        cp.save(&path)?;
        let _ = write!(
            kept,
            " The last state that passed every check (step {}) is in {}.",
            cp.engine.step,
            path.display()
        );
    }
    Ok(kept)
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
/// `frames.idx.partial`, `thermo.txt.partial` to its last whole line, write
/// `salvage.json` and rename them into place, the index last: a salvage
/// killed halfway still shows as an interrupted run, and running it again
/// completes it. Refused when the directory holds a checkpoint (resume it
/// instead) or no interrupted run.
pub fn salvage(dir: &Path) -> Result<Salvage> {
    let cp = checkpoint::path_in(dir);
    if cp.exists() {
        return Err(refuse(
            cp,
            "the run has a checkpoint: continue it with `granflow run SCENE --out DIR --resume` \
             (or delete checkpoint.json to salvage the frames instead)",
        ));
    }
    let part = |name: &str| partial(dir, name);
    let idx_path = part("frames.idx");
    let index = std::fs::read_to_string(&idx_path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => refuse(
            idx_path.clone(),
            "no interrupted run here (no frames.idx.partial): nothing to salvage",
        ),
        _ => Error::io(&idx_path, e),
    })?;
    let (rows, index_keep) = whole_index_rows(&index);
    let (last_step, g_end, c_end) = match rows.last() {
        Some(&(s, g, c)) => (Some(s), g, c),
        None => (None, 0, 0),
    };
    let grains_bytes_cut = cut_partial(dir, "grains.dump", g_end)?;
    cut_partial(dir, "contacts.dump", c_end)?;
    cut_partial(dir, "frames.idx", index_keep as u64)?;
    let thermo = part("thermo.txt");
    let mut thermo_bytes_cut = 0;
    if thermo.exists() {
        let t = std::fs::read(&thermo).map_err(|e| Error::io(&thermo, e))?;
        let keep = t.iter().rposition(|&b| b == b'\n').map_or(0, |k| k + 1);
        thermo_bytes_cut = cut_partial(dir, "thermo.txt", keep as u64)?;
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
    // the index moves last: while frames.idx.partial is there, salvage has
    // not finished, and running it again completes it (every cut above is
    // to the same length again; a file already moved is skipped)
    for name in ["grains.dump", "contacts.dump", "thermo.txt", "frames.idx"] {
        let p = part(name);
        if p.exists() {
            std::fs::rename(&p, dir.join(name)).map_err(|e| Error::io(&p, e))?;
        }
    }
    Ok(report)
}

/// A salvage refused, naming `file`.
fn refuse(file: PathBuf, message: &str) -> Error {
    Error::Checkpoint {
        file,
        message: message.into(),
    }
}

/// `DIR/NAME.partial`, a file an unfinished run writes.
fn partial(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.partial"))
}

/// The rows (step, grain-dump end, contact-dump end) of a frame index
/// that may end in a torn line: the whole, parsable lines up to the first
/// that is not, and the bytes they take.
fn whole_index_rows(index: &str) -> (Vec<(u64, u64, u64)>, usize) {
    let mut rows: Vec<(u64, u64, u64)> = Vec::new();
    let mut keep = 0usize;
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
        keep += line.len();
    }
    (rows, keep)
}

/// Cut `DIR/NAME.partial` to `len` bytes (synced); returns the bytes cut.
/// A file shorter than `len` was changed after the run: refused. Absent,
/// it is a file a salvage killed halfway has moved already (its cut was
/// done before any move), or a contact dump the run did not write: 0.
fn cut_partial(dir: &Path, name: &str, len: u64) -> Result<u64> {
    let p = partial(dir, name);
    if !p.exists() && (name != "grains.dump" || dir.join(name).exists()) {
        return Ok(0);
    }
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
}
