//! The module rules that the crate's docs state, checked on the source text:
//! the codemap of `src/lib.rs` names every module; the theory reaches into
//! the rest of the crate only through the three items `src/theory/mod.rs`
//! lists; only `src/math.rs` defines vector types and cross products; the
//! engine does no I/O and never sees TOML; the measurement never names a
//! reference engine's module (ARCHITECTURE.md, "Invariants").

use std::fs;
use std::path::{Path, PathBuf};

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The `.rs` files under `dir`, recursively, sorted.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).expect("read source dir") {
            let p = e.expect("dir entry").path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The code lines of a file: comments and the unit-test module (a
/// `#[cfg(test)]` followed by `mod`, which runs to the end of the file) cut.
fn code_lines(path: &Path) -> Vec<(usize, String)> {
    let text = fs::read_to_string(path).expect("read source");
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let t = line.trim_start();
        if t == "#[cfg(test)]"
            && lines[i + 1..]
                .iter()
                .find(|l| !l.trim().is_empty())
                .is_some_and(|l| l.trim_start().starts_with("mod "))
        {
            break;
        }
        if t.starts_with("//") {
            continue;
        }
        out.push((i + 1, line.to_string()));
    }
    out
}

fn rel(p: &Path) -> String {
    p.strip_prefix(src().parent().unwrap())
        .unwrap_or(p)
        .display()
        .to_string()
}

#[test]
fn lib_codemap_names_every_module() {
    let lib = fs::read_to_string(src().join("lib.rs")).expect("lib.rs");
    let declared: Vec<&str> = lib
        .lines()
        .filter_map(|l| l.strip_prefix("pub mod "))
        .map(|l| l.trim_end_matches(';'))
        .collect();
    let doc: String = lib
        .lines()
        .filter(|l| l.starts_with("//!"))
        .collect::<Vec<_>>()
        .join("\n");
    for m in &declared {
        assert!(
            doc.contains(&format!("[`{m}`]")),
            "src/lib.rs declares `{m}` but its codemap does not name it"
        );
    }
    for e in fs::read_dir(src()).expect("src") {
        let p = e.expect("entry").path();
        let name = p.file_stem().unwrap().to_string_lossy().to_string();
        if name == "lib" || name == "bin" {
            continue;
        }
        assert!(
            declared.contains(&name.as_str()),
            "src/{name} is not a module of src/lib.rs"
        );
    }
}

#[test]
fn theory_uses_only_the_listed_crate_items() {
    const ALLOWED: [&str; 3] = [
        "crate::plot",
        "crate::dump::writer::refuse_non_regular",
        "crate::rng::SplitMix64",
    ];
    for f in rust_files(&src().join("theory")) {
        for (n, line) in code_lines(&f) {
            let mut rest = line.as_str();
            while let Some(at) = rest.find("crate::") {
                let tail = &rest[at..];
                assert!(
                    ALLOWED.iter().any(|a| tail.starts_with(a)),
                    "{}:{n}: `{}` is not one of the crate items src/theory/mod.rs lists",
                    rel(&f),
                    line.trim()
                );
                rest = &tail["crate::".len()..];
            }
        }
    }
}

#[test]
fn only_math_defines_vector_types_and_cross_products() {
    const DEFINITIONS: [&str; 6] = [
        "Vector2<",
        "Vector3<",
        "type Vector ",
        "type AngVector",
        "fn cross(",
        "fn ang_cross(",
    ];
    for f in rust_files(&src()) {
        if f.ends_with("math.rs") {
            continue;
        }
        for (n, line) in code_lines(&f) {
            for d in DEFINITIONS {
                assert!(
                    !line.contains(d),
                    "{}:{n}: `{d}` belongs in src/math.rs",
                    rel(&f)
                );
            }
        }
    }
}

#[test]
fn engine_does_no_io_and_never_sees_toml() {
    const FORBIDDEN: [&str; 9] = [
        "std::fs",
        "std::io",
        "std::net",
        "File::",
        "println!",
        "eprintln!",
        "print!(",
        "toml",
        "scene::file",
    ];
    for f in rust_files(&src().join("engine")) {
        for (n, line) in code_lines(&f) {
            for d in FORBIDDEN {
                assert!(
                    !line.contains(d),
                    "{}:{n}: `{d}` in the engine (it does no I/O and reads no TOML)",
                    rel(&f)
                );
            }
        }
    }
}

#[test]
fn measurement_never_names_a_reference_engine() {
    for f in rust_files(&src().join("measure")) {
        for (n, line) in code_lines(&f) {
            assert!(
                !line.contains("reference::"),
                "{}:{n}: the measurement reads frames, not a reference engine's module",
                rel(&f)
            );
        }
    }
}
