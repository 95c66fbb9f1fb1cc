//! Mutated scene files and dumps through the release binary (proptest):
//! truncation, byte flips, NaN/inf and huge numbers in place of values,
//! swapped or removed header columns, removed or duplicated rows and lines.
//! Each case must exit 0 (a result) or 1 with a message naming the file;
//! never a panic (101), an abort or a signal, and never past the timeout (a
//! hang). The library-level fuzzers (tests/suite/fuzz_scene.rs, tests/suite/fuzz_dump.rs)
//! run thousands of cases in-process; these few cases check what the user
//! sees: the exit code and the message of the CLI.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use assert_cmd::Command;

use crate::common::granflow;
use proptest::prelude::*;

/// Longest a refused or measured case may take: a 200-grain, 11-frame run
/// directory measures in ≈ 0.05 s and a scene checks in less; 30 s leaves
/// room for a machine shared with other builds.
const TIMEOUT: Duration = Duration::from_secs(30);

const SCENES: &[&str] = &[
    include_str!("../../scenes/couette.toml"),
    include_str!("../../scenes/verify/head-on.toml"),
    include_str!("../../scenes/verify/wall-bounce.toml"),
];

const EXTREMES: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "-nan",
    "1e300",
    "-1e300",
    "0",
    "-1",
    "1e-300",
    "18446744073709551616",
];

#[derive(Debug, Clone)]
enum Mutation {
    /// Keep the first fraction of the bytes.
    Truncate(f64),
    /// XOR one byte (position as a fraction of the length) with a mask.
    Flip(f64, u8),
    /// Replace the k-th number with an extreme value.
    Extreme(usize, usize),
    /// Delete the k-th line.
    DeleteLine(usize),
    /// Duplicate the k-th line.
    DuplicateLine(usize),
    /// Swap two column names in every `ITEM: ATOMS` / `ITEM: ENTRIES` header.
    SwapColumns(usize, usize),
    /// Remove one column name from every header.
    RemoveColumn(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (0.0..1.0f64).prop_map(Mutation::Truncate),
        (0.0..1.0f64, 1..=255u8).prop_map(|(p, m)| Mutation::Flip(p, m)),
        (any::<usize>(), 0..EXTREMES.len()).prop_map(|(k, e)| Mutation::Extreme(k, e)),
        any::<usize>().prop_map(Mutation::DeleteLine),
        any::<usize>().prop_map(Mutation::DuplicateLine),
        (0..12usize, 0..12usize).prop_map(|(a, b)| Mutation::SwapColumns(a, b)),
        (0..12usize).prop_map(Mutation::RemoveColumn),
    ]
}

/// Byte ranges of the numbers in `text`.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit() && (i == 0 || !b[i - 1].is_ascii_alphanumeric());
        if starts {
            let j = (i..b.len())
                .find(|&j| !(b[j].is_ascii_alphanumeric() || b[j] == b'.' || b[j] == b'-'))
                .unwrap_or(b.len());
            out.push((i, j));
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

fn headers(text: &str, edit: impl Fn(&mut Vec<&str>)) -> String {
    text.split_inclusive('\n')
        .map(|line| {
            for h in ["ITEM: ATOMS", "ITEM: ENTRIES"] {
                if let Some(rest) = line.strip_prefix(h) {
                    let mut cols: Vec<&str> = rest.split_whitespace().collect();
                    edit(&mut cols);
                    return format!("{h} {}\n", cols.join(" "));
                }
            }
            line.to_string()
        })
        .collect()
}

fn apply(text: &str, m: &Mutation) -> Vec<u8> {
    let lines: Vec<&str> = text.split_inclusive('\n').collect();
    match *m {
        Mutation::Truncate(f) => text.as_bytes()[..(f * text.len() as f64) as usize].to_vec(),
        Mutation::Flip(p, mask) => {
            let mut b = text.as_bytes().to_vec();
            let k = ((p * b.len() as f64) as usize).min(b.len().saturating_sub(1));
            if let Some(x) = b.get_mut(k) {
                *x ^= mask;
            }
            b
        }
        Mutation::Extreme(k, e) => {
            let nums = numbers(text);
            if nums.is_empty() {
                return text.as_bytes().to_vec();
            }
            let (a, b) = nums[k % nums.len()];
            format!("{}{}{}", &text[..a], EXTREMES[e], &text[b..]).into_bytes()
        }
        Mutation::DeleteLine(k) => {
            let mut l = lines.clone();
            if !l.is_empty() {
                l.remove(k % lines.len());
            }
            l.concat().into_bytes()
        }
        Mutation::DuplicateLine(k) => {
            let mut l = lines.clone();
            if !l.is_empty() {
                let i = k % lines.len();
                l.insert(i, lines[i]);
            }
            l.concat().into_bytes()
        }
        Mutation::SwapColumns(a, b) => headers(text, |c| {
            if a < c.len() && b < c.len() {
                c.swap(a, b);
            }
        })
        .into_bytes(),
        Mutation::RemoveColumn(a) => headers(text, |c| {
            if a < c.len() {
                c.remove(a);
            }
        })
        .into_bytes(),
    }
}

/// The case ran to an exit of 0, or of 1 with `name` in its message.
fn clean_exit(cmd: &mut Command, name: &str) -> Result<(), TestCaseError> {
    let out = cmd
        .timeout(TIMEOUT)
        .output()
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    let err = String::from_utf8_lossy(&out.stderr);
    match out.status.code() {
        Some(0) => Ok(()),
        Some(1) if err.contains(name) => Ok(()),
        Some(1) => Err(TestCaseError::fail(format!(
            "exit 1 without naming {name}: {err}"
        ))),
        code => Err(TestCaseError::fail(format!(
            "exit {code:?} (panic, abort, signal or timeout): {err}"
        ))),
    }
}

/// A finished run of a 100-grain Couette cell (one recorded hold, 11 frames),
/// made once per test process under the target's temporary directory; each
/// case measures a copy of it.
fn run_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz_cli");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("mkdir");
        let text = SCENES[0];
        let head = &text[..text.find("[[protocol]]").expect("protocol")];
        let scene = head.replace("count = 450", "count = 100")
            + "[[protocol]]\nkind = \"settle\"\nduration = 0.02\n\n\
               [[protocol]]\nkind = \"hold\"\nduration = 0.05\ndelta = 0.2\ndump_every = 50\n";
        let path = dir.join("small.toml");
        std::fs::write(&path, scene).expect("write");
        let out = dir.join("run");
        granflow()
            .args(["run", "--quiet"])
            .arg(&path)
            .arg("--out")
            .arg(&out)
            .assert()
            .success();
        out
    })
}

/// 40 cases per property from a fixed seed (≈ 0.05 s per case; set
/// `FUZZ_CASES` and `FUZZ_SEED` for a campaign).
fn config() -> ProptestConfig {
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<u64>().ok());
    ProptestConfig {
        cases: env("FUZZ_CASES").unwrap_or(40) as u32,
        rng_seed: proptest::test_runner::RngSeed::Fixed(env("FUZZ_SEED").unwrap_or(18)),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn mutated_scenes_exit_cleanly_naming_the_file(
        k in 0..SCENES.len(),
        muts in proptest::collection::vec(mutation(), 1..4),
    ) {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut bytes = SCENES[k].as_bytes().to_vec();
        for m in &muts {
            bytes = apply(&String::from_utf8_lossy(&bytes), m);
        }
        let path = dir.path().join("mutated.toml");
        std::fs::write(&path, &bytes).expect("write");
        // under an address-space limit, so that a mutated count that passes
        // validation is refused by the memory check instead of allocating
        let bin = crate::common::bin();
        let script = format!("ulimit -v 4000000; exec {} check {}", bin.display(), path.display());
        let mut cmd = Command::new("sh");
        cmd.args(["-c", &script]);
        clean_exit(&mut cmd, "mutated.toml")?;
    }

    #[test]
    fn mutated_dumps_exit_cleanly_naming_the_file(
        contacts in any::<bool>(),
        muts in proptest::collection::vec(mutation(), 1..3),
    ) {
        let dir = tempfile::tempdir().expect("tempdir");
        let run = dir.path().join("run");
        std::fs::create_dir(&run).expect("mkdir");
        for f in ["grains.dump", "contacts.dump", "scene.toml", "protocol.json"] {
            std::fs::copy(run_dir().join(f), run.join(f)).expect("copy");
        }
        let name = if contacts { "contacts.dump" } else { "grains.dump" };
        let mut bytes = std::fs::read(run.join(name)).expect("dump");
        for m in &muts {
            bytes = apply(&String::from_utf8_lossy(&bytes), m);
        }
        std::fs::write(run.join(name), &bytes).expect("write");
        // an error may name either dump (frame counts or steps that differ)
        let out = granflow().arg("measure").arg(&run).timeout(TIMEOUT).output().expect("run");
        let err = String::from_utf8_lossy(&out.stderr);
        let named = err.contains("grains.dump") || err.contains("contacts.dump");
        match out.status.code() {
            Some(0) => {}
            Some(1) if named => {}
            code => prop_assert!(false, "exit {code:?}: {err}"),
        }
    }
}
