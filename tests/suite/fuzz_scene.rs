//! Fuzzing of the scene parser and validator with proptest (docs/stability.md): random
//! byte strings and random mutations of the shipped scenes never panic.
//! Scenes that validate are also built (initial placement) and stepped a few
//! times when small. Inputs that once found a bug live in `tests/corpus/`
//! and are replayed by `corpus_inputs_do_not_panic`.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use granflow::engine::System;
use granflow::scene::{derived, GrainSet, Placement, Scene};
use proptest::prelude::*;

const SHIPPED: &[&str] = &[
    include_str!("../../scenes/couette.toml"),
    include_str!("../../scenes/thick-layer.toml"),
    include_str!("../../scenes/verify/head-on.toml"),
    include_str!("../../scenes/verify/wall-bounce.toml"),
    include_str!("../../scenes/verify/rolling.toml"),
    include_str!("../../scenes/verify/oblique.toml"),
];

/// Values that tend to break validation: signs, zero, extremes, non-finite.
const INTERESTING: &[&str] = &[
    "0",
    "-1",
    "1",
    "0.0",
    "-0.0",
    "1e-300",
    "1e300",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "-inf",
    "18446744073709551615",
    "9999999999",
    "0.5",
    "2",
    "1e-9",
    "true",
    "\"\"",
    "[]",
    "{}",
];

/// Parse, validate, and exercise a scene that validates. Must not panic.
fn exercise(text: &str) {
    let path = Path::new("fuzz-input.toml");
    let Ok(sc) = Scene::from_toml(text, path) else {
        return;
    };
    let _ = derived::contact_report(&sc);
    let _ = derived::timestep_warnings(&sc);
    let _ = derived::memory_estimate(&sc);
    let _ = sc.total_steps();
    let small = sc.total_grains() <= 600;
    let placeable = match &sc.grains {
        GrainSet::Generated { placement, .. } => *placement == Placement::Lattice,
        GrainSet::Listed(_) => true,
    };
    if small && placeable {
        if let Ok(mut sys) = System::new(&sc) {
            sys.setup(sc.segments.first().map_or(0.0, |s| s.delta));
            for _ in 0..3 {
                sys.step();
            }
            let _ = granflow::run::check_state(&sys, &sc);
        }
    }
}

fn no_panic(text: &str) -> Result<(), String> {
    catch_unwind(AssertUnwindSafe(|| exercise(text))).map_err(|e| {
        let msg = e
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        format!("panic {msg:?} on input:\n{text}")
    })
}

#[derive(Debug, Clone)]
enum Mutation {
    /// Replace the n-th number in the text by an interesting value.
    Number(usize, usize),
    /// Overwrite a byte.
    Byte(usize, u8),
    /// Delete a range.
    Delete(usize, usize),
    /// Insert an interesting token or a line of a shipped scene.
    Insert(usize, usize),
    /// Duplicate a line.
    DupLine(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        8 => (any::<usize>(), 0..INTERESTING.len()).prop_map(|(a, b)| Mutation::Number(a, b)),
        1 => (any::<usize>(), any::<u8>()).prop_map(|(a, b)| Mutation::Byte(a, b)),
        1 => (any::<usize>(), 1usize..40).prop_map(|(a, b)| Mutation::Delete(a, b)),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::Insert(a, b)),
        1 => any::<usize>().prop_map(Mutation::DupLine),
    ]
}

/// Byte offsets of number-like tokens.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts =
            b[i].is_ascii_digit() || (b[i] == b'-' && i + 1 < b.len() && b[i + 1].is_ascii_digit());
        if starts && (i == 0 || !b[i - 1].is_ascii_alphanumeric() && b[i - 1] != b'_') {
            let s = i;
            i += 1;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b"+-._".contains(&b[i])) {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

fn apply(text: &str, m: &Mutation) -> String {
    let mut bytes = text.as_bytes().to_vec();
    let n = bytes.len().max(1);
    match *m {
        Mutation::Number(k, v) => {
            let nums = numbers(text);
            if nums.is_empty() {
                return text.to_string();
            }
            let (s, e) = nums[k % nums.len()];
            bytes.splice(s..e, INTERESTING[v].bytes());
        }
        Mutation::Byte(at, b) => {
            if !bytes.is_empty() {
                bytes[at % n] = b;
            }
        }
        Mutation::Delete(at, len) => {
            let s = at % n;
            let e = (s + len).min(bytes.len());
            bytes.drain(s.min(e)..e);
        }
        Mutation::Insert(at, what) => {
            let lines: Vec<&str> = SHIPPED.iter().flat_map(|s| s.lines()).collect();
            let token = if what % 2 == 0 {
                INTERESTING[what / 2 % INTERESTING.len()].to_string()
            } else {
                format!("\n{}\n", lines[what / 2 % lines.len()])
            };
            let s = (at % n).min(bytes.len());
            bytes.splice(s..s, token.into_bytes());
        }
        Mutation::DupLine(k) => {
            let lines: Vec<&str> = text.lines().collect();
            if !lines.is_empty() {
                let l = lines[k % lines.len()];
                return format!("{text}\n{l}\n");
            }
        }
    }
    String::from_utf8_lossy(&bytes).into_owned()
}

/// 2000 cases per property from a fixed seed (CI is reproducible); set
/// `FUZZ_CASES` and `FUZZ_SEED` for a longer or different campaign.
fn config() -> ProptestConfig {
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<u64>().ok());
    ProptestConfig {
        cases: env("FUZZ_CASES").unwrap_or(2000) as u32,
        rng_seed: proptest::test_runner::RngSeed::Fixed(env("FUZZ_SEED").unwrap_or(8)),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let text = String::from_utf8_lossy(&bytes);
        prop_assert!(no_panic(&text).is_ok(), "{}", no_panic(&text).unwrap_err());
    }

    #[test]
    fn random_tables_of_known_keys_never_panic(
        lines in proptest::collection::vec(
            (0..SHIPPED.len(), any::<usize>(), proptest::option::of(0..INTERESTING.len())),
            0..40,
        )
    ) {
        // lines of shipped scenes in random order, some values replaced
        let mut text = String::new();
        for (s, l, v) in lines {
            let src: Vec<&str> = SHIPPED[s].lines().collect();
            let line = src[l % src.len()];
            match (v, line.split_once('=')) {
                (Some(v), Some((k, _))) => text.push_str(&format!("{k}= {}\n", INTERESTING[v])),
                _ => {
                    text.push_str(line);
                    text.push('\n');
                }
            }
        }
        prop_assert!(no_panic(&text).is_ok(), "{}", no_panic(&text).unwrap_err());
    }

    #[test]
    fn mutated_shipped_scenes_never_panic(
        which in 0..SHIPPED.len(),
        muts in proptest::collection::vec(mutation(), 1..6),
    ) {
        let mut text = SHIPPED[which].to_string();
        for m in &muts {
            text = apply(&text, m);
        }
        prop_assert!(no_panic(&text).is_ok(), "{}", no_panic(&text).unwrap_err());
    }
}

#[test]
fn corpus_inputs_do_not_panic() {
    let dir = &crate::common::repo("tests/corpus");
    let mut n = 0;
    for e in std::fs::read_dir(dir).expect("tests/corpus") {
        let p = e.expect("entry").path();
        if p.extension().is_some_and(|x| x == "toml") {
            let text = std::fs::read_to_string(&p).expect("corpus file");
            if let Err(msg) = no_panic(&text) {
                panic!("{}: {msg}", p.display());
            }
            n += 1;
        }
    }
    assert!(n > 0, "empty corpus");
}
