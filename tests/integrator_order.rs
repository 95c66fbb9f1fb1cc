//! The integrator's order on the deterministic scenes (scenes/verify/*.toml):
//! the final state at dt = 1e-4 … 1.25e-5 against a run at dt = 2.5e-7
//! (docs/stability.md has the table; print it with
//! `cargo test --release --test integrator_order -- --nocapture`).

use std::path::Path;

use granflow::engine::System;
use granflow::scene::Scene;

const DTS: [f64; 4] = [1e-4, 5e-5, 2.5e-5, 1.25e-5];
const DT_REF: f64 = 2.5e-7;

fn at_dt(scene: &str, dt: f64, dir: &Path) -> Scene {
    let parent = std::fs::canonicalize(scene).expect("scene path");
    let p = dir.join(format!("dt-{dt:e}.toml"));
    std::fs::write(
        &p,
        format!(
            "extends = {:?}\ndt = {dt:e}\nallow_large_dt = true\n",
            parent.display().to_string()
        ),
    )
    .expect("write");
    Scene::load(&p).expect("scene")
}

/// Positions and velocities at the end of the protocol.
fn final_state(sc: &Scene) -> (Vec<[f64; 2]>, Vec<[f64; 2]>, f64) {
    let mut sys = System::new(sc).expect("state");
    for seg in &sc.segments {
        sys.setup(seg.delta);
        for _ in 0..seg.steps {
            sys.step();
        }
    }
    let g = &sys.grains;
    (
        g.x.iter().map(|v| [v.x, v.y]).collect(),
        g.v.iter().map(|v| [v.x, v.y]).collect(),
        sys.time(),
    )
}

fn max_diff(a: &[[f64; 2]], b: &[[f64; 2]], lx: f64) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            let mut dx = p[0] - q[0];
            if lx.is_finite() {
                dx -= lx * (dx / lx).round();
            }
            let dy = p[1] - q[1];
            (dx * dx + dy * dy).sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn integrator_order_on_the_verification_scenes() {
    let dir = tempfile::tempdir().expect("tempdir");
    println!("| scene | dt | error in x | order | error in v | order |");
    println!("|---|---|---|---|---|---|");
    for scene in [
        "scenes/verify/head-on.toml",
        "scenes/verify/oblique.toml",
        "scenes/verify/wall-bounce.toml",
        "scenes/verify/rolling.toml",
    ] {
        let reference = at_dt(scene, DT_REF, dir.path());
        let lx = reference.domain.lx;
        let (xr, vr, tr) = final_state(&reference);
        let mut prev: Option<(f64, f64)> = None;
        let mut errors = Vec::new();
        for dt in DTS {
            let sc = at_dt(scene, dt, dir.path());
            let (x, v, t) = final_state(&sc);
            assert!((t - tr).abs() < 1e-9, "{scene}: end times {t} vs {tr}");
            let ex = max_diff(&x, &xr, lx);
            let ev = max_diff(&v, &vr, f64::INFINITY);
            let order = |now: f64, before: Option<f64>| {
                before.map_or("".to_string(), |b| format!("{:.2}", (b / now).log2()))
            };
            println!(
                "| {} | {dt:e} | {ex:.3e} | {} | {ev:.3e} | {} |",
                Path::new(scene)
                    .file_stem()
                    .expect("stem")
                    .to_string_lossy(),
                order(ex, prev.map(|p| p.0)),
                order(ev, prev.map(|p| p.1)),
            );
            prev = Some((ex, ev));
            errors.push((ex, ev));
        }
        // least-squares slope of log error against log dt over all four dt
        let slope = |k: usize| {
            let pts: Vec<(f64, f64)> = DTS
                .iter()
                .zip(&errors)
                .map(|(dt, e)| (dt.ln(), if k == 0 { e.0 } else { e.1 }.ln()))
                .collect();
            let n = pts.len() as f64;
            let (mx, my) = (
                pts.iter().map(|p| p.0).sum::<f64>() / n,
                pts.iter().map(|p| p.1).sum::<f64>() / n,
            );
            pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>()
                / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>()
        };
        println!(
            "| {} | fitted order | | {:.2} | | {:.2} |",
            Path::new(scene)
                .file_stem()
                .expect("stem")
                .to_string_lossy(),
            slope(0),
            slope(1)
        );
        // converges: the error at dt/8 is well below the one at dt
        let (first, last) = (errors[0], errors[errors.len() - 1]);
        assert!(
            last.0 < 0.5 * first.0 || first.0 < 1e-12,
            "{scene}: position error does not fall: {errors:?}"
        );
    }
}
