//! Fuzzing of the dump reader with proptest, as tests/suite/fuzz_scene.rs
//! does for the scene parser: random bytes, valid grain and contact dumps
//! (native and LAMMPS column names) cut at every byte, and random line and
//! token mutations (deleted, duplicated or swapped lines, swapped tokens,
//! non-numeric fields, NaN/inf text, huge numbers, wrong counts, missing
//! ITEM headers, duplicate ids, ids of another scene). Properties: the
//! reader never panics; every error names the file and a line (1-based,
//! inside the input) with a message; a cut input parses only to the complete
//! frames before the cut, identical to the originals; frames that parse
//! are rectangular, and the measurement's snapshot of them either works or
//! fails with file and line. Inputs that found a bug live in
//! `tests/corpus/*.dump` and are replayed by `corpus_dumps_fail_cleanly`.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use granflow::dump::reader::{DumpReader, Frame};
use granflow::measure::files::snapshot;
use granflow::Error;
use proptest::prelude::*;

const PATH: &str = "fuzz/grains.dump";

fn header(step: u64, kind: &str, n: usize, cols: &str) -> String {
    format!(
        "ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF {kind}\n{n}\nITEM: BOX BOUNDS pp ff pp\n\
         0.0 10.0\n0.0 10.0\n-0.5 0.5\nITEM: {kind} {cols}\n"
    )
}

/// A native grain dump: three frames of three grains.
fn grain_dump() -> String {
    let cols = granflow::dump::GRAIN_COLUMNS.join(" ");
    let mut s = String::new();
    for (k, step) in [0u64, 100, 200].iter().enumerate() {
        s.push_str(&header(*step, "ATOMS", 3, &cols));
        for i in 1..=3u32 {
            let x = 2.5 * i as f64 + 0.01 * k as f64;
            s.push_str(&format!(
                "{i} 1 {x} 5.0 0.1 -0.25 1.5 0.5 0.7853981633974483 12.5 -3.0e-2 0.0\n"
            ));
        }
    }
    s
}

/// A contact dump: native columns, then LAMMPS compute names (aliased).
fn contact_dump(lammps: bool) -> String {
    let cols = if lammps {
        "c_gf_ids[1] c_gf_ids[2] c_gf_pair[1] c_gf_pair[2] c_gf_pair[3] c_gf_pair[4] c_gf_pair[5] "
            .to_string()
    } else {
        granflow::dump::CONTACT_COLUMNS.join(" ")
    };
    let mut s = String::new();
    for (step, n) in [(0u64, 0usize), (100, 1), (200, 2)] {
        s.push_str(&header(step, "ENTRIES", n, &cols));
        for c in 0..n {
            let (a, b) = (1 + c, 2 + c);
            if lammps {
                s.push_str(&format!("{a} {b} 0.99 12.5 -0.5 0.25 0.559\n"));
            } else {
                s.push_str(&format!("{a} {b} 0.99 12.5 -0.5 0.25 0.559 0.03 0\n"));
            }
        }
    }
    s
}

fn valid_inputs() -> Vec<String> {
    vec![grain_dump(), contact_dump(false), contact_dump(true)]
}

fn read(bytes: &[u8]) -> Vec<Result<Frame, Error>> {
    DumpReader::new(bytes, Path::new(PATH)).collect()
}

/// An error names the file and a line inside the input, with a message.
fn check_error(e: &Error, lines: usize) -> Result<(), String> {
    check_error_in(e, lines, Path::new(PATH))
}

fn check_error_in(e: &Error, lines: usize, path: &Path) -> Result<(), String> {
    match e {
        Error::Dump {
            file,
            line,
            message,
        } => {
            if file != path {
                return Err(format!("error names {file:?}: {e}"));
            }
            if *line == 0 || *line as usize > lines + 1 {
                return Err(format!("line {line} outside 1..={}: {e}", lines + 1));
            }
            if message.len() < 10 {
                return Err(format!("message too short: {e}"));
            }
            Ok(())
        }
        other => Err(format!("not a dump error naming a line: {other}")),
    }
}

fn line_count(bytes: &[u8]) -> usize {
    bytes.split(|&b| b == b'\n').count()
}

/// Parse; no panic; errors well-formed; frames rectangular. Returns the frames.
fn exercise(bytes: &[u8]) -> Result<Vec<Frame>, String> {
    let res = catch_unwind(AssertUnwindSafe(|| read(bytes)))
        .map_err(|_| format!("panic on {:?}", String::from_utf8_lossy(bytes)))?;
    let mut frames = Vec::new();
    for r in res {
        match r {
            Ok(f) => {
                if f.values.len() != f.rows * f.columns.len() {
                    return Err(format!("ragged frame at step {}", f.step));
                }
                frames.push(f);
            }
            Err(e) => check_error(&e, line_count(bytes))?,
        }
    }
    Ok(frames)
}

/// The measurement's snapshot of parsed frames: works, or fails naming the
/// file and a line (duplicate ids, ids of another scene, missing columns).
fn snapshot_ok(grains: &[Frame], contacts: &[Frame], lines: usize) -> Result<(), String> {
    for (g, c) in grains.iter().zip(contacts) {
        let r = catch_unwind(AssertUnwindSafe(|| {
            snapshot(g, c, false, (Path::new(PATH), Path::new(PATH)), false)
        }))
        .map_err(|_| format!("snapshot panicked at step {}", g.step))?;
        if let Err(e) = r {
            check_error(&e, lines)?;
        }
    }
    Ok(())
}

/// The reference-run check (`reference::check::scan`) on the same files,
/// as written in a deck directory, for the three-grain scene of the dumps:
/// no panic; an error names one of the two files and a line.
fn scan_ok(grains: &[u8], contacts: &[u8]) -> Result<(), String> {
    // one directory and scene for all cases (cases run one after another)
    static DIR: std::sync::OnceLock<(tempfile::TempDir, granflow::scene::Scene)> =
        std::sync::OnceLock::new();
    let (tmp, sc) = DIR.get_or_init(|| {
        // in memory where there is a tmpfs: two file writes per case on
        // a disk cost ≈ 5 ms (measured), on /dev/shm microseconds
        let shm = Path::new("/dev/shm");
        let tmp = if shm.is_dir() {
            tempfile::tempdir_in(shm).or_else(|_| tempfile::tempdir())
        } else {
            tempfile::tempdir()
        }
        .expect("tempdir");
        let text = "dt = 1e-4\n[box]\nlx = 10.0\nly = 10.0\n\
                    [[grains.list]]\nx = 2.5\ny = 5.0\n[[grains.list]]\nx = 5.0\ny = 5.0\n\
                    [[grains.list]]\nx = 7.5\ny = 5.0\n[[protocol]]\nkind = \"hold\"\n\
                    duration = 0.02\ndump_every = 100\n";
        let sc =
            granflow::scene::Scene::from_toml(text, &tmp.path().join("s.toml")).expect("scene");
        (tmp, sc)
    });
    let (gp, cp) = (
        tmp.path().join("grains.dump"),
        tmp.path().join("contacts.dump"),
    );
    std::fs::write(&gp, grains).map_err(|e| e.to_string())?;
    std::fs::write(&cp, contacts).map_err(|e| e.to_string())?;
    let r = catch_unwind(AssertUnwindSafe(|| {
        granflow::reference::check::scan(sc, granflow::reference::Engine::Lammps, tmp.path())
    }))
    .map_err(|_| "check::scan panicked".to_string())?;
    match r {
        Ok(_) => Ok(()),
        Err(e) => {
            let lines = line_count(grains).max(line_count(contacts));
            check_error_in(&e, lines, &gp).or_else(|_| check_error_in(&e, lines, &cp))
        }
    }
}

/// Values that break numbers and counts.
const INTERESTING: &[&str] = &[
    "nan",
    "-nan",
    "inf",
    "-inf",
    "1e999",
    "-1e999",
    "18446744073709551615",
    "18446744073709551616",
    "99999999999999999999999",
    "-1",
    "0",
    "1.5",
    "x",
    "",
    "ITEM:",
    "ITEM: TIMESTEP",
    "7",
    "1",
    "2",
    "\u{fffd}",
    "0x10",
];

#[derive(Debug, Clone)]
enum Mutation {
    DeleteLine(usize),
    DupLine(usize),
    SwapLines(usize, usize),
    /// Replace token `t` of line `l` by an interesting value.
    Token(usize, usize, usize),
    /// Swap two tokens of one line.
    SwapTokens(usize, usize, usize),
    /// Delete an `ITEM:` line.
    DropHeader(usize),
    /// Give a data row the id of another row (duplicate id).
    DupId(usize, usize),
    /// Overwrite a byte.
    Byte(usize, u8),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let u = any::<usize>;
    prop_oneof![
        2 => u().prop_map(Mutation::DeleteLine),
        1 => u().prop_map(Mutation::DupLine),
        1 => (u(), u()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        4 => (u(), u(), 0..INTERESTING.len()).prop_map(|(a, b, c)| Mutation::Token(a, b, c)),
        1 => (u(), u(), u()).prop_map(|(a, b, c)| Mutation::SwapTokens(a, b, c)),
        1 => u().prop_map(Mutation::DropHeader),
        1 => (u(), u()).prop_map(|(a, b)| Mutation::DupId(a, b)),
        1 => (u(), any::<u8>()).prop_map(|(a, b)| Mutation::Byte(a, b)),
    ]
}

fn apply(text: &str, m: &Mutation) -> Vec<u8> {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let n = lines.len().max(1);
    let data_rows: Vec<usize> = (0..lines.len())
        .filter(|&k| {
            k > 0 && !lines[k].starts_with("ITEM") && lines[k].split_whitespace().count() > 3
        })
        .collect();
    match *m {
        Mutation::DeleteLine(k) if !lines.is_empty() => {
            lines.remove(k % n);
        }
        Mutation::DupLine(k) if !lines.is_empty() => {
            let l = lines[k % n].clone();
            lines.insert(k % n, l);
        }
        Mutation::SwapLines(a, b) if !lines.is_empty() => lines.swap(a % n, b % n),
        Mutation::Token(l, t, v) if !lines.is_empty() => {
            let mut toks: Vec<String> = lines[l % n]
                .split_whitespace()
                .map(str::to_string)
                .collect();
            if toks.is_empty() {
                lines[l % n] = INTERESTING[v].to_string();
            } else {
                let k = t % toks.len();
                toks[k] = INTERESTING[v].to_string();
                lines[l % n] = toks.join(" ");
            }
        }
        Mutation::SwapTokens(l, a, b) if !lines.is_empty() => {
            let mut toks: Vec<&str> = lines[l % n].split_whitespace().collect();
            if !toks.is_empty() {
                let t = toks.len();
                toks.swap(a % t, b % t);
                lines[l % n] = toks.join(" ");
            }
        }
        Mutation::DropHeader(k) => {
            let items: Vec<usize> = (0..lines.len())
                .filter(|&i| lines[i].starts_with("ITEM:"))
                .collect();
            if !items.is_empty() {
                lines.remove(items[k % items.len()]);
            }
        }
        Mutation::DupId(a, b) if !data_rows.is_empty() => {
            let (ra, rb) = (
                data_rows[a % data_rows.len()],
                data_rows[b % data_rows.len()],
            );
            let id = lines[rb]
                .split_whitespace()
                .next()
                .unwrap_or("1")
                .to_string();
            let rest: Vec<&str> = lines[ra].split_whitespace().skip(1).collect();
            lines[ra] = format!("{id} {}", rest.join(" "));
        }
        Mutation::Byte(at, b) => {
            let mut bytes = text.as_bytes().to_vec();
            if !bytes.is_empty() {
                let k = at % bytes.len();
                bytes[k] = b;
            }
            return bytes;
        }
        _ => {}
    }
    let mut s = lines.join("\n");
    s.push('\n');
    s.into_bytes()
}

/// 3000 cases per property from a fixed seed (0.25 s in all); `FUZZ_CASES` and
/// `FUZZ_SEED` for campaigns.
fn config() -> ProptestConfig {
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<u64>().ok());
    ProptestConfig {
        cases: env("FUZZ_CASES").unwrap_or(3000) as u32,
        rng_seed: proptest::test_runner::RngSeed::Fixed(env("FUZZ_SEED").unwrap_or(8)),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..800)) {
        let r = exercise(&bytes);
        prop_assert!(r.is_ok(), "{}", r.unwrap_err());
    }

    #[test]
    fn random_bytes_after_a_valid_header_never_panic(
        which in 0..3usize,
        cut in any::<usize>(),
        tail in proptest::collection::vec(any::<u8>(), 0..200),
    ) {
        let text = &valid_inputs()[which];
        let mut bytes = text.as_bytes()[..cut % text.len()].to_vec();
        bytes.extend(tail);
        let r = exercise(&bytes);
        prop_assert!(r.is_ok(), "{}", r.unwrap_err());
    }

    #[test]
    fn mutated_dumps_fail_with_file_and_line(
        muts in proptest::collection::vec(mutation(), 1..5),
        which in 0..2usize,
    ) {
        // mutate the grains or the contacts, pair with the other one intact
        let (g, c) = (grain_dump(), contact_dump(false));
        let (mut gb, mut cb) = (g.into_bytes(), c.into_bytes());
        let target = if which == 0 { &mut gb } else { &mut cb };
        for m in &muts {
            *target = apply(&String::from_utf8_lossy(target), m);
        }
        let gf = exercise(&gb);
        prop_assert!(gf.is_ok(), "{}", gf.as_ref().unwrap_err());
        let cf = exercise(&cb);
        prop_assert!(cf.is_ok(), "{}", cf.as_ref().unwrap_err());
        let lines = line_count(&gb).max(line_count(&cb));
        let s = snapshot_ok(&gf.unwrap_or_default(), &cf.unwrap_or_default(), lines);
        prop_assert!(s.is_ok(), "{}", s.unwrap_err());
        let s = scan_ok(&gb, &cb);
        prop_assert!(s.is_ok(), "{}", s.unwrap_err());
    }
}

/// Every prefix of a valid dump: the complete frames before the cut,
/// identical to the originals, or an error naming the file and line.
#[test]
fn cut_dumps_parse_to_complete_frames_only() {
    for text in valid_inputs() {
        let full: Vec<Frame> = read(text.as_bytes())
            .into_iter()
            .collect::<Result<_, _>>()
            .expect("valid input");
        for cut in 0..=text.len() {
            let prefix = &text.as_bytes()[..cut];
            let res = read(prefix);
            let (ok, err): (Vec<_>, Vec<_>) = res.into_iter().partition(|r| r.is_ok());
            let frames: Vec<Frame> = ok.into_iter().map(|r| r.expect("ok")).collect();
            for (a, b) in frames.iter().zip(&full) {
                let same = a.step == b.step
                    && a.rows == b.rows
                    && a.columns == b.columns
                    && a.values
                        .iter()
                        .zip(&b.values)
                        .all(|(x, y)| x.to_bits() == y.to_bits());
                assert!(same, "cut at byte {cut}: frame at step {} differs", a.step);
            }
            let boundary = text[..cut].ends_with('\n')
                && (cut == text.len() || text[cut..].starts_with("ITEM: TIMESTEP"));
            match err.first() {
                None => assert!(
                    boundary || cut == 0,
                    "cut at byte {cut} accepted with {} frames: {:?}",
                    frames.len(),
                    &text[cut.saturating_sub(20)..cut]
                ),
                Some(Err(e)) => {
                    assert!(!boundary, "cut at a frame boundary ({cut}) refused: {e}");
                    if let Err(m) = check_error(e, line_count(prefix)) {
                        panic!("cut at byte {cut}: {m}");
                    }
                }
                Some(Ok(_)) => unreachable!("partitioned"),
            }
        }
    }
}

/// The inputs that found bugs (tests/corpus/*.dump): each is refused with
/// an error naming the file and a line (before the fixes: a silently
/// accepted, wrong frame; an I/O error without line; an allocation abort).
#[test]
fn corpus_dumps_fail_cleanly() {
    let mut n = 0;
    for e in std::fs::read_dir(crate::common::repo("tests/corpus")).expect("tests/corpus") {
        let p = e.expect("entry").path();
        if p.extension().is_some_and(|x| x == "dump") {
            let bytes = std::fs::read(&p).expect("corpus file");
            let res: Vec<Result<Frame, Error>> = catch_unwind(AssertUnwindSafe(|| {
                DumpReader::open(&p).expect("open").collect()
            }))
            .unwrap_or_else(|_| panic!("{}: panic", p.display()));
            let err = res
                .into_iter()
                .find_map(|r| r.err())
                .unwrap_or_else(|| panic!("{}: accepted", p.display()));
            if let Err(m) = check_error_in(&err, line_count(&bytes), &p) {
                panic!("{}: {m}", p.display());
            }
            println!("{}: {err}", p.display());
            n += 1;
        }
    }
    assert!(n >= 3, "corpus has {n} dumps");
}

/// A LAMMPS binary custom dump (format revision 2, docs in src/dump/binary.rs):
/// three frames of three grains with the statistical decks' columns, the
/// second frame's values in two chunks (as two MPI ranks write them), and
/// the byte offsets where frames end.
fn binary_dump() -> (Vec<u8>, Vec<usize>) {
    let cols = "id type x y vx vy omegaz radius mass";
    let mut b = Vec::new();
    let mut ends = Vec::new();
    for (k, step) in [0i64, 100, 200].iter().enumerate() {
        b.extend((-10i64).to_le_bytes());
        b.extend(b"DUMPCUSTOM");
        b.extend(1i32.to_le_bytes());
        b.extend(2i32.to_le_bytes());
        b.extend(step.to_le_bytes());
        b.extend(3i64.to_le_bytes());
        b.extend(0i32.to_le_bytes());
        b.extend([0u8; 24]);
        for v in [0.0f64, 10.0, 0.0, 10.0, -0.5, 0.5] {
            b.extend(v.to_le_bytes());
        }
        b.extend(9i32.to_le_bytes());
        b.extend(0i32.to_le_bytes());
        b.push(0);
        b.extend((cols.len() as i32).to_le_bytes());
        b.extend(cols.as_bytes());
        let rows: Vec<[f64; 9]> = (1..=3)
            .map(|i| {
                let x = 2.5 * i as f64 + 0.01 * k as f64;
                [
                    i as f64,
                    1.0,
                    x,
                    5.0,
                    0.1,
                    -0.25,
                    1.5,
                    0.5,
                    std::f64::consts::FRAC_PI_4,
                ]
            })
            .collect();
        let chunks: Vec<&[[f64; 9]]> = if k == 1 {
            vec![&rows[..1], &rows[1..]]
        } else {
            vec![&rows[..]]
        };
        b.extend((chunks.len() as i32).to_le_bytes());
        for c in chunks {
            b.extend(((c.len() * 9) as i32).to_le_bytes());
            for v in c.iter().flatten() {
                b.extend(v.to_le_bytes());
            }
        }
        ends.push(b.len());
    }
    (b, ends)
}

/// A binary dump's error: a dump error naming the file, no line (a binary
/// file has none), and the byte; or, where the first frame's header is too
/// cut or corrupted to be recognised as binary, the text reader's refusal
/// of a binary file.
fn check_binary_error(e: &Error) -> Result<(), String> {
    match e {
        Error::Dump {
            file,
            line,
            message,
        } if file == Path::new(PATH)
            && ((*line == 0 && message.contains("byte"))
                || message.contains("a binary or corrupted file")) =>
        {
            Ok(())
        }
        other => Err(format!(
            "not a binary dump error naming file and byte: {other}"
        )),
    }
}

/// Parse a binary dump: no panic, errors well-formed, frames rectangular.
fn exercise_binary(bytes: &[u8]) -> Result<Vec<Frame>, String> {
    let res = catch_unwind(AssertUnwindSafe(|| read(bytes)))
        .map_err(|_| format!("panic on {} bytes", bytes.len()))?;
    let mut frames = Vec::new();
    for r in res {
        match r {
            Ok(f) if f.values.len() == f.rows * f.columns.len() => frames.push(f),
            Ok(f) => return Err(format!("ragged frame at step {}", f.step)),
            Err(e) => check_binary_error(&e)?,
        }
    }
    Ok(frames)
}

/// The binary dump reads back to its values, and every prefix parses to
/// the complete frames before the cut (identical) or fails naming the byte;
/// a cut exactly between frames is a shorter, valid dump.
#[test]
fn cut_binary_dumps_parse_to_complete_frames_only() {
    let (bytes, ends) = binary_dump();
    let full = exercise_binary(&bytes).expect("valid");
    assert_eq!(full.len(), 3);
    assert_eq!(full[1].get(2, 2), 7.51);
    assert_eq!(
        full[0].columns.join(" "),
        "id type x y vx vy omegaz radius mass"
    );
    for cut in 0..bytes.len() {
        let res = read(&bytes[..cut]);
        let boundary = cut == 0 || ends.contains(&cut);
        let ok: Vec<&Frame> = res.iter().filter_map(|r| r.as_ref().ok()).collect();
        for (a, b) in ok.iter().zip(&full) {
            assert!(a.values == b.values && a.step == b.step, "cut at {cut}");
        }
        match res.iter().find_map(|r| r.as_ref().err()) {
            None => assert!(
                boundary,
                "cut at byte {cut} accepted with {} frames",
                ok.len()
            ),
            Some(e) => {
                assert!(!boundary, "cut at a frame boundary ({cut}) refused: {e}");
                if let Err(m) = check_binary_error(e) {
                    panic!("cut at byte {cut}: {m}");
                }
                let m = e.to_string();
                assert!(
                    m.contains("truncated") || m.contains("binary"),
                    "cut at {cut}: {m}"
                );
            }
        }
    }
}

proptest! {
    #![proptest_config(config())]

    /// Bytes of a binary dump overwritten at random: no panic, no
    /// allocation from a corrupted count, errors that name the file and
    /// byte, frames that parse are rectangular.
    #[test]
    fn corrupted_binary_dumps_fail_naming_the_byte(
        hits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
    ) {
        let mut bytes = binary_dump().0;
        let n = bytes.len();
        for (at, v) in hits {
            bytes[at % n] = v;
        }
        let r = exercise_binary(&bytes);
        prop_assert!(r.is_ok(), "{}", r.unwrap_err());
    }
}
