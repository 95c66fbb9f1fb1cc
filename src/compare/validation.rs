//! Everything one validation produced, typed: the deterministic tier's
//! results, each statistical scene with both engines' run records, every
//! check, the Letter's fits per ramp scene and the wall times. The report
//! and its plots are rendered from it; it holds data only.

use super::analysis::{Check, LetterFits};
use super::suite::{DetResult, RunRecord, StatScene, Tier};

/// Wall time of one tier: its runs' seconds and when its last run ended.
#[derive(Debug, Clone)]
pub struct TierTime {
    /// "deterministic", "statistical native", "statistical lammps".
    pub what: String,
    /// Runs.
    pub runs: usize,
    /// Sum of the runs' wall seconds.
    pub run_s: f64,
    /// Seconds after the start of the validation at which its last run ended.
    pub done_at_s: f64,
}

/// Everything a validation produced (for the report).
pub struct Validation {
    /// Tier.
    pub tier: Tier,
    /// LAMMPS live?
    pub live: bool,
    /// Both engines' records read from golden/ (`--from-golden`)?
    pub from_golden: bool,
    /// Deterministic tier.
    pub det: Vec<DetResult>,
    /// Statistical scenes with their records (native, reference).
    pub stat: Vec<(StatScene, Vec<RunRecord>, Vec<RunRecord>)>,
    /// All checks.
    pub checks: Vec<Check>,
    /// Fits per ramp scene: (scene, native, reference).
    pub fits: Vec<(String, LetterFits, LetterFits)>,
    /// Wall seconds of the whole validation.
    pub wall_s: f64,
    /// Wall time per tier.
    pub tiers: Vec<TierTime>,
}

/// One side of an engine comparison: the native engine or the reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The native engine.
    Native,
    /// The reference engine (LAMMPS).
    Reference,
}

impl Side {
    /// Both sides, native first (the order of every table).
    pub const BOTH: [Side; 2] = [Side::Native, Side::Reference];

    /// The label in the report's tables.
    pub fn label(self) -> &'static str {
        match self {
            Side::Native => "native",
            Side::Reference => "LAMMPS",
        }
    }

    /// This side of a (native, reference) pair.
    pub fn of<'a, T>(self, native: &'a T, reference: &'a T) -> &'a T {
        match self {
            Side::Native => native,
            Side::Reference => reference,
        }
    }
}

impl Validation {
    /// The statistical scenes where an engine has a single run: their
    /// errors carry no seed-to-seed spread (src/compare/ensemble.rs).
    pub fn single_run_scenes(&self) -> Vec<&str> {
        self.stat
            .iter()
            .filter(|(_, n, r)| n.len() == 1 || r.len() == 1)
            .map(|(sc, _, _)| sc.name.as_str())
            .collect()
    }

    /// The Letter's fits of a ramp scene on one side.
    pub fn fits_of(&self, scene: &str, side: Side) -> Option<&LetterFits> {
        self.fits
            .iter()
            .find(|f| f.0 == scene)
            .map(|f| side.of(&f.1, &f.2))
    }
}
