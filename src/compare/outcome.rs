//! The outcome of a run of either engine, in the classes of the stiff and
//! extreme suite (docs/stability.md): it **completed** with every
//! measurement finite, it was **stopped** (the native monitor, LAMMPS' lost
//! atoms, or non-finite values / deep overlaps / energy growth found in the
//! reference run's output by [`crate::reference::check`]), or it was
//! **refused** before any run (scene validation, or a deck the engine cannot
//! express). `tests/suite/lammps_extreme.rs` asserts that both engines land in the
//! same class.

use std::path::Path;

use crate::error::{Error, Result};
use crate::measure::pipeline::{settings_for, RunMeasure, StopRow};
use crate::reference::{check, run_deck, write_deck, Engine};
use crate::run::{run_scene_with, RunOptions};
use crate::scene::Scene;

/// The class of an [`Outcome`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum OutcomeClass {
    /// Ran to the end; every defined measurement finite.
    Completed,
    /// Stopped with an instability error, or finished with output that shows one.
    Stopped,
    /// Refused before any run.
    Refused,
}

/// What one engine did with a scene.
#[derive(Debug)]
pub enum Outcome {
    /// Ran to the end; every defined measurement of every stop is finite.
    Completed {
        /// The measured stops.
        rows: Vec<StopRow>,
    },
    /// Stopped, or finished with output showing an instability.
    Stopped {
        /// Step of the first problem (`None`: a non-finite measurement).
        step: Option<u64>,
        /// Grain ids named by the error.
        grains: Vec<u32>,
        /// The full error message.
        message: String,
    },
    /// Refused before any run.
    Refused {
        /// The validation or deck error.
        message: String,
    },
}

impl Outcome {
    /// The class.
    pub fn class(&self) -> OutcomeClass {
        match self {
            Outcome::Completed { .. } => OutcomeClass::Completed,
            Outcome::Stopped { .. } => OutcomeClass::Stopped,
            Outcome::Refused { .. } => OutcomeClass::Refused,
        }
    }

    /// The error message (empty for a completed run).
    pub fn message(&self) -> &str {
        match self {
            Outcome::Completed { .. } => "",
            Outcome::Stopped { message, .. } | Outcome::Refused { message } => message,
        }
    }

    fn stopped(step: u64, message: String) -> Outcome {
        Outcome::Stopped {
            step: Some(step),
            grains: grains_named(&message),
            message,
        }
    }

    /// A completed run whose measurements are checked: a non-finite one
    /// turns it into [`Outcome::Stopped`].
    fn completed(scene: &Scene, rows: Vec<StopRow>) -> Outcome {
        match non_finite_measurement(scene, &rows) {
            None => Outcome::Completed { rows },
            Some(m) => Outcome::Stopped {
                step: None,
                grains: Vec::new(),
                message: format!("{}: {m}", scene.source.display()),
            },
        }
    }
}

/// Grain ids named in an error message (`grain 12`), in order, without repeats.
pub fn grains_named(message: &str) -> Vec<u32> {
    let mut out = Vec::new();
    let mut rest = message;
    while let Some(k) = rest.find("grain ") {
        rest = &rest[k + 6..];
        let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
        if let Ok(id) = digits.parse::<u32>() {
            if !out.contains(&id) {
                out.push(id);
            }
        }
    }
    out
}

/// The first non-finite measurement of `rows`, if any. Ratios (ρ, q, q_x,
/// q_y) may be NaN exactly when their denominator's mean is 0 (undefined);
/// γ̇ may be NaN when the scene has at most two flowing grains (fewer than two
/// profile bins hold grains); δ is NaN when the scene has no normal load
/// ([`crate::measure::pipeline::normal_load`]). Everything else must be
/// finite.
pub fn non_finite_measurement(scene: &Scene, rows: &[StopRow]) -> Option<String> {
    let unloaded = crate::measure::pipeline::normal_load(scene).is_none();
    non_finite_in(rows, scene.grain_count() <= 2, unloaded)
}

/// [`non_finite_measurement`] with γ̇ allowed to be NaN when `sparse` and δ
/// when `unloaded`.
pub fn non_finite_in(rows: &[StopRow], sparse: bool, unloaded: bool) -> Option<String> {
    for r in rows {
        let x = &r.result;
        let mut core = vec![
            ("z", x.z.mean),
            ("nu", x.nu.mean),
            ("height", x.height.mean),
        ];
        if !unloaded {
            core.push(("delta", x.delta.mean));
        }
        if !sparse {
            core.push(("gamma_dot", x.gamma_dot.mean));
        }
        for k in 0..4 {
            core.push(("sigma", x.sigma[k].mean));
            core.push(("sigma_fluid", x.sigma_fluid[k].mean));
        }
        for (what, v) in core {
            if !v.is_finite() {
                return Some(format!(
                    "measured {what} = {v} in segment {} (stage {}): the run's output holds \
                     non-finite or degenerate values",
                    r.segment, r.stage
                ));
            }
        }
        for (what, v, denom) in [
            ("rho", x.rho.mean, x.z.mean),
            ("q", x.q.mean, x.sigma[3].mean),
            ("q_x", x.q_x.mean, x.sigma[0].mean),
            ("q_y", x.q_y.mean, x.sigma[1].mean),
        ] {
            if !(v.is_finite() || denom == 0.0) {
                return Some(format!(
                    "measured {what} = {v} in segment {} with a non-zero denominator {denom}",
                    r.segment
                ));
            }
        }
    }
    None
}

/// Load and validate a scene file: a refusal is [`Outcome::Refused`] (the
/// same error for both engines: the deck is written from the validated scene).
pub fn load(path: &Path) -> std::result::Result<Scene, Outcome> {
    Scene::load(path).map_err(|e| Outcome::Refused {
        message: e.to_string(),
    })
}

/// Run `scene` natively into `out` (measured in memory) and classify it.
/// I/O failures are errors, not outcomes.
pub fn native(scene: &Scene, out: &Path) -> Result<Outcome> {
    let opts = RunOptions::new(out);
    let mut meas = RunMeasure::new(scene, settings_for(scene));
    match run_scene_with(scene, &opts, &mut meas) {
        Ok(_) => Ok(Outcome::completed(scene, meas.finish())),
        Err(e) => match &e {
            Error::Unstable { step, .. } => Ok(Outcome::stopped(*step, e.to_string())),
            _ => Err(e),
        },
    }
}

/// Write the deck of `scene` for `engine` into `dir`, run it, check what it
/// wrote ([`check::check_run`]) and measure its dumps; classify the result.
/// A deck the engine cannot express is [`Outcome::Refused`]; a missing
/// binary and I/O failures are errors.
pub fn reference(scene: &Scene, engine: Engine, dir: &Path) -> Result<Outcome> {
    let source = scene.source.display().to_string();
    match write_deck(scene, engine, dir, &source) {
        Ok(_) => {}
        Err(e @ (Error::SceneInvalid { .. } | Error::SceneParse { .. })) => {
            return Ok(Outcome::Refused {
                message: e.to_string(),
            })
        }
        Err(e) => return Err(e),
    }
    let run = run_deck(engine, dir, |_| {});
    match check::check_run(scene, engine, dir, run) {
        Ok(_) => {}
        Err(e) => {
            return match &e {
                Error::ReferenceUnstable { step, .. } => Ok(Outcome::stopped(*step, e.to_string())),
                // any other engine error (its ERROR line) also stops the run
                Error::EngineFailed { .. } => Ok(Outcome::Stopped {
                    step: None,
                    grains: Vec::new(),
                    message: e.to_string(),
                }),
                _ => Err(e),
            };
        }
    }
    if !scene.dump_contacts {
        return Ok(Outcome::Completed { rows: Vec::new() });
    }
    let rows = crate::measure::files::measure_dir(scene, dir)?;
    Ok(Outcome::completed(scene, rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grains_are_read_from_messages() {
        let m = "unstable at step 2: overlap: grain 1 – grain 2 (plate \"b\") at 1.0 r, grain 1";
        assert_eq!(grains_named(m), vec![1, 2]);
        assert!(grains_named("no grains here").is_empty());
    }
}
