//! Shared helpers of the integration tests: reference-engine availability
//! (skip or fail), running both engines through the CLI, and per-frame
//! trajectory comparison of two dumps.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use granflow::dump::reader::{read_all, Frame};

/// Environment variable that turns a missing reference engine into a failure (CI).
pub const REQUIRE_VAR: &str = "GRANFLOW_REQUIRE_LAMMPS";

/// Is `binary` usable? Missing: panics when GRANFLOW_REQUIRE_LAMMPS=1,
/// otherwise prints a skip reason and returns false.
pub fn require(binary: &str, test: &str) -> bool {
    let found = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join(binary).is_file()))
        .unwrap_or(false);
    if found {
        return true;
    }
    if std::env::var(REQUIRE_VAR).as_deref() == Ok("1") {
        panic!(
            "{test}: `{binary}` is not on PATH but {REQUIRE_VAR}=1; install it with \
             `apt-get install -y lammps liggghts`"
        );
    }
    eprintln!(
        "skipping {test}: `{binary}` not on PATH (set {REQUIRE_VAR}=1 to make this a failure)"
    );
    false
}

/// Repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Path of a scene under `scenes/`.
pub fn scene(rel: &str) -> PathBuf {
    root().join("scenes").join(rel)
}

/// The CLI.
pub fn granflow() -> Command {
    Command::cargo_bin("granflow").expect("granflow binary")
}

/// Native run of `scene` into `out`.
pub fn run_native(scene: &Path, out: &Path) {
    granflow()
        .arg("run")
        .arg(scene)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .assert()
        .success();
}

/// Deck + reference run of `scene` into `out`.
pub fn run_reference(scene: &Path, engine: &str, out: &Path) {
    let a = granflow()
        .arg("deck")
        .arg(scene)
        .args(["--engine", engine, "--run", "--quiet", "--out"])
        .arg(out)
        .assert();
    let o = a.get_output();
    assert!(
        o.status.success(),
        "{engine} run failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Scales that make differences relative.
#[derive(Debug, Clone, Copy)]
pub struct Scales {
    /// Length (grain diameter).
    pub length: f64,
    /// Speed.
    pub speed: f64,
    /// Spin (speed / radius).
    pub spin: f64,
    /// Force.
    pub force: f64,
}

/// Max relative differences of one frame (or of a whole run).
#[derive(Debug, Clone, Copy, Default)]
pub struct Diff {
    /// Step of the frame.
    pub step: u64,
    /// Positions (modulo the periodic x length) / length.
    pub pos: f64,
    /// Velocities / speed.
    pub vel: f64,
    /// Spins / spin scale.
    pub spin: f64,
    /// Forces / force scale (and torques / force·length).
    pub force: f64,
}

impl Diff {
    /// Largest of the kinematic differences (positions, velocities, spins).
    pub fn kinematic(&self) -> f64 {
        self.pos.max(self.vel).max(self.spin)
    }

    fn max_with(&mut self, o: &Diff) {
        self.pos = self.pos.max(o.pos);
        self.vel = self.vel.max(o.vel);
        self.spin = self.spin.max(o.spin);
        self.force = self.force.max(o.force);
    }
}

/// Comparison of two grain dumps frame by frame.
#[derive(Debug, Clone)]
pub struct Comparison {
    /// Per-frame differences.
    pub frames: Vec<Diff>,
    /// Max over all frames.
    pub max: Diff,
}

impl Comparison {
    /// Max over frames up to (excluding) the first whose kinematic difference exceeds `tol`.
    pub fn until_divergence(&self, tol: f64) -> (Diff, Option<u64>) {
        let mut m = Diff::default();
        for f in &self.frames {
            if f.kinematic() > tol {
                return (m, Some(f.step));
            }
            m.max_with(f);
        }
        (m, None)
    }
}

fn sorted_by_id(f: &Frame) -> Vec<usize> {
    let id = f.col("id").expect("id column");
    let mut idx: Vec<usize> = (0..f.rows).collect();
    idx.sort_by(|&a, &b| f.get(a, id).total_cmp(&f.get(b, id)));
    idx
}

/// Scales from the frames of a run: the mean diameter, the largest speed and force seen.
pub fn scales(frames: &[Frame]) -> Scales {
    let f0 = &frames[0];
    let rc = f0.col("radius").expect("radius");
    let rmean = (0..f0.rows).map(|r| f0.get(r, rc)).sum::<f64>() / f0.rows as f64;
    let mut vmax: f64 = 0.0;
    let mut fmax: f64 = 0.0;
    for f in frames {
        let (vx, vy) = (f.col("vx").expect("vx"), f.col("vy").expect("vy"));
        let (fx, fy) = (f.col("fx").expect("fx"), f.col("fy").expect("fy"));
        for r in 0..f.rows {
            vmax = vmax.max(f.get(r, vx).hypot(f.get(r, vy)));
            fmax = fmax.max(f.get(r, fx).hypot(f.get(r, fy)));
        }
    }
    let speed = if vmax > 0.0 { vmax } else { 1.0 };
    Scales {
        length: 2.0 * rmean,
        speed,
        spin: speed / rmean,
        force: if fmax > 0.0 { fmax } else { 1.0 },
    }
}

/// Compare two grain dumps (same frames, same ids), x periodic with length `lx`.
pub fn compare_grains(a: &Path, b: &Path, lx: f64, forces: bool) -> Comparison {
    let fa = read_all(a).unwrap_or_else(|e| panic!("{e}"));
    let fb = read_all(b).unwrap_or_else(|e| panic!("{e}"));
    let steps_a: Vec<u64> = fa.iter().map(|f| f.step).collect();
    let steps_b: Vec<u64> = fb.iter().map(|f| f.step).collect();
    assert_eq!(
        steps_a,
        steps_b,
        "frames at different steps: {} vs {}",
        a.display(),
        b.display()
    );
    let s = scales(&fa);
    let mut out = Vec::new();
    let mut max = Diff::default();
    for (x, y) in fa.iter().zip(&fb) {
        assert_eq!(x.rows, y.rows, "grain count differs at step {}", x.step);
        let (ia, ib) = (sorted_by_id(x), sorted_by_id(y));
        let c = |f: &Frame, n: &str| f.col(n).unwrap_or_else(|| panic!("no column {n}"));
        let mut d = Diff {
            step: x.step,
            ..Default::default()
        };
        for (&ra, &rb) in ia.iter().zip(&ib) {
            assert_eq!(x.get(ra, c(x, "id")), y.get(rb, c(y, "id")));
            // the data file reproduces masses and radii bit for bit
            assert_eq!(
                x.get(ra, c(x, "mass")),
                y.get(rb, c(y, "mass")),
                "mass at step {}",
                x.step
            );
            assert_eq!(
                x.get(ra, c(x, "radius")),
                y.get(rb, c(y, "radius")),
                "radius"
            );
            let mut dx = x.get(ra, c(x, "x")) - y.get(rb, c(y, "x"));
            dx -= lx * (dx / lx).round();
            let dy = x.get(ra, c(x, "y")) - y.get(rb, c(y, "y"));
            d.pos = d.pos.max(dx.hypot(dy) / s.length);
            let dvx = x.get(ra, c(x, "vx")) - y.get(rb, c(y, "vx"));
            let dvy = x.get(ra, c(x, "vy")) - y.get(rb, c(y, "vy"));
            d.vel = d.vel.max(dvx.hypot(dvy) / s.speed);
            let dw = x.get(ra, c(x, "omegaz")) - y.get(rb, c(y, "omegaz"));
            d.spin = d.spin.max(dw.abs() / s.spin);
            if forces {
                let dfx = x.get(ra, c(x, "fx")) - y.get(rb, c(y, "fx"));
                let dfy = x.get(ra, c(x, "fy")) - y.get(rb, c(y, "fy"));
                let dt = x.get(ra, c(x, "tqz")) - y.get(rb, c(y, "tqz"));
                d.force = d
                    .force
                    .max(dfx.hypot(dfy) / s.force)
                    .max(dt.abs() / (s.force * 0.5 * s.length));
            }
        }
        max.max_with(&d);
        out.push(d);
    }
    Comparison { frames: out, max }
}

/// Run a scene given as text (written to `dir/scene.toml`) natively and in
/// `engine`; returns the scene path.
pub fn run_both_text(text: &str, engine: &str, dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).expect("mkdir");
    let p = dir.join("scene.toml");
    std::fs::write(&p, text).expect("write scene");
    run_native(&p, &dir.join("native"));
    run_reference(&p, engine, &dir.join(engine));
    p
}
