//! The module rules that the crate's docs state, checked on the source text:
//! the codemap of `src/lib.rs` names every module; the theory reaches into
//! the rest of the crate only through the three items `src/theory/mod.rs`
//! lists; only `src/math.rs` defines vector types and cross products; the
//! engine does no I/O and never sees TOML; the measurement never names a
//! reference engine's module; no source that makes run records names a
//! module build/record_sources.rs leaves out of the record build id
//! (ARCHITECTURE.md, "Invariants").

use std::fs;
use std::path::{Path, PathBuf};

fn src() -> PathBuf {
    crate::common::root().join("src")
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

include!("../../build/record_sources.rs");

/// The modules of [`NOT_IN_RECORDS`] as (parent, name): `src/compare/golden.rs`
/// is ("compare", "golden"), `src/calibrate/` ("crate", "calibrate").
fn modules_not_in_records() -> Vec<(String, String)> {
    NOT_IN_RECORDS
        .iter()
        .filter_map(|p| {
            let p = p
                .strip_prefix("src/")?
                .trim_end_matches('/')
                .trim_end_matches(".rs");
            match p.rsplit_once('/') {
                Some((parent, name)) => Some((parent.to_string(), name.to_string())),
                None => (p != "bin").then(|| ("crate".to_string(), p.to_string())),
            }
        })
        .collect()
}

/// The (parent, child) module pairs a file's code names in paths
/// (`crate::plot`, `super::golden` (parent: the file's directory),
/// `compare::{analysis, suite}`, `golden::load` in compare/mod.rs), with
/// `granflow` and `crate` alike. Glob imports are not followed.
fn named_modules(f: &Path) -> Vec<(String, String)> {
    let code: String = code_lines(f).into_iter().map(|(_, l)| l + " ").collect();
    let dir = f
        .parent()
        .and_then(|d| d.file_name())
        .map_or(String::new(), |d| d.to_string_lossy().to_string());
    // the module this file is: `crate` for lib.rs, its directory for a mod.rs
    let here = match f.file_stem().map(|s| s.to_string_lossy().to_string()) {
        Some(s) if s == "lib" => "crate".to_string(),
        Some(s) if s == "mod" => dir.clone(),
        Some(s) => s,
        None => String::new(),
    };
    let ident = |s: &str| {
        s.trim_start()
            .split(|c: char| !(c.is_alphanumeric() || c == '_'))
            .next()
            .unwrap_or("")
            .to_string()
    };
    let mut out = Vec::new();
    let mut rest = code.as_str();
    while let Some(at) = rest.find("::") {
        let before = &rest[..at];
        let parent = before
            .rsplit(|c: char| !(c.is_alphanumeric() || c == '_'))
            .next()
            .unwrap_or("");
        // a path's first segment (not after `::`) may be a child module of
        // this file's module (`golden::load` in compare/mod.rs)
        if !before[..before.len() - parent.len()].ends_with("::") {
            out.push((here.clone(), parent.to_string()));
        }
        let parent = match parent {
            "granflow" => "crate".to_string(),
            "super" if here == dir => f
                .parent()
                .and_then(Path::parent)
                .and_then(Path::file_name)
                .map_or("crate".into(), |d| {
                    if d == "src" {
                        "crate".into()
                    } else {
                        d.to_string_lossy().to_string()
                    }
                }),
            "super" => dir.clone(),
            "self" => here.clone(),
            p => p.to_string(),
        };
        let after = &rest[at + 2..];
        if let Some(group) = after.strip_prefix('{') {
            let inner = group.split('}').next().unwrap_or("");
            out.extend(inner.split(',').map(|item| (parent.clone(), ident(item))));
        } else {
            out.push((parent, ident(after)));
        }
        rest = after;
    }
    out
}

#[test]
fn every_record_source_leaves_the_excluded_modules_alone() {
    let root = src().parent().unwrap().to_path_buf();
    let excluded = modules_not_in_records();
    assert!(
        excluded.contains(&("compare".into(), "analysis".into())),
        "{excluded:?}"
    );
    let skipped = |f: &Path| not_in_records(&rel(f));
    let mut checked = 0;
    for f in rust_files(&src()).into_iter().filter(|f| !skipped(f)) {
        for m in named_modules(&f) {
            assert!(
                !excluded.contains(&m),
                "{} names `{}::{}`, which build/record_sources.rs lists as never \
                 making a run record: the record build id would miss a change \
                 to it (list fewer files there, or move the code)",
                f.strip_prefix(&root).unwrap_or(&f).display(),
                m.0,
                m.1
            );
        }
        checked += 1;
    }
    assert!(checked > 40, "only {checked} record sources found");
    // the check sees the ways a path names a module
    let probe = tempfile::tempdir().expect("tempdir");
    let compare = probe.path().join("compare");
    fs::create_dir(&compare).expect("dir");
    let f = compare.join("x.rs");
    fs::write(
        &f,
        "use super::{golden, suite};\nuse granflow::plot::Chart;\n// crate::calibrate\n",
    )
    .expect("write");
    let named = named_modules(&f);
    let m = compare.join("mod.rs");
    fs::write(&m, "pub use relax::fit_step;\n").expect("write");
    assert!(named_modules(&m).contains(&("compare".into(), "relax".into())));
    assert!(
        named.contains(&("compare".into(), "golden".into())),
        "{named:?}"
    );
    assert!(
        named.contains(&("crate".into(), "plot".into())),
        "{named:?}"
    );
    assert!(
        !named.contains(&("crate".into(), "calibrate".into())),
        "comments are not code: {named:?}"
    );
}

/// A manifest's `[dependencies]` and `[features]` tables.
fn dependency_tables(manifest: &str) -> (toml::Value, toml::Value) {
    let path = crate::common::root().join(manifest);
    let text = fs::read_to_string(&path).expect("manifest");
    let doc: toml::Table = toml::from_str(&text).expect("manifest parses");
    let table = |k: &str| {
        doc.get(k)
            .cloned()
            .unwrap_or(toml::Value::Table(Default::default()))
    };
    (table("dependencies"), table("features"))
}

/// unit-tests/ compiles src/lib.rs with its unit tests: it must depend on
/// the library's crates with the library's versions and features, or the
/// tests would run against other code than the library's (and cargo
/// would build those crates twice).
#[test]
fn unit_test_package_has_the_library_dependencies() {
    let lib = dependency_tables("Cargo.toml");
    let unit = dependency_tables("unit-tests/Cargo.toml");
    assert_eq!(
        unit.0, lib.0,
        "unit-tests/Cargo.toml [dependencies] must equal Cargo.toml's"
    );
    assert_eq!(
        unit.1, lib.1,
        "unit-tests/Cargo.toml [features] must equal Cargo.toml's"
    );
    let text =
        fs::read_to_string(crate::common::root().join("unit-tests/Cargo.toml")).expect("manifest");
    assert!(
        text.contains("path = \"../src/lib.rs\""),
        "unit-tests must compile the library's own source"
    );
}
