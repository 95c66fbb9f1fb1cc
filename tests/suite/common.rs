//! Shared helpers of the integration tests (the library of the suite's
//! package, tests/Cargo.toml): the repository's paths, the binary,
//! reference-engine availability (skip or fail), running both engines
//! through the CLI, and per-frame trajectory comparison of two dumps.

use std::path::{Path, PathBuf};

use assert_cmd::Command;
pub use granflow::dump::reader::{read_all, Frame};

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

/// Repository root: the parent of this package's directory (tests/).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// `rel`, a path relative to the repository root.
pub fn repo(rel: &str) -> PathBuf {
    root().join(rel)
}

/// target/release/granflow, beside the directory of this test binary
/// (target/release/deps/). `cargo test --release` from the workspace
/// builds it, for the root package's tests/cli.rs; the suite alone (`-p
/// granflow-suite`) neither builds nor rebuilds it, so a binary missing or
/// older than a file under src/ stops the test with the command to run.
pub fn bin() -> PathBuf {
    static CHECKED: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    CHECKED
        .get_or_init(|| {
            let exe = std::env::current_exe().expect("path of the test binary");
            let path = exe
                .parent()
                .and_then(Path::parent)
                .expect("the test binary is in target/<profile>/deps/")
                .join(format!("granflow{}", std::env::consts::EXE_SUFFIX));
            let hint = "run `cargo test --release` from the repository root, which builds \
                        it, or `cargo build --release` before `-p granflow-suite`";
            let built = std::fs::metadata(&path)
                .and_then(|m| m.modified())
                .unwrap_or_else(|_| panic!("{} is not built: {hint}", path.display()));
            if let Some(src) = newest_under(&root().join("src")).filter(|(t, _)| *t > built) {
                panic!(
                    "{} is older than {}: {hint}",
                    path.display(),
                    src.1.display()
                );
            }
            path
        })
        .clone()
}

/// The most recently modified file under `dir`, with its time.
fn newest_under(dir: &Path) -> Option<(std::time::SystemTime, PathBuf)> {
    let mut newest: Option<(std::time::SystemTime, PathBuf)> = None;
    for e in std::fs::read_dir(dir).ok()?.flatten() {
        let p = e.path();
        let found = if p.is_dir() {
            newest_under(&p)
        } else {
            e.metadata().and_then(|m| m.modified()).ok().map(|t| (t, p))
        };
        if let Some(f) = found.filter(|f| newest.as_ref().is_none_or(|n| f.0 > n.0)) {
            newest = Some(f);
        }
    }
    newest
}

/// Path of a scene under `scenes/`.
pub fn scene(rel: &str) -> PathBuf {
    root().join("scenes").join(rel)
}

/// The CLI, run in the repository root (scene paths are relative to it).
pub fn granflow() -> Command {
    let mut c = Command::new(bin());
    c.current_dir(root());
    c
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

#[allow(unused_imports)]
pub use granflow::compare::trajectory::{Comparison, Diff};

/// Compare the grain dumps of `dir/native` and `dir/<engine>` frame by frame
/// (forces included), x periodic with length `lx`.
pub fn compare_dir(dir: &Path, engine: &str, lx: f64) -> Comparison {
    compare_grains(
        &dir.join("native/grains.dump"),
        &dir.join(engine).join("grains.dump"),
        lx,
        true,
    )
}

/// Run `scene` natively and in `engine` into `dir/native` and `dir/<engine>`
/// and compare their grain dumps.
pub fn run_both(scene: &Path, engine: &str, dir: &Path) -> Comparison {
    let sc = granflow::scene::Scene::load(scene).expect("scene");
    run_native(scene, &dir.join("native"));
    run_reference(scene, engine, &dir.join(engine));
    compare_dir(dir, engine, sc.domain.lx)
}

/// The deterministic-tier assertion: scene `rel` (under scenes/) agrees
/// with `engine` to `tol` in positions, velocities, spins and forces over
/// every dump frame (skipped or failed by [`require`] without the binary).
pub fn assert_agreement(rel: &str, engine: &str, tol: f64) {
    let binary = granflow::reference::Engine::parse(engine)
        .expect("engine name")
        .binary();
    if !require(binary, &format!("{engine} agreement on {rel}")) {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let c = run_both(&scene(rel), engine, tmp.path());
    let m = c.max;
    eprintln!(
        "{rel}: {} frames; max relative difference: position {:.2e}, velocity {:.2e}, spin {:.2e}, force {:.2e}",
        c.frames.len(),
        m.pos,
        m.vel,
        m.spin,
        m.force
    );
    assert!(
        m.kinematic() <= tol,
        "{rel}: kinematic difference {:.3e} > {tol:e}: {m:?}",
        m.kinematic()
    );
    assert!(
        m.force <= tol,
        "{rel}: force difference {:.3e} > {tol:e}: {m:?}",
        m.force
    );
}

/// Compare two grain dumps (panics with the reason on a mismatch).
pub fn compare_grains(a: &Path, b: &Path, lx: f64, forces: bool) -> Comparison {
    granflow::compare::trajectory::compare_grains(a, b, lx, forces)
        .unwrap_or_else(|e| panic!("{e}"))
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

/// The stiff/extreme suite's sheared cell (tests/suite/stability.rs and
/// tests/suite/lammps_extreme.rs): 120 grains between two plates 10.5 d apart
/// under `p_ext`, settled `settle` τ and sheared at δ = 0.3 for `hold` τ,
/// with `frames` dumps and thermo lines over the run and `grains` /
/// `contact` keys spliced in.
pub fn sheared_cell(
    dt: f64,
    settle: f64,
    hold: f64,
    p_ext: f64,
    frames: f64,
    grains: &str,
    contact: &str,
) -> String {
    let every = ((settle + hold) / dt / frames).round();
    format!(
        r#"dt = {dt:e}
seed = 3
p_ext = {p_ext:?}
[box]
lx = 16.0
ly = 12.0
[grains]
count = 120
velocity = 0.5
{grains}
[contact]
{contact}
[[plates]]
name = "bottom"
y = 0.5
diameter = 1.0
drive_x = {{ mode = "force", shear = -1.0 }}
drive_y = {{ mode = "fixed" }}
[[plates]]
name = "top"
y = 11.0
diameter = 1.0
drive_x = {{ mode = "force", shear = 1.0 }}
drive_y = {{ mode = "force", pressure = -1.0 }}
[[protocol]]
kind = "settle"
duration = {settle:?}
[[protocol]]
kind = "hold"
delta = 0.3
duration = {hold:?}
dump_every = {every}
thermo_every = {every}
"#
    )
}

/// The contact pairs of a contact frame, each with the lower id first,
/// sorted: the set of contacts, whatever order an engine lists them in.
pub fn contact_pairs(f: &granflow::dump::Frame) -> Vec<(u64, u64)> {
    let (a, b) = (f.col("id1").expect("id1"), f.col("id2").expect("id2"));
    let mut v: Vec<(u64, u64)> = (0..f.rows)
        .map(|k| {
            let (i, j) = (f.get(k, a) as u64, f.get(k, b) as u64);
            (i.min(j), i.max(j))
        })
        .collect();
    v.sort_unstable();
    v
}
