//! Reference decks: a [`Scene`] written as a LAMMPS or LIGGGHTS input deck
//! plus a data file that start from exactly the native initial state, and a
//! runner for the reference binaries.
//!
//! - [`lammps`]: `gran/hooke/history` decks (docs/reference.md).
//! - [`liggghts`]: LIGGGHTS 3.8 `gran model hooke tangential history` decks.
//! - [`datafile`]: the LAMMPS data file of a scene's initial state, both ways.
//! - [`runner`]: runs `lmp` / `liggghts`, streams progress, surfaces `ERROR` lines.
//! - [`stage`]: a `deck --run` made beside the directory's previous output,
//!   which it replaces only once it passed its checks.
//!
//! The output cadence is computed once here ([`output_plan`]) from the same
//! rules as [`crate::run::run_scene`], so both engines write frames at the
//! same global steps.

pub mod check;
pub mod datafile;
pub mod inputs;
pub mod lammps;
pub mod liggghts;
pub mod runner;
pub mod stage;

use std::path::{Path, PathBuf};

use crate::dump::writer::write_atomic;
use crate::error::{Error, Result};
use crate::scene::{on_schedule, Scene, SegmentKind};

pub use lammps::{Columns, DeckOptions, PlateForces};
pub use runner::{run_deck, RunReport};

/// Name of the input deck inside a deck directory.
pub const DECK_FILE: &str = "in.deck";
/// Name of the data file inside a deck directory.
pub const DATA_FILE: &str = "data.grains";
pub use crate::dump::{
    binary_grain_dump, grain_dump_files, remove_dumps, CONTACT_DUMP, GRAIN_DUMP,
};

/// A reference engine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Engine {
    /// LAMMPS (`lmp`), `pair_style gran/hooke/history`.
    Lammps,
    /// LIGGGHTS 3.8 (`liggghts`), `pair_style gran model hooke tangential history`.
    Liggghts,
}

impl Engine {
    /// Binary name on PATH.
    pub fn binary(self) -> &'static str {
        match self {
            Engine::Lammps => "lmp",
            Engine::Liggghts => "liggghts",
        }
    }

    /// Identifier used in file headers and messages.
    pub fn name(self) -> &'static str {
        match self {
            Engine::Lammps => "lammps",
            Engine::Liggghts => "liggghts",
        }
    }

    /// Parse `lammps` / `liggghts`.
    pub fn parse(s: &str) -> Option<Engine> {
        match s {
            "lammps" | "lmp" => Some(Engine::Lammps),
            "liggghts" => Some(Engine::Liggghts),
            _ => None,
        }
    }
}

/// When one protocol segment writes dump frames (global step numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SegmentOutput {
    /// Global step at the start of the segment (its setup call).
    pub start: u64,
    /// Global step at its end.
    pub end: u64,
    /// A frame is written at the setup call (step `start`).
    pub at_setup: bool,
    /// Frames at every multiple of this inside (start, end] (0: none).
    pub every: u64,
    /// Age-reconstruction burst before each sample: (frames, spacing).
    pub burst: Option<(u64, u64)>,
    /// The run's final frame is written at `end` (last segment, not on the cadence).
    pub final_frame: bool,
}

impl SegmentOutput {
    /// The segment writes any frame.
    pub fn dumps(&self) -> bool {
        self.at_setup || self.every > 0 || self.final_frame
    }

    /// Every step at which this segment writes a frame, in order.
    pub fn steps(&self) -> Vec<u64> {
        let mut v = Vec::new();
        if self.at_setup {
            v.push(self.start);
        }
        if self.every > 0 {
            v.extend(
                (self.start + 1..=self.end).filter(|&s| on_schedule(self.every, self.burst, s)),
            );
        }
        if self.final_frame {
            v.push(self.end);
        }
        v
    }
}

/// Dump schedule of a scene's protocol: the rules of [`crate::run::run_scene`]
/// (frames only in record segments at multiples of `dump_every`, a frame at a
/// segment's setup when that step is on the cadence and not yet written, and a
/// final frame at the end of the run).
pub fn output_plan(scene: &Scene) -> Vec<SegmentOutput> {
    let mut last: Option<u64> = None;
    let mut step = 0u64;
    let n = scene.segments.len();
    let mut out = Vec::with_capacity(n);
    for (k, seg) in scene.segments.iter().enumerate() {
        let recording = seg.kind == SegmentKind::Record && seg.dump_every > 0;
        let every = if recording { seg.dump_every } else { 0 };
        let burst = if recording { seg.burst } else { None };
        let at_setup = recording && on_schedule(every, burst, step) && last != Some(step);
        if at_setup {
            last = Some(step);
        }
        let end = step + seg.steps;
        if recording {
            // the last scheduled step in (step, end]: at most one sample period back
            if let Some(m) = (step + 1..=end)
                .rev()
                .take(every as usize + 1)
                .find(|&s| on_schedule(every, burst, s))
            {
                last = Some(m);
            }
        }
        let final_frame = k + 1 == n && last != Some(end);
        if final_frame {
            last = Some(end);
        }
        out.push(SegmentOutput {
            start: step,
            end,
            at_setup,
            every,
            burst,
            final_frame,
        });
        step = end;
    }
    out
}

/// Every global step at which the native run (and the decks) write a frame.
pub fn dump_steps(scene: &Scene) -> Vec<u64> {
    output_plan(scene).iter().flat_map(|s| s.steps()).collect()
}

/// A LAMMPS equal-style formula giving the next dump step after `step` for
/// one segment (used with `dump_modify every v_name`): the next multiple of
/// the cadence, capped at the final frame; past the end, a step beyond it.
pub fn next_dump_formula(o: &SegmentOutput) -> String {
    // LAMMPS equal-style formulas have no two-argument min(): (a<b)*a+(a>=b)*b
    let min = |a: &str, b: &str| format!("(({a})<({b}))*({a})+(({a})>=({b}))*({b})");
    let end = o.end;
    let next = match (o.every, o.burst) {
        (0, _) => String::new(),
        (e, None) => format!("floor(step/{e})*{e}+{e}"),
        // q = S − (step mod S) steps to the next sample; the next frame is the
        // burst frame j = min(floor((q−1)/b), frames−1) spacings before it
        (e, Some((f, b))) => {
            let q = format!("({e}-(step%{e}))");
            let j = min(&format!("floor(({q}-1)/{b})"), &(f - 1).to_string());
            format!("step+{q}-({j})*{b}")
        }
    };
    match (o.every, o.final_frame) {
        (0, true) => format!("(step<{end})*{end}+(step>={end})*({end}+1)"),
        (_, false) => next,
        (e, true) => {
            format!(
                "(step<{end})*({})+(step>={end})*({end}+{e})",
                min(&next, &end.to_string())
            )
        }
    }
}

/// The sample frames of a segment with age bursts, without the bursts:
/// what its full contact dump writes (the ids-only burst frames go to
/// [`crate::dump::CONTACT_IDS_DUMP`], [`burst_only_formula`]).
pub fn samples_only(o: &SegmentOutput) -> SegmentOutput {
    SegmentOutput {
        burst: None,
        at_setup: o.at_setup && o.every > 0 && o.start.is_multiple_of(o.every),
        ..*o
    }
}

/// The setup step of a segment with age bursts is a burst frame, not a
/// sample (the ids-only dump writes it).
pub fn burst_at_setup(o: &SegmentOutput) -> bool {
    o.at_setup && !samples_only(o).at_setup
}

/// A LAMMPS equal-style formula giving the next burst frame after `step`
/// that is not a sample (`dump_modify every v_name` of the ids-only
/// contact dump): with q = S − (step mod S) steps to the next sample and
/// j = min(floor((q−1)/b), frames−1), the frame j spacings before that
/// sample if j ≥ 1, else the first burst frame before the sample after it.
/// Steps past the segment's end are never reached. Empty without a burst.
pub fn burst_only_formula(o: &SegmentOutput) -> String {
    let Some((f, b)) = o.burst.filter(|_| o.every > 0) else {
        return String::new();
    };
    let e = o.every;
    let q = format!("({e}-(step%{e}))");
    let j = format!(
        "((floor(({q}-1)/{b})<{m})*floor(({q}-1)/{b})+(floor(({q}-1)/{b})>={m})*{m})",
        m = f - 1
    );
    format!(
        "({j}>=1)*(step+{q}-{j}*{b})+({j}<1)*(step+{q}+{})",
        e - (f - 1) * b
    )
}

/// Format a float so that it reads back bit-identically (Rust's shortest
/// round-trip form; LAMMPS parses it with `atof`).
pub fn num(x: f64) -> String {
    format!("{x:?}")
}

/// Files written for one deck.
#[derive(Debug, Clone)]
pub struct DeckFiles {
    /// Directory holding everything.
    pub dir: PathBuf,
    /// The input deck.
    pub deck: PathBuf,
    /// The data file.
    pub data: PathBuf,
    /// Engine.
    pub engine: Engine,
}

/// Generate the deck text and data-file text of a scene for an engine.
/// `source` is how the scene is named in the header (a relative path keeps
/// committed decks machine-independent).
pub fn generate(scene: &Scene, engine: Engine, source: &str) -> Result<(String, String)> {
    generate_with(scene, engine, source, DeckOptions::default())
}

/// [`generate`] with deck options (columns, plate-force form).
pub fn generate_with(
    scene: &Scene,
    engine: Engine,
    source: &str,
    opts: DeckOptions,
) -> Result<(String, String)> {
    if scene.segments.is_empty() {
        return Err(Error::SceneInvalid {
            file: scene.source.clone(),
            field: "protocol".into(),
            message: "a deck needs at least one protocol stage".into(),
        });
    }
    match engine {
        Engine::Lammps => lammps::generate(scene, source, opts),
        Engine::Liggghts => liggghts::generate(scene, source, opts.columns),
    }
}

/// Write `in.deck` and `data.grains` for a scene into `dir` (created).
pub fn write_deck(scene: &Scene, engine: Engine, dir: &Path, source: &str) -> Result<DeckFiles> {
    write_deck_with(scene, engine, dir, source, DeckOptions::default())
}

/// [`write_deck`] with deck options.
pub fn write_deck_with(
    scene: &Scene,
    engine: Engine,
    dir: &Path,
    source: &str,
    opts: DeckOptions,
) -> Result<DeckFiles> {
    deck_texts(scene, engine, source, opts)?.write(dir)
}

/// A scene's deck and data file, generated (and the scene's memory checked)
/// but not yet written: a caller can refuse a scene before it touches a
/// directory.
#[derive(Debug, Clone)]
pub struct DeckTexts {
    engine: Engine,
    deck: String,
    data: String,
}

/// The [`DeckTexts`] of a scene.
pub fn deck_texts(
    scene: &Scene,
    engine: Engine,
    source: &str,
    opts: DeckOptions,
) -> Result<DeckTexts> {
    crate::scene::derived::check_memory(scene)?;
    let (deck, data) = generate_with(scene, engine, source, opts)?;
    Ok(DeckTexts { engine, deck, data })
}

impl DeckTexts {
    /// Write `in.deck` and `data.grains` into `dir` (created).
    pub fn write(&self, dir: &Path) -> Result<DeckFiles> {
        create_out_dir(dir)?;
        let deck_path = dir.join(DECK_FILE);
        let data_path = dir.join(DATA_FILE);
        write_atomic(&deck_path, self.deck.as_bytes())?;
        write_atomic(&data_path, self.data.as_bytes())?;
        Ok(DeckFiles {
            dir: dir.to_path_buf(),
            deck: deck_path,
            data: data_path,
            engine: self.engine,
        })
    }
}

/// Create an output directory with its parents; a path naming a file is
/// refused with the fix.
pub fn create_out_dir(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::io(
            dir,
            std::io::Error::other(
                "exists and is not a directory; hint: give --out a directory path (created if missing)",
            ),
        ));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(protocol: &str) -> Scene {
        let text = format!(
            "dt = 1e-4\n[box]\nlx = 10.0\nly = 10.0\n[grains]\n[[grains.list]]\nx = 5.0\ny = 5.0\n{protocol}"
        );
        Scene::from_toml(&text, Path::new("t.toml")).expect("valid scene")
    }

    #[test]
    fn plan_matches_native_rules_for_consecutive_records() {
        // two holds of 100 steps, dump every 10: the second must not repeat step 100
        let s = scene(
            "[[protocol]]\nkind = \"hold\"\nduration = 0.01\ndump_every = 10\n\
             [[protocol]]\nkind = \"hold\"\nduration = 0.01\ndump_every = 10\n",
        );
        let p = output_plan(&s);
        assert!(p[0].at_setup && !p[1].at_setup);
        let steps = dump_steps(&s);
        assert_eq!(steps.len(), 21);
        assert_eq!(steps[0], 0);
        assert_eq!(*steps.last().unwrap(), 200);
    }

    #[test]
    fn plan_adds_a_final_frame_after_a_settle() {
        let s = scene("[[protocol]]\nkind = \"settle\"\nduration = 0.0105\n");
        assert_eq!(dump_steps(&s), vec![105]);
        let p = output_plan(&s);
        assert_eq!(
            next_dump_formula(&p[0]),
            "(step<105)*105+(step>=105)*(105+1)"
        );
    }
}
