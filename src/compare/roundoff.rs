//! The verdict on a chaotic scene (the deterministic tier's 200-grain
//! scenes): two engines that agree to round-off drift apart once round-off
//! is amplified, so agreement "until divergence" alone cannot fail. A
//! chaotic comparison passes only when the divergence is round-off
//! amplification (golden/README.md, docs/reference.md):
//! - the first compared frame agrees to [`FIRST_FRAME_TOL`] (divergence
//!   needs amplification time);
//! - at least [`MIN_FRAMES`] frames agree before the divergence;
//! - the divergence, if any, comes on the time scale of a native run
//!   against itself with every position perturbed by [`PERTURBATION`]
//!   (relative), within [`RATIO`].

use crate::engine::System;
use crate::error::Result;
use crate::reference::dump_steps;
use crate::scene::Scene;

use super::trajectory::{Comparison, Diff};

/// The first compared frame's largest kinematic difference: the engines'
/// integrators agree to 1e-16 on the impact-level scenes, and a frame 10⁴
/// times that has had no time to be amplified.
pub const FIRST_FRAME_TOL: f64 = 1e-12;

/// Frames that must agree before the divergence, so that the comparison is
/// not vacuous: shear-200 agreed for 75 frames and settle-200 for 49
/// (2026-12-23; tests/suite/lammps_chaotic.rs).
pub const MIN_FRAMES: usize = 10;

/// The relative perturbation of every position of the perturbed native run:
/// ten times the unit round-off, the size of the first differences of two
/// summation orders.
pub const PERTURBATION: f64 = 1e-15;

/// The engines' divergence step over the perturbed run's. Amplification is
/// exponential, so the time to reach a tolerance `tol` from a difference ε
/// goes as ln(tol/ε): from ε between 1e-17 and 1e-14 to `tol` = 1e-8 that is
/// 0.6–1.3 times the time from 1e-15, so [0.2, 5] admits any round-off start
/// and the shorter run lengths of the two scenes' frame spacings. A
/// modelling difference of 1e-9 relative per step would diverge at about
/// 0.14 of the perturbed time and fail.
pub const RATIO: (f64, f64) = (0.2, 5.0);

/// What the verdict found.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ChaoticVerdict {
    /// Pass.
    pub pass: bool,
    /// Max differences over the frames before the engines' divergence.
    pub max: Diff,
    /// Step of the engines' divergence (None: they stay within `tol`).
    pub divergence_step: Option<u64>,
    /// Step at which the perturbed native run leaves `tol` (None: never).
    pub perturbed_step: Option<u64>,
    /// Frames that agree before the engines' divergence.
    pub frames_before: usize,
    /// Why it failed (None when it passes).
    pub reason: Option<String>,
}

/// The verdict on `c`, the engines' comparison, with `perturbed`, the native
/// run against itself perturbed by [`PERTURBATION`] ([`perturbed_run`]).
pub fn judge(c: &Comparison, tol: f64, perturbed: &Comparison) -> ChaoticVerdict {
    let (max, div) = c.until_divergence(tol);
    let (_, pert) = perturbed.until_divergence(tol);
    let frames_before = c
        .frames
        .iter()
        .take_while(|f| div.is_none_or(|d| f.step < d))
        .count();
    let first = c.frames.first().map(Diff::kinematic);
    let reason = match (first, div, pert) {
        (None, ..) => Some("no frames compared".to_string()),
        (Some(f), ..) if f.is_nan() || f > FIRST_FRAME_TOL => Some(format!(
            "the first frame differs by {f:.2e} > {FIRST_FRAME_TOL:e}: not round-off"
        )),
        _ if frames_before < MIN_FRAMES => Some(format!(
            "only {frames_before} frames agree before the divergence (at least {MIN_FRAMES})"
        )),
        (_, Some(d), None) => Some(format!(
            "diverges at step {d}, but a native run perturbed by {PERTURBATION:e} never does"
        )),
        (_, Some(d), Some(p)) if !(RATIO.0..=RATIO.1).contains(&(d as f64 / p as f64)) => {
            Some(format!(
                "diverges at step {d}, {:.2} times the perturbed native run's step {p} \
                 (round-off: {}–{})",
                d as f64 / p as f64,
                RATIO.0,
                RATIO.1
            ))
        }
        _ => None,
    };
    ChaoticVerdict {
        pass: reason.is_none(),
        max,
        divergence_step: div,
        perturbed_step: pert,
        frames_before,
        reason,
    }
}

/// A native run of `scene` against the same run with every grain's x
/// perturbed by `eps` relative (alternating sign, at least `eps` absolute),
/// compared at the scene's dump steps with the scales of [`Comparison`]
/// (positions modulo the periodic x over the mean diameter, velocities over
/// the run's largest speed, spins over speed / mean radius).
pub fn perturbed_run(scene: &Scene, eps: f64) -> Result<Comparison> {
    against(scene, |b| {
        for (i, x) in b.grains.x.iter_mut().enumerate() {
            let s = if i % 2 == 0 { 1.0 } else { -1.0 };
            x.x += s * eps * x.x.abs().max(1.0);
        }
    })
}

/// Like [`perturbed_run`] with one ulp added to the first grain's x only.
pub fn one_ulp_run(scene: &Scene) -> Result<Comparison> {
    against(scene, |b| {
        let x = &mut b.grains.x[0].x;
        *x = f64::from_bits(x.to_bits() + 1);
    })
}

/// Largest absolute differences of one frame: step, position, velocity, spin.
type Raw = (u64, f64, f64, f64);

fn against(scene: &Scene, perturb: impl Fn(&mut System)) -> Result<Comparison> {
    let mut a = System::new(scene)?;
    let mut b = a.clone();
    perturb(&mut b);
    let steps = dump_steps(scene);
    let lx = scene.domain.lx;
    let n = a.grains.len().max(1) as f64;
    let rmean = a.grains.radius.iter().sum::<f64>() / n;
    let (mut raw, mut vmax): (Vec<Raw>, f64) = (Vec::new(), 0.0);
    let mut k = 0;
    let mut frame = |a: &System, b: &System| {
        let mut d: Raw = (a.step, 0.0, 0.0, 0.0);
        for i in 0..a.grains.len() {
            let mut dx = a.grains.x[i] - b.grains.x[i];
            dx.x -= lx * (dx.x / lx).round();
            d.1 = d.1.max(dx.norm());
            d.2 = d.2.max((a.grains.v[i] - b.grains.v[i]).norm());
            d.3 = d.3.max((a.grains.omega[i] - b.grains.omega[i]).abs());
            vmax = vmax.max(a.grains.v[i].norm());
        }
        raw.push(d);
    };
    if steps.first() == Some(&0) {
        frame(&a, &b);
        k = 1;
    }
    for seg in &scene.segments {
        a.setup(seg.delta);
        b.setup(seg.delta);
        for _ in 0..seg.steps {
            a.step();
            b.step();
            while k < steps.len() && steps[k] < a.step {
                k += 1;
            }
            if k < steps.len() && a.step == steps[k] {
                k += 1;
                frame(&a, &b);
            }
        }
    }
    let speed = if vmax > 0.0 { vmax } else { 1.0 };
    let frames: Vec<Diff> = raw
        .into_iter()
        .map(|(step, p, v, w)| Diff {
            step,
            pos: p / (2.0 * rmean),
            vel: v / speed,
            spin: w / (speed / rmean),
            force: 0.0,
        })
        .collect();
    Ok(Comparison::new(frames))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(diffs: &[(u64, f64)]) -> Comparison {
        let frames = diffs.iter().map(|&(step, pos)| Diff {
            step,
            pos,
            ..Default::default()
        });
        Comparison::new(frames.collect())
    }

    /// A run that agrees to round-off and diverges exponentially from `start`
    /// at rate 1 per 100 steps (frames every 100 steps).
    fn growing(start: f64, n: u64) -> Comparison {
        let d: Vec<(u64, f64)> = (0..n)
            .map(|k| (100 * k, start * (k as f64).exp()))
            .collect();
        frames(&d)
    }

    #[test]
    fn round_off_amplification_passes() {
        let tol = 1e-8;
        // engines start 1e-16 apart, the perturbed run 1e-15: divergence at
        // step 1900 against 1700
        let v = judge(&growing(1e-16, 40), tol, &growing(1e-15, 40));
        assert!(v.pass, "{v:?}");
        assert_eq!(v.perturbed_step, Some(1700));
        assert_eq!(v.frames_before, 19);
    }

    #[test]
    fn a_difference_from_the_first_frame_fails() {
        let v = judge(&growing(1e-10, 40), 1e-8, &growing(1e-15, 40));
        assert!(!v.pass);
        assert!(v.reason.unwrap().contains("first frame"));
    }

    /// 1e-13 · e^(rate k) at frame k (every 100 steps).
    fn from_1e13(rate: f64) -> Comparison {
        let d: Vec<(u64, f64)> = (0..40)
            .map(|k| (100 * k, 1e-13 * (rate * k as f64).exp()))
            .collect();
        frames(&d)
    }

    #[test]
    fn too_few_agreeing_frames_fail() {
        // leaves 1e-8 at frame 4
        let v = judge(&from_1e13(3.0), 1e-8, &growing(1e-15, 40));
        assert!(!v.pass, "{v:?}");
        assert_eq!(v.frames_before, 4);
        assert!(v.reason.unwrap().contains("frames agree"));
    }

    #[test]
    fn a_divergence_faster_than_round_off_fails() {
        // the engines leave 1e-8 at frame 10 (step 1000); the perturbed run,
        // with frames every 400 steps, at frame 17 (step 6800): 0.15 of it
        let perturbed: Vec<(u64, f64)> = (0..40)
            .map(|k| (400 * k, 1e-15 * (k as f64).exp()))
            .collect();
        let v = judge(&from_1e13(1.2), 1e-8, &frames(&perturbed));
        assert!(!v.pass, "{v:?}");
        assert_eq!((v.frames_before, v.perturbed_step), (10, Some(6800)));
        assert!(v.reason.unwrap().contains("0.15 times the perturbed"));
        // the same engines against a perturbed run 4 times faster pass
        let quick: Vec<(u64, f64)> = (0..40)
            .map(|k| (100 * k, 1e-15 * (k as f64).exp()))
            .collect();
        assert!(judge(&from_1e13(1.2), 1e-8, &frames(&quick)).pass);
    }

    #[test]
    fn a_divergence_without_a_perturbed_one_fails() {
        let still = frames(&(0..40).map(|k| (100 * k, 1e-15)).collect::<Vec<_>>());
        let v = judge(&growing(1e-16, 40), 1e-8, &still);
        assert!(!v.pass);
        assert!(v.reason.unwrap().contains("never does"));
        // and neither diverging passes
        assert!(judge(&still, 1e-8, &still).pass);
    }
}
