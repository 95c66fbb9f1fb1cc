//! The record build id (docs/performance.md, "Reuse of finished runs"): an
//! FNV-1a hash of every source file under src/ that can change a run record
//! (all but those build/record_sources.rs lists), Cargo.lock, the compiler's
//! version and the build profile, passed to the library as
//! `GRANFLOW_RECORD_BUILD`. A validation reuses a finished run only when
//! this id is the one that made it.

use std::path::{Path, PathBuf};
use std::process::Command;

include!("build/record_sources.rs");

/// FNV-1a 64, as `checkpoint::fnv1a`, fed in pieces.
struct Fnv(u64);

impl Fnv {
    fn feed(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
        // a separator, so that ("ab", "c") and ("a", "bc") differ
        self.0 = (self.0 ^ 0xff).wrapping_mul(0x0100_0000_01b3);
    }
}

/// Every file under `dir`, as paths with `/` separators.
fn files(dir: &Path, out: &mut Vec<String>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p: PathBuf = e.path();
        if p.is_dir() {
            files(&p, out);
        } else {
            out.push(p.to_string_lossy().replace('\\', "/"));
        }
    }
}

/// The repository root, relative to the package being built: granflow's
/// manifest sits there, granflow-unit-tests' (which compiles the same
/// ../src/lib.rs with its unit tests) one directory below.
fn root() -> &'static Path {
    match std::env::var("CARGO_PKG_NAME").as_deref() {
        Ok("granflow-unit-tests") => Path::new(".."),
        _ => Path::new("."),
    }
}

fn main() {
    let root = root();
    let at = |p: &str| root.join(p).to_string_lossy().replace('\\', "/");
    println!("cargo:rerun-if-changed={}", at("Cargo.lock"));
    println!("cargo:rerun-if-changed={}", at("build.rs"));
    println!("cargo:rerun-if-changed={}", at("build/record_sources.rs"));
    let mut h = Fnv(0xcbf2_9ce4_8422_2325);
    let mut found = Vec::new();
    files(&root.join("src"), &mut found);
    // the sources as named from the root ("src/..."), whichever package builds
    let prefix = at("");
    let mut sources: Vec<&str> = found
        .iter()
        .map(|s| s.strip_prefix(&prefix).unwrap_or(s))
        .collect();
    sources.sort();
    NOT_IN_RECORDS.iter().for_each(|x| h.feed(x.as_bytes()));
    for s in sources.into_iter().filter(|s| !not_in_records(s)) {
        // each file, not the directory: an edit of an excluded file (the
        // CLI in src/bin) must not rerun this script, since a rerun
        // rebuilds the library (a new module needs an edit of its parent)
        println!("cargo:rerun-if-changed={}", at(s));
        h.feed(s.as_bytes());
        h.feed(&std::fs::read(at(s)).unwrap_or_default());
    }
    // the dependencies' versions (Cargo.lock sits beside Cargo.toml)
    h.feed(&std::fs::read(at("Cargo.lock")).unwrap_or_default());
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let version = Command::new(rustc).arg("-V").output().map(|o| o.stdout);
    h.feed(&version.unwrap_or_default());
    for var in ["PROFILE", "OPT_LEVEL", "TARGET", "CARGO_CFG_TARGET_FEATURE"] {
        h.feed(std::env::var(var).unwrap_or_default().as_bytes());
    }
    println!("cargo:rustc-env=GRANFLOW_RECORD_BUILD={:016x}", h.0);
    // where the unit tests find the repository's scenes, from either package
    let abs = std::fs::canonicalize(root).unwrap_or_else(|_| root.to_path_buf());
    println!("cargo:rustc-env=GRANFLOW_REPO_ROOT={}", abs.display());
}
