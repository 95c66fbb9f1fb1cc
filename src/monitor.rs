//! Instability detection of a native run (docs/stability.md).
//!
//! [`Monitor::scan`] runs after every step: one branch-free pass over the
//! grains (sum of position, velocity and spin components must be finite; y
//! inside a bounded box) and a look at the deepest overlap ratio that the
//! engine's serial force gather computes anyway
//! ([`crate::engine::Stats::max_overlap_ratio`], limit [`OVERLAP_LIMIT`]);
//! an exact second pass names the grains only when something is flagged. At thermo outputs
//! [`Monitor::energy_check`] compares the total mechanical energy with the
//! previous output when nothing does work on the system.

use std::fmt::Write as _;
use std::path::PathBuf;

use crate::engine::{Group, System};
use crate::error::Error;
use crate::scene::{Drive, Scene};

/// Largest accepted overlap as a fraction of the smaller radius of a pair
/// (the engine's, which does not begin the next step beyond it).
pub use crate::engine::OVERLAP_LIMIT;

/// Largest accepted growth factor of the total mechanical energy (kinetic +
/// elastic in contacts) between two thermo outputs when nothing drives the
/// system. With dt ≤ t_c/10 velocity Verlet's energy error over a contact is
/// a few per cent; an instability grows geometrically and passes a factor 2
/// within a few steps once it starts.
pub const ENERGY_GROWTH_LIMIT: f64 = 2.0;

/// Energies below this (m d²/τ²) are treated as zero by the growth test:
/// round-off of a system at rest must not trip it.
pub const ENERGY_FLOOR: f64 = 1e-12;

/// What the scan found.
#[derive(Debug, Clone, PartialEq)]
pub enum Problem {
    /// Grains (indices) with a non-finite position, velocity or spin.
    NonFinite(Vec<usize>),
    /// Grains (index, y) outside the bounded y range.
    LeftBox(Vec<(usize, f64)>),
    /// Pairs (i, j, overlap / smaller radius) beyond [`OVERLAP_LIMIT`].
    Overlap(Vec<(usize, usize, f64)>),
    /// Grains (index, overlap / radius) pressed into a wall beyond the limit.
    WallOverlap(Vec<(usize, f64)>),
    /// Energy grew without driving.
    EnergyGrowth {
        /// At the previous thermo output.
        before: f64,
        /// Now.
        now: f64,
    },
}

/// The kind of a [`Problem`], without its data (shared with the reference
/// runs' output check, `reference::check`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProblemKind {
    /// Non-finite position, velocity or spin.
    NonFinite,
    /// Outside the bounded y range.
    LeftBox,
    /// Pair overlap beyond [`OVERLAP_LIMIT`].
    Overlap,
    /// Wall overlap beyond [`OVERLAP_LIMIT`].
    WallOverlap,
    /// Energy growth without driving.
    EnergyGrowth,
}

impl Problem {
    /// The likely cause of a kind of problem, as the error messages give it.
    pub fn cause_of(kind: ProblemKind) -> &'static str {
        match kind {
            ProblemKind::NonFinite => CAUSE_NON_FINITE,
            ProblemKind::LeftBox => CAUSE_LEFT_BOX,
            ProblemKind::Overlap => CAUSE_OVERLAP,
            ProblemKind::WallOverlap => CAUSE_WALL_OVERLAP,
            ProblemKind::EnergyGrowth => CAUSE_ENERGY,
        }
    }
}

const CAUSE_NON_FINITE: &str =
    "dt too large for the contact stiffness or damping (see `granflow check`: \
     dt should be ≤ t_c/50), or an initial velocity so large that grains pass through each \
     other within a step";
const CAUSE_LEFT_BOX: &str =
    "nothing holds the grains in y (no wall or plate on that side, gravity \
     without a floor), a velocity large enough to jump a plate within a step, or a plate \
     pushed away by its applied force";
const CAUSE_OVERLAP: &str = "an impact too fast for kn (peak overlap ≈ v sqrt(meff/kn)), a plate \
     pressure too high for kn (overlap ≈ P d/kn), initial overlaps, or dt too large";
const CAUSE_WALL_OVERLAP: &str = "an impact too fast for the wall kn, or dt too large";
const CAUSE_ENERGY: &str = "dt too large for the stiffest contact (normal or tangential, see \
     `granflow check`), or damping too strong for dt (γ dt must stay well below 1)";
/// Per-run instability monitor.
#[derive(Debug, Clone)]
pub struct Monitor {
    undriven: bool,
    /// Energy at the previous thermo output (None before the first one).
    pub energy: Option<f64>,
    source: PathBuf,
    plate_names: Vec<String>,
    wall_k: Option<(f64, f64)>,
    pair_k: (f64, f64),
}

/// Nothing in the scene does work on the grains: no gravity, every plate
/// component fixed, free without applied force, or at rest.
pub fn undriven(scene: &Scene) -> bool {
    let gravity = scene.gravity.is_some_and(|g| g != 0.0);
    let plates_work = scene.plates.iter().any(|p| {
        p.drive.iter().any(|d| match *d {
            Drive::Fixed => false,
            Drive::Velocity(v) => v != 0.0,
            Drive::Force { force, per_delta } => force != 0.0 || per_delta != 0.0,
        })
    });
    !gravity && !plates_work
}

impl Monitor {
    /// Monitor for `sys` built from `scene`.
    pub fn new(scene: &Scene) -> Monitor {
        Monitor {
            undriven: undriven(scene),
            energy: None,
            source: scene.source.clone(),
            plate_names: scene.plates.iter().map(|p| p.name.clone()).collect(),
            wall_k: scene.walls.map(|w| (w.contact.kn, w.contact.kt)),
            pair_k: (scene.contact.kn, scene.contact.kt),
        }
    }

    /// Whether the energy-growth test applies.
    pub fn undriven(&self) -> bool {
        self.undriven
    }

    /// The per-step scan. Free: the engine tests every position as its
    /// integrator writes it (finite; y inside a bounded box,
    /// [`crate::engine::Stats::escaped`]) and its force gather computes the
    /// deepest overlap ratio anyway. A NaN velocity or spin
    /// reaches the positions (and the overlaps) in the next step, so it is
    /// caught within one step; [`Monitor::full_scan`] checks velocities and
    /// spins too and runs at every dump and thermo output.
    #[inline]
    pub fn scan(&self, sys: &System) -> Option<Problem> {
        // the engine tests every position as it updates it (Stats::escaped)
        let bad_grain = sys.stats.escaped;
        // NaN fails the comparison too
        let r = sys.stats.max_overlap_ratio;
        let deep = r.is_nan() || r > OVERLAP_LIMIT;
        if bad_grain || deep {
            self.diagnose(sys)
        } else {
            None
        }
    }

    /// [`Monitor::scan`] plus velocities and spins of every grain.
    pub fn full_scan(&self, sys: &System) -> Option<Problem> {
        let g = &sys.grains;
        // positions: Monitor::scan, below (the engine tested each one)
        let bad =
            g.v.iter()
                .zip(&g.omega)
                .any(|(v, w)| !(v.x + v.y + w).is_finite());
        if bad {
            self.diagnose(sys)
        } else {
            self.scan(sys)
        }
    }

    /// Exact pass: which grains or pairs, in the order of severity.
    fn diagnose(&self, sys: &System) -> Option<Problem> {
        let g = &sys.grains;
        let nonfinite: Vec<usize> = (0..g.len())
            .filter(|&i| {
                !(g.x[i].iter().all(|v| v.is_finite())
                    && g.v[i].iter().all(|v| v.is_finite())
                    && g.omega[i].is_finite())
            })
            .collect();
        if !nonfinite.is_empty() {
            return Some(Problem::NonFinite(nonfinite));
        }
        // the engine's y range (boxes not periodic in y)
        if let Some((lo, hi)) = sys.params.bounds_y {
            let out: Vec<(usize, f64)> = (0..g.len())
                .filter(|&i| !(g.x[i].y >= lo && g.x[i].y <= hi))
                .map(|i| (i, g.x[i].y))
                .collect();
            if !out.is_empty() {
                return Some(Problem::LeftBox(out));
            }
        }
        let mut pairs: Vec<(usize, usize, f64)> = sys
            .contacts
            .touching_forces()
            .filter_map(|(k, o)| {
                let (i, j) = sys.contacts.pairs()[k];
                let (i, j) = (i as usize, j as usize);
                let frac = o.overlap / g.radius[i].min(g.radius[j]);
                (frac > OVERLAP_LIMIT).then_some((i, j, frac))
            })
            .collect();
        if !pairs.is_empty() {
            pairs.sort_by(|a, b| b.2.total_cmp(&a.2));
            return Some(Problem::Overlap(pairs));
        }
        let mut walls: Vec<(usize, f64)> = sys
            .walls
            .slots
            .iter()
            .enumerate()
            .filter(|(_, s)| s.touching())
            .filter_map(|(i, s)| {
                let frac = s.out.overlap / g.radius[i];
                (frac > OVERLAP_LIMIT).then_some((i, frac))
            })
            .collect();
        if !walls.is_empty() {
            walls.sort_by(|a, b| b.1.total_cmp(&a.1));
            return Some(Problem::WallOverlap(walls));
        }
        None
    }

    /// Total mechanical energy: kinetic + ½ kn δ² + ½ kt |shear|² of every
    /// touching pair and wall contact.
    pub fn energy_of(&self, sys: &System) -> f64 {
        let elastic = |(kn, kt): (f64, f64), overlap: f64, shear: &crate::math::Vector| {
            0.5 * kn * overlap * overlap + 0.5 * kt * shear.norm_squared()
        };
        let c = &sys.contacts;
        let mut e = sys.kinetic_energy()
            + c.touching_forces()
                .map(|(k, o)| elastic(self.pair_k, o.overlap, &c.slots[k].shear))
                .sum::<f64>();
        if let Some(kw) = self.wall_k {
            e += sys
                .walls
                .slots
                .iter()
                .filter(|s| s.touching())
                .map(|s| elastic(kw, s.out.overlap, &s.hist.shear))
                .sum::<f64>();
        }
        e
    }

    /// At a thermo output: without driving, the energy must not grow by more
    /// than [`ENERGY_GROWTH_LIMIT`] since the previous output.
    pub fn energy_check(&mut self, sys: &System) -> Option<Problem> {
        if !self.undriven {
            return None;
        }
        let now = self.energy_of(sys);
        let before = self.energy.replace(now);
        match before {
            Some(b) if now > ENERGY_GROWTH_LIMIT * b.max(ENERGY_FLOOR) || !now.is_finite() => {
                Some(Problem::EnergyGrowth { before: b, now })
            }
            _ => None,
        }
    }

    fn describe(&self, sys: &System, i: usize) -> String {
        match sys.grains.group[i] {
            Group::Free => format!("grain {}", i + 1),
            Group::Plate(p) => format!(
                "grain {} (plate {:?})",
                i + 1,
                self.plate_names.get(p as usize).map_or("?", |s| s.as_str())
            ),
        }
    }

    /// The error for a problem: which grains, which step, the likely cause
    /// and what was kept (`kept`, written by the caller).
    pub fn error(&self, sys: &System, p: &Problem, kept: &str) -> Error {
        const SHOW: usize = 8;
        let mut m = String::new();
        let list = |m: &mut String, items: Vec<String>| {
            let n = items.len();
            let _ = write!(
                m,
                "{}",
                items.into_iter().take(SHOW).collect::<Vec<_>>().join(", ")
            );
            if n > SHOW {
                let _ = write!(m, " and {} more", n - SHOW);
            }
        };
        let cause = match p {
            Problem::NonFinite(ids) => {
                m.push_str("non-finite position or velocity (NaN/Inf) of ");
                list(&mut m, ids.iter().map(|&i| self.describe(sys, i)).collect());
                Problem::cause_of(ProblemKind::NonFinite)
            }
            Problem::LeftBox(v) => {
                m.push_str("left the box through a non-periodic side: ");
                list(
                    &mut m,
                    v.iter()
                        .map(|&(i, y)| format!("{} at y = {y:.6}", self.describe(sys, i)))
                        .collect(),
                );
                Problem::cause_of(ProblemKind::LeftBox)
            }
            Problem::Overlap(v) => {
                let _ = write!(m, "overlap beyond {OVERLAP_LIMIT} of the smaller radius: ");
                list(
                    &mut m,
                    v.iter()
                        .map(|&(i, j, f)| {
                            format!(
                                "{} – {} at {f:.3} r",
                                self.describe(sys, i),
                                self.describe(sys, j)
                            )
                        })
                        .collect(),
                );
                Problem::cause_of(ProblemKind::Overlap)
            }
            Problem::WallOverlap(v) => {
                let _ = write!(
                    m,
                    "pressed into a wall beyond {OVERLAP_LIMIT} of its radius: "
                );
                list(
                    &mut m,
                    v.iter()
                        .map(|&(i, f)| format!("{} at {f:.3} r", self.describe(sys, i)))
                        .collect(),
                );
                Problem::cause_of(ProblemKind::WallOverlap)
            }
            Problem::EnergyGrowth { before, now } => {
                let _ = write!(
                    m,
                    "total energy grew from {before:.6e} to {now:.6e} (more than ×{ENERGY_GROWTH_LIMIT}) \
                     between thermo outputs although nothing drives the system"
                );
                Problem::cause_of(ProblemKind::EnergyGrowth)
            }
        };
        let _ = write!(m, "; likely cause: {cause}. {kept}");
        Error::Unstable {
            file: self.source.clone(),
            step: sys.step,
            message: m,
        }
    }
}
