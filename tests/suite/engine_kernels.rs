//! The native engine's kernel paths give the same bits: the widest this
//! host has, AVX2 only (`GRANFLOW_NO_AVX512`) and scalar
//! (`GRANFLOW_SCALAR`), at 1 and 2 threads. On a host without AVX-512 the
//! first two are the same path, and the test still compares it with the
//! scalar code.

/// A sheared layer of 3,000 grains: above the parallel pair threshold, so
/// the parallel passes and their vector kernels run.
const SHEARED_3000: &str = r#"
name = "sheared-3000"
dt = 1e-4
seed = 7
[box]
lx = 80.0
ly = 46.0
[grains]
count = 3000
velocity = 0.5
[[plates]]
name = "bottom"
y = 0.5
diameter = 1.0
drive_x = { mode = "force", per_delta = -1600.0 }
drive_y = { mode = "fixed" }
[[plates]]
name = "top"
y = 45.4
diameter = 1.0
drive_x = { mode = "force", per_delta = 1600.0 }
drive_y = { mode = "force", force = -1600.0 }
[[protocol]]
kind = "hold"
duration = 0.05
delta = 0.3
dump_every = 100
"#;

fn run(scene: &std::path::Path, out: &std::path::Path, threads: usize, env: Option<&str>) {
    let mut cmd = crate::common::granflow();
    if let Some(k) = env {
        cmd.env(k, "1");
    }
    cmd.args(["--threads", &threads.to_string(), "run", "--quiet"])
        .arg(scene)
        .arg("--out")
        .arg(out)
        .assert()
        .success();
}

#[test]
fn avx512_avx2_and_scalar_kernels_write_the_same_bytes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = dir.path().join("sheared.toml");
    std::fs::write(&scene, SHEARED_3000).expect("write scene");
    let mut outs = Vec::new();
    for (name, env) in [
        ("widest", None),
        ("avx2", Some("GRANFLOW_NO_AVX512")),
        ("scalar", Some("GRANFLOW_SCALAR")),
    ] {
        for threads in [1, 2] {
            let out = dir.path().join(format!("{name}-{threads}"));
            run(&scene, &out, threads, env);
            outs.push((format!("{name} at {threads} threads"), out));
        }
    }
    for f in ["grains.dump", "contacts.dump", "thermo.txt"] {
        let first = std::fs::read(outs[0].1.join(f)).expect("read");
        assert!(!first.is_empty(), "{f} is empty");
        for (name, out) in &outs[1..] {
            let other = std::fs::read(out.join(f)).expect("read");
            assert!(first == other, "{f}: {name} differs from {}", outs[0].0);
        }
    }
}
