//! Streaming reader of LAMMPS-format dumps from either engine: per-grain
//! `dump custom` (`ITEM: ATOMS`), text or LAMMPS' binary format (sniffed
//! from the first bytes, [`super::binary`]), and per-contact `dump local`
//! (`ITEM: ENTRIES`). Columns are found by header name; LAMMPS compute
//! columns (`c_gf_pair[2]`, …) are mapped to the native names by an alias
//! table. Values are decimal or C99 hexadecimal floats (`%a`, which the
//! statistical decks write: exact and cheaper for LAMMPS to format). One
//! frame is in memory at a time, so multi-GB dumps read in bounded memory. Malformed or truncated input is an [`Error::Dump`] naming
//! the file and line.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// Aliases of LAMMPS / LIGGGHTS column names to native names (see
/// [`crate::reference::lammps::CONTACT_ALIASES`]).
pub fn default_aliases() -> Vec<(String, String)> {
    crate::reference::lammps::CONTACT_ALIASES
        .iter()
        .chain(crate::reference::lammps::BURST_ALIASES)
        .chain(crate::reference::liggghts::CONTACT_ALIASES)
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect()
}

/// What a frame holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// Per-grain rows (`ITEM: ATOMS`).
    Atoms,
    /// Per-contact rows (`ITEM: ENTRIES`).
    Entries,
}

/// One dump frame: a table of `rows × columns` numbers.
#[derive(Debug, Clone)]
pub struct Frame {
    /// 1-based line of its `ITEM: TIMESTEP` in the file (0 in a binary
    /// dump, which has no lines).
    pub line: u64,
    /// Time step.
    pub step: u64,
    /// Atoms or entries.
    pub kind: FrameKind,
    /// Box bounds (lo, hi) per axis.
    pub bounds: [[f64; 2]; 3],
    /// Column names (after aliasing).
    pub columns: Vec<String>,
    /// Row-major values.
    pub values: Vec<f64>,
    /// Number of rows.
    pub rows: usize,
}

impl Frame {
    /// Index of a column by (native) name.
    pub fn col(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// A contact frame of the two ids alone: an age burst's frame of a
    /// statistical LAMMPS deck ([`super::CONTACT_IDS_DUMP`]).
    pub fn ids_only(&self) -> bool {
        self.columns.len() == 2 && self.col("id1").is_some() && self.col("id2").is_some()
    }

    /// Value at `row`, column index `col`.
    #[inline]
    pub fn get(&self, row: usize, col: usize) -> f64 {
        self.values[row * self.columns.len() + col]
    }

    /// One row.
    pub fn row(&self, row: usize) -> &[f64] {
        let n = self.columns.len();
        &self.values[row * n..(row + 1) * n]
    }

    /// All values of a named column, or `None` if absent.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let c = self.col(name)?;
        Some((0..self.rows).map(|r| self.get(r, c)).collect())
    }
}

/// Streaming frame iterator over a dump file.
#[derive(Debug)]
pub struct DumpReader<R> {
    input: R,
    path: PathBuf,
    line_no: u64,
    line: String,
    aliases: Vec<(String, String)>,
    done: bool,
    finite: bool,
    /// Binary (`*.bin`, sniffed from the first bytes) or text; `None`
    /// until the first frame is read.
    binary: Option<bool>,
    /// Bytes consumed by the binary reader.
    byte: u64,
}

impl DumpReader<BufReader<File>> {
    /// Open a dump file with the default aliases.
    pub fn open(path: &Path) -> Result<Self> {
        let f = File::open(path).map_err(|e| Error::io(path, e))?;
        Ok(Self::new(BufReader::with_capacity(1 << 20, f), path))
    }
}

impl<R: BufRead> DumpReader<R> {
    /// Read from any buffered input; `path` names it in errors.
    pub fn new(input: R, path: &Path) -> Self {
        Self {
            input,
            path: path.to_path_buf(),
            line_no: 0,
            line: String::new(),
            aliases: default_aliases(),
            done: false,
            finite: false,
            binary: None,
            byte: 0,
        }
    }

    /// Refuse NaN and infinite values (an error naming line and column).
    /// Off by default: the output check of a reference run reads dumps to
    /// find and report them (`reference::check`).
    pub fn finite_only(mut self) -> Self {
        self.finite = true;
        self
    }

    /// Replace the alias table (header name → native name).
    pub fn with_aliases(mut self, aliases: Vec<(String, String)>) -> Self {
        self.aliases = aliases;
        self
    }

    fn err(&self, message: impl Into<String>) -> Error {
        Error::Dump {
            file: self.path.clone(),
            line: self.line_no,
            message: message.into(),
        }
    }

    /// Next line into `self.line` (trimmed of the newline); false at EOF.
    /// Both engines end every line with a newline: a last line without one
    /// was cut while being written (its last number may be cut short and
    /// still parse), so it is an error unless it is blank. Bytes that are
    /// not UTF-8 are an error naming the line (not an I/O error).
    fn next_line(&mut self) -> Result<bool> {
        // the line's buffer is reused: read bytes into it, validate in place
        let mut buf = std::mem::take(&mut self.line).into_bytes();
        buf.clear();
        let n = self
            .input
            .read_until(b'\n', &mut buf)
            .map_err(|e| Error::io(&self.path, e))?;
        if n == 0 {
            self.line = String::from_utf8(buf).unwrap_or_default();
            return Ok(false);
        }
        self.line_no += 1;
        let terminated = buf.last() == Some(&b'\n');
        match String::from_utf8(buf) {
            Ok(t) => self.line = t,
            Err(e) => {
                return Err(self.err(format!(
                    "not UTF-8 text at byte {} of the line (a binary or corrupted file?)",
                    e.utf8_error().valid_up_to() + 1
                )))
            }
        }
        while self.line.ends_with('\n') || self.line.ends_with('\r') {
            self.line.pop();
        }
        if !terminated {
            if self.line.trim().is_empty() {
                return Ok(false);
            }
            return Err(self.err(format!(
                "truncated: the last line `{}` has no newline (the file was cut while being \
                 written; `granflow salvage` cuts a killed run's dumps to their last complete \
                 frame)",
                shorten(&self.line)
            )));
        }
        Ok(true)
    }

    fn expect_line(&mut self, what: &str) -> Result<()> {
        if !self.next_line()? {
            return Err(self.err(format!("truncated: end of file where {what} was expected")));
        }
        Ok(())
    }

    fn expect_item(&mut self, prefix: &str) -> Result<()> {
        self.expect_line(prefix)?;
        if !self.line.starts_with(prefix) {
            return Err(self.err(format!(
                "expected `{prefix}`, found `{}`",
                shorten(&self.line)
            )));
        }
        Ok(())
    }

    fn parse_count(&mut self, what: &str) -> Result<u64> {
        self.expect_line(what)?;
        self.line
            .trim()
            .parse::<u64>()
            .map_err(|_| self.err(format!("{what}: not an integer: `{}`", shorten(&self.line))))
    }

    /// The next frame of either format (sniffed once, at the first frame).
    fn read_any(&mut self) -> Result<Option<Frame>> {
        let binary = match self.binary {
            Some(b) => b,
            None => {
                let head = self
                    .input
                    .fill_buf()
                    .map_err(|e| Error::io(&self.path, e))?;
                let b = super::binary::is_binary(head);
                self.binary = Some(b);
                b
            }
        };
        if binary {
            self.read_binary_frame()
        } else {
            self.read_frame()
        }
    }

    /// A frame of a binary dump ([`super::binary`]): its `line` is 0 and
    /// errors name the byte.
    fn read_binary_frame(&mut self) -> Result<Option<Frame>> {
        let mut frames = super::binary::BinaryFrames {
            input: &mut self.input,
            at: self.byte,
        };
        let raw = frames.next_frame();
        self.byte = frames.at;
        let Some(raw) = raw.map_err(|m| self.err(m))? else {
            return Ok(None);
        };
        let columns: Vec<String> = raw.columns.iter().map(|c| self.alias(c)).collect();
        if self.finite {
            if let Some(k) = raw.values.iter().position(|v| !v.is_finite()) {
                let c = k % columns.len();
                return Err(self.err(format!(
                    "non-finite value {} in column {} (`{}`) of the frame at step {}: the run \
                     that wrote it was unstable; measure only finite output",
                    raw.values[k],
                    c + 1,
                    columns[c],
                    raw.step
                )));
            }
        }
        Ok(Some(Frame {
            line: 0,
            step: raw.step,
            kind: FrameKind::Atoms,
            bounds: raw.bounds,
            columns,
            values: raw.values,
            rows: raw.rows,
        }))
    }

    /// The native name of a header column.
    fn alias(&self, c: &str) -> String {
        self.aliases
            .iter()
            .find(|(a, _)| a == c)
            .map_or_else(|| c.to_string(), |(_, n)| n.clone())
    }

    fn read_frame(&mut self) -> Result<Option<Frame>> {
        // skip blank lines between frames
        loop {
            if !self.next_line()? {
                return Ok(None);
            }
            if !self.line.trim().is_empty() {
                break;
            }
        }
        if !self.line.starts_with("ITEM: TIMESTEP") {
            return Err(self.err(format!(
                "expected `ITEM: TIMESTEP`, found `{}`",
                shorten(&self.line)
            )));
        }
        let line = self.line_no;
        let step = self.parse_count("the time step")?;
        self.expect_line("ITEM: NUMBER OF ATOMS/ENTRIES")?;
        let kind = if self.line.starts_with("ITEM: NUMBER OF ATOMS") {
            FrameKind::Atoms
        } else if self.line.starts_with("ITEM: NUMBER OF ENTRIES") {
            FrameKind::Entries
        } else {
            return Err(self.err(format!(
                "expected `ITEM: NUMBER OF ATOMS` or `ENTRIES`, found `{}`",
                shorten(&self.line)
            )));
        };
        let rows = self.parse_count("the row count")? as usize;
        self.expect_item("ITEM: BOX BOUNDS")?;
        let mut bounds = [[0.0; 2]; 3];
        for b in &mut bounds {
            self.expect_line("a box-bounds line")?;
            let mut it = self.line.split_ascii_whitespace();
            for v in b.iter_mut() {
                *v = match it.next().map(str::parse::<f64>) {
                    Some(Ok(x)) => x,
                    _ => return Err(self.err(format!("bad box bounds `{}`", shorten(&self.line)))),
                };
            }
        }
        let header = match kind {
            FrameKind::Atoms => "ITEM: ATOMS",
            FrameKind::Entries => "ITEM: ENTRIES",
        };
        self.expect_item(header)?;
        let columns: Vec<String> = self.line[header.len()..]
            .split_ascii_whitespace()
            .map(|c| self.alias(c))
            .collect();
        if columns.is_empty() {
            return Err(self.err("the column header names no columns"));
        }
        let ncol = columns.len();
        // the count comes from the file: reserve for at most 2^16 rows up
        // front (a corrupted count must not allocate, or overflow, here)
        let mut values = Vec::with_capacity(rows.min(1 << 16) * ncol);
        for r in 0..rows {
            if !self.next_line()? {
                return Err(self.err(format!(
                    "truncated: frame at step {step} has {r} of {rows} rows"
                )));
            }
            if self.line.starts_with("ITEM:") {
                return Err(self.err(format!(
                    "frame at step {step} (line {line}) has {r} rows, fewer than the {rows} its \
                     header announces: `{}` starts the next item",
                    shorten(&self.line)
                )));
            }
            let before = values.len();
            for tok in self.line.split_ascii_whitespace() {
                match parse_value(tok) {
                    Some(x) if self.finite && !x.is_finite() => {
                        let c = values.len() - before;
                        let name = columns.get(c).map_or("?", |s| s.as_str());
                        return Err(self.err(format!(
                            "non-finite value `{}` in column {} (`{name}`) of the frame at step \
                             {step}: the run that wrote it was unstable; measure only finite output",
                            shorten(tok),
                            c + 1
                        )));
                    }
                    Some(x) => values.push(x),
                    None => {
                        let c = values.len() - before;
                        let name = columns.get(c).map_or("?", |s| s.as_str());
                        return Err(self.err(format!(
                            "not a number in column {} (`{name}`): `{}`",
                            c + 1,
                            shorten(tok)
                        )));
                    }
                }
            }
            let got = values.len() - before;
            if got != ncol {
                return Err(self.err(format!(
                    "row has {got} values, the header names {ncol} columns{}",
                    if got < ncol && r + 1 == rows {
                        " (truncated?)"
                    } else {
                        ""
                    }
                )));
            }
        }
        Ok(Some(Frame {
            line,
            step,
            kind,
            bounds,
            columns,
            values,
            rows,
        }))
    }
}

/// A dump value: decimal (Rust's `f64` syntax, also `nan`, `inf`) or a C99
/// hexadecimal float as printed by `%a` (`-0x1.8p+3`, `0x0p+0`, subnormals
/// `0x0.8p-1022`), read exactly. Integers of up to 15 digits (ids, types)
/// and hex floats are read in one pass over the bytes; everything else goes
/// to Rust's parser. The measurement of a LAMMPS run spends most of its time
/// here (docs/performance.md, "Reading the reference engine's dumps").
pub fn parse_value(tok: &str) -> Option<f64> {
    let b = tok.as_bytes();
    let (neg, body) = match b.first() {
        Some(b'-') => (true, &b[1..]),
        _ => (false, b),
    };
    let x = if body.len() > 1 && body[0] == b'0' && body[1] == b'x' {
        parse_hex(&body[2..])?
    } else if !body.is_empty() && body.len() <= 15 && body.iter().all(u8::is_ascii_digit) {
        // < 10^15 < 2^53: the integer is exact as a double
        body.iter().fold(0u64, |m, &c| m * 10 + u64::from(c - b'0')) as f64
    } else {
        return tok.parse().ok();
    };
    Some(if neg { -x } else { x })
}

/// The value of each byte as a hex digit; 16 for every other byte.
const HEX_DIGIT: [u8; 256] = {
    let mut t = [16u8; 256];
    let mut c = 0;
    while c < 10 {
        t[b'0' as usize + c] = c as u8;
        c += 1;
    }
    let mut c = 0;
    while c < 6 {
        t[b'a' as usize + c] = 10 + c as u8;
        t[b'A' as usize + c] = 10 + c as u8;
        c += 1;
    }
    t
};

/// Hex digits of `s` from `k` on into `m`; returns where they end.
fn hex_digits(s: &[u8], mut k: usize, m: &mut u64) -> usize {
    while let Some(&c) = s.get(k) {
        let d = HEX_DIGIT[c as usize];
        if d == 16 {
            break;
        }
        *m = (*m << 4) | u64::from(d);
        k += 1;
    }
    k
}

/// The value of `H[.HHH]p±D` (what follows `[-]0x`), exactly: at most 15 hex
/// digits (`%a` prints 14 for a double), a mantissa below 2^53.
fn parse_hex(s: &[u8]) -> Option<f64> {
    let mut m: u64 = 0;
    let int_end = hex_digits(s, 0, &mut m);
    if int_end == 0 {
        return None;
    }
    let (frac, k) = match s.get(int_end) {
        Some(b'.') => {
            let end = hex_digits(s, int_end + 1, &mut m);
            ((end - int_end - 1) as i32, end)
        }
        _ => (0, int_end),
    };
    let digits = int_end + frac as usize;
    if digits > 15 || m >= 1 << 53 || s.get(k) != Some(&b'p') {
        return None;
    }
    let exp = parse_exponent(&s[k + 1..])?;
    // m · 2^(exp − 4·frac digits), scaled in exact power-of-two steps; past
    // ±5000 a nonzero m is inf or 0 whatever the exponent, and 0 stays 0
    let e = (exp - 4 * i64::from(frac)).clamp(-5000, 5000) as i32;
    Some(times_pow2(m as f64, e))
}

/// x · 2^e in exact power-of-two steps (each factor a normal double), so
/// that only the last step can round, as a subnormal or an overflow.
fn times_pow2(mut x: f64, mut e: i32) -> f64 {
    let pow2 = |k: i32| f64::from_bits(((k + 1023) as u64) << 52);
    while e > 1000 {
        x *= pow2(1000);
        e -= 1000;
    }
    while e < -1000 {
        x *= pow2(-1000);
        e += 1000;
    }
    x * pow2(e)
}

/// A decimal exponent `[+-]D+` in the range of an `i32`, as
/// `str::parse::<i32>` reads it (leading zeros allowed).
fn parse_exponent(s: &[u8]) -> Option<i64> {
    let (neg, digits) = match s.first() {
        Some(b'-') => (true, &s[1..]),
        Some(b'+') => (false, &s[1..]),
        _ => (false, s),
    };
    if digits.is_empty() || !digits.iter().all(u8::is_ascii_digit) {
        return None;
    }
    let first = digits
        .iter()
        .position(|&c| c != b'0')
        .unwrap_or(digits.len());
    let digits = &digits[first..];
    if digits.len() > 10 {
        return None;
    }
    let e = digits
        .iter()
        .fold(0i64, |e, &c| e * 10 + i64::from(c - b'0'));
    let e = if neg { -e } else { e };
    (i64::from(i32::MIN)..=i64::from(i32::MAX))
        .contains(&e)
        .then_some(e)
}

fn shorten(s: &str) -> String {
    if s.chars().count() > 60 {
        let t: String = s.chars().take(60).collect();
        format!("{t}…")
    } else {
        s.to_string()
    }
}

impl<R: BufRead> Iterator for DumpReader<R> {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        match self.read_any() {
            Ok(Some(f)) => Some(Ok(f)),
            Ok(None) => {
                self.done = true;
                None
            }
            Err(e) => {
                self.done = true;
                Some(Err(e))
            }
        }
    }
}

/// The frames of one dump stored as a series of files, file after file (a
/// statistical deck's binary grain dumps, one per recorded segment:
/// [`super::grain_dump_files`]); a single file is a series of one.
#[derive(Debug)]
pub struct DumpSeries {
    files: std::vec::IntoIter<PathBuf>,
    cur: Option<DumpReader<BufReader<File>>>,
    path: PathBuf,
    finite: bool,
}

impl DumpSeries {
    /// The series of `files` (opened one at a time, as they are reached).
    pub fn new(files: Vec<PathBuf>) -> Self {
        let path = files.first().cloned().unwrap_or_default();
        DumpSeries {
            files: files.into_iter(),
            cur: None,
            path,
            finite: false,
        }
    }

    /// Refuse NaN and infinite values ([`DumpReader::finite_only`]).
    pub fn finite_only(mut self) -> Self {
        self.finite = true;
        self
    }

    /// The file of the frame read last (the first file before any).
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Iterator for DumpSeries {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(r) = self.cur.as_mut() {
                match r.next() {
                    Some(f) => return Some(f),
                    None => self.cur = None,
                }
            }
            let p = self.files.next()?;
            match DumpReader::open(&p) {
                Ok(r) => self.cur = Some(if self.finite { r.finite_only() } else { r }),
                Err(e) => {
                    self.files = Vec::new().into_iter();
                    return Some(Err(e));
                }
            }
            self.path = p;
        }
    }
}

/// The contact frames of a run directory in step order: `contacts.dump`
/// and, for a statistical deck with age bursts, the ids-only burst frames
/// of `contact_ids.dump` ([`super::CONTACT_IDS_DUMP`]) merged into it by
/// step. Each frame is returned with the file it came from.
#[derive(Debug)]
pub struct ContactFrames {
    main: std::iter::Peekable<DumpReader<BufReader<File>>>,
    ids: Option<std::iter::Peekable<DumpReader<BufReader<File>>>>,
    paths: (PathBuf, PathBuf),
    /// The file of the frame read last.
    from_ids: bool,
}

impl ContactFrames {
    /// The contact frames of `dir`; `finite`: refuse NaN and infinite
    /// values ([`DumpReader::finite_only`]).
    pub fn open(dir: &Path, finite: bool) -> Result<Self> {
        let open = |p: &Path| -> Result<_> {
            let r = DumpReader::open(p)?;
            Ok(if finite { r.finite_only() } else { r }.peekable())
        };
        let main_path = dir.join(super::CONTACT_DUMP);
        let ids_path = dir.join(super::CONTACT_IDS_DUMP);
        let ids = if ids_path.exists() {
            Some(open(&ids_path)?)
        } else {
            None
        };
        Ok(ContactFrames {
            main: open(&main_path)?,
            ids,
            paths: (main_path, ids_path),
            from_ids: false,
        })
    }

    /// The file of the frame read last (`contacts.dump` before any).
    pub fn path(&self) -> &Path {
        if self.from_ids {
            &self.paths.1
        } else {
            &self.paths.0
        }
    }
}

impl Iterator for ContactFrames {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        // Some(None): the next item is an error, which comes out first
        let step = |f: Option<&Result<Frame>>| f.map(|f| f.as_ref().ok().map(|f| f.step));
        let ids = self.ids.as_mut().and_then(|r| step(r.peek()));
        self.from_ids = match (step(self.main.peek()), ids) {
            (_, None) | (Some(None), _) => false,
            (None, Some(_)) | (_, Some(None)) => true,
            (Some(Some(m)), Some(Some(b))) if m == b => {
                return Some(Err(Error::Dump {
                    file: self.paths.1.clone(),
                    line: 0,
                    message: format!(
                        "step {m} has a frame in both {} and {}: a burst frame is written to \
                         one of them only (docs/reference.md)",
                        super::CONTACT_DUMP,
                        super::CONTACT_IDS_DUMP
                    ),
                }))
            }
            (Some(Some(m)), Some(Some(b))) => b < m,
        };
        if self.from_ids {
            self.ids.as_mut()?.next()
        } else {
            self.main.next()
        }
    }
}

/// Read every frame of a small dump into memory.
pub fn read_all(path: &Path) -> Result<Vec<Frame>> {
    DumpReader::open(path)?.collect()
}

/// Stream every frame of a dump and count (frames, rows), keeping none:
/// the reader's whole pass, for its benchmark (`cargo xtask bench-reader`).
/// It lives here so that the pass is compiled with the library, at the
/// release opt-level, whatever the caller's (xtask builds at opt-level 0).
pub fn count_frames(path: &Path) -> Result<(u64, u64)> {
    let (mut frames, mut rows) = (0u64, 0u64);
    for f in DumpReader::open(path)? {
        frames += 1;
        rows += f?.rows as u64;
    }
    Ok((frames, rows))
}

#[cfg(test)]
mod tests {
    #[test]
    fn hex_floats_read_back_exactly() {
        use super::parse_value;
        for (s, v) in [
            ("0x1.4p+3", 10.0),
            ("-0x1.8p+0", -1.5),
            ("0x0p+0", 0.0),
            ("0x1p-1074", f64::from_bits(1)),
            ("0x0.0000000000001p-1022", f64::from_bits(1)),
            ("0x1.fffffffffffffp+1023", f64::MAX),
            (
                "0x1.1215b5dd066c6p+0",
                f64::from_bits(0x3FF1_215B_5DD0_66C6),
            ),
        ] {
            assert_eq!(parse_value(s).map(f64::to_bits), Some(v.to_bits()), "{s}");
        }
        assert_eq!(
            parse_value("-0x0p+0").map(f64::to_bits),
            Some((-0.0f64).to_bits())
        );
        assert!(parse_value("-nan").is_some_and(f64::is_nan));
        // exponents as `str::parse::<i32>` reads them; beyond a double's
        // range a nonzero mantissa is inf or 0
        assert_eq!(parse_value("0x1.8p+00000000003"), Some(12.0));
        assert_eq!(parse_value("0x1p+2147483647"), Some(f64::INFINITY));
        assert_eq!(
            parse_value("-0x1p-2147483648").map(f64::to_bits),
            Some((-0.0f64).to_bits())
        );
        assert_eq!(parse_value("0x0p+99999"), Some(0.0));
        assert_eq!(parse_value("0x1p+2147483648"), None);
        assert_eq!(parse_value("123456789012345"), Some(123456789012345.0));
        assert_eq!(
            parse_value("-0").map(f64::to_bits),
            Some((-0.0f64).to_bits())
        );
        for bad in ["0x", "0xp+1", "0x1.g", "0x1.0", "0x1.0000000000000000p+0"] {
            assert_eq!(parse_value(bad), None, "{bad}");
        }
    }

    /// glibc's `%a` of a finite double: `[-]0x1.<hex>p±E`, subnormals
    /// `0x0.<hex>p-1022`, trailing zero digits dropped.
    fn glibc_a(x: f64) -> String {
        let b = x.to_bits();
        let sign = if b >> 63 == 1 { "-" } else { "" };
        let (e, m) = ((b >> 52) & 0x7ff, b & ((1 << 52) - 1));
        let (lead, exp) = match (e, m) {
            (0, 0) => (0, 0),
            (0, _) => (0, -1022),
            _ => (1, e as i64 - 1023),
        };
        let digits = format!("{m:013x}");
        let digits = digits.trim_end_matches('0');
        let dot = if digits.is_empty() { "" } else { "." };
        format!("{sign}0x{lead}{dot}{digits}p{exp:+}")
    }

    /// The reader's former parser (split on `p` and `.`, then `str`
    /// parsing), kept as the reference the one-pass parser must equal; the
    /// power-of-two scaling, which did not change, is the reader's.
    fn reference_parse(tok: &str) -> Option<f64> {
        let b = tok.as_bytes();
        if !(b.len() > 2 && (b[1] == b'x' || (b[0] == b'-' && b[2] == b'x'))) {
            return tok.parse().ok();
        }
        let (neg, rest) = match tok.strip_prefix('-') {
            Some(r) => (true, r),
            None => (false, tok),
        };
        let (mant, exp) = rest.strip_prefix("0x")?.split_once('p')?;
        let exp: i32 = exp.parse().ok()?;
        let (int, frac) = mant.split_once('.').unwrap_or((mant, ""));
        if int.is_empty() || int.len() + frac.len() > 15 {
            return None;
        }
        let mut m: u64 = 0;
        for c in int.bytes().chain(frac.bytes()) {
            m = (m << 4) | u64::from((c as char).to_digit(16)?);
        }
        if m >= 1 << 53 {
            return None;
        }
        let x = super::times_pow2(m as f64, exp - 4 * frac.len() as i32);
        Some(if neg { -x } else { x })
    }

    /// The one-pass parser accepts and refuses what the former one did and
    /// gives the same bits: tokens built from the pieces of dump values
    /// (signs, `0x`, hex and decimal digits, dots, `p`, exponents, junk).
    #[test]
    fn one_pass_parser_equals_the_former_one() {
        let pieces = [
            "-",
            "+",
            "0",
            "0x",
            "1",
            "9",
            "a",
            "F",
            "g",
            ".",
            "p",
            "p+",
            "p-",
            "3",
            "10",
            "1022",
            "00",
            "e",
            "e-5",
            "x",
            "nan",
            "inf",
            " ",
            "123456789",
        ];
        let mut s = 0x2545_F491_4F6C_DD1Du64;
        let mut seen = 0;
        for _ in 0..400_000 {
            let mut tok = String::new();
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let n = 1 + (s >> 60) as usize;
            for k in 0..n {
                tok.push_str(pieces[((s >> (4 * k)) as usize) % pieces.len()]);
            }
            let tok = tok.trim();
            let (a, b) = (super::parse_value(tok), reference_parse(tok));
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "{tok}");
            seen += usize::from(a.is_some());
        }
        assert!(seen > 10_000, "only {seen} tokens parsed");
    }

    #[test]
    fn random_hex_floats_round_trip_bit_for_bit() {
        let mut s = 0x9E37_79B9_7F4A_7C15u64;
        for k in 0..200_000 {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            // every third value a subnormal or a small integer-valued double
            let bits = match k % 3 {
                0 => s >> 12,
                1 => ((s >> 40) as f64).to_bits(),
                _ => s,
            };
            let x = f64::from_bits(bits);
            if !x.is_finite() {
                continue;
            }
            let t = glibc_a(x);
            assert_eq!(super::parse_value(&t).map(f64::to_bits), Some(bits), "{t}");
        }
    }

    use super::*;

    const TWO_FRAMES: &str = "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp ff pp\n0 10\n0 10\n-0.5 0.5\n\
ITEM: ATOMS id type x y\n1 1 4.4 5\n2 1 5.6 5\n\
ITEM: TIMESTEP\n10\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp ff pp\n0 10\n0 10\n-0.5 0.5\n\
ITEM: ATOMS id type x y\n1 1 4.5 5\n2 1 5.5 5\n";

    fn read(text: &str) -> Vec<Result<Frame>> {
        DumpReader::new(text.as_bytes(), Path::new("t.dump")).collect()
    }

    #[test]
    fn reads_frames_by_column_name() {
        let frames: Vec<Frame> = read(TWO_FRAMES).into_iter().map(|f| f.unwrap()).collect();
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[1].step, 10);
        let x = frames[1].col("x").unwrap();
        assert_eq!(frames[1].get(0, x), 4.5);
        assert_eq!(frames[0].bounds[2], [-0.5, 0.5]);
    }

    #[test]
    fn truncated_frame_names_line() {
        let cut = &TWO_FRAMES[..TWO_FRAMES.len() - 8];
        let r = read(cut);
        let e = r.last().unwrap().as_ref().unwrap_err().to_string();
        assert!(e.starts_with("t.dump:"), "{e}");
        assert!(e.contains("truncated") || e.contains("values"), "{e}");
    }

    #[test]
    fn corrupted_value_names_column() {
        let bad = TWO_FRAMES.replace("5.5 5", "5.5 x5");
        let e = read(&bad).pop().unwrap().unwrap_err().to_string();
        assert!(e.contains("t.dump:22"), "{e}");
        assert!(e.contains("`y`"), "{e}");
    }

    #[test]
    fn lammps_compute_columns_are_aliased() {
        let t = "ITEM: TIMESTEP\n5\nITEM: NUMBER OF ENTRIES\n1\nITEM: BOX BOUNDS pp ff pp\n0 1\n0 1\n0 1\n\
ITEM: ENTRIES c_gf_ids[1] c_gf_ids[2] c_gf_pair[1] c_gf_pair[2] \n2 1 0.99 12.5\n";
        let f = read(t).pop().unwrap().unwrap();
        assert_eq!(f.kind, FrameKind::Entries);
        assert_eq!(f.columns, ["id1", "id2", "dist", "fn"]);
        assert_eq!(f.get(0, f.col("fn").unwrap()), 12.5);
    }

    /// `contacts.dump` and `contact_ids.dump` come out as one series in
    /// step order, each frame with its file; a step in both is an error.
    #[test]
    fn contact_frames_merge_the_burst_ids_by_step() {
        let frame = |step: u64, cols: &str, row: &str| {
            format!(
                "ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ENTRIES\n1\nITEM: BOX BOUNDS pp ff pp\n\
                 0 1\n0 1\n0 1\nITEM: ENTRIES {cols}\n{row}\n"
            )
        };
        let full = "c_gf_ids[1] c_gf_ids[2] c_gf_pair[1] c_gf_pair[2]";
        let ids = "c_gf_burst_ids[1] c_gf_burst_ids[2]";
        let tmp = tempfile::tempdir().expect("tempdir");
        let write =
            |name: &str, text: String| std::fs::write(tmp.path().join(name), text).expect("write");
        write(
            super::super::CONTACT_DUMP,
            frame(0, full, "2 1 0.99 1.5") + &frame(30, full, "2 1 0.98 1.6"),
        );
        write(
            super::super::CONTACT_IDS_DUMP,
            frame(10, ids, "2 1") + &frame(20, ids, "1 2"),
        );
        let mut c = super::ContactFrames::open(tmp.path(), true).expect("open");
        let mut got = Vec::new();
        while let Some(f) = c.next() {
            let f = f.expect("frame");
            let file = c.path().file_name().unwrap().to_string_lossy().into_owned();
            got.push((f.step, f.columns.len(), file));
        }
        let want = [
            (0, 4, "contacts.dump"),
            (10, 2, "contact_ids.dump"),
            (20, 2, "contact_ids.dump"),
            (30, 4, "contacts.dump"),
        ];
        assert_eq!(got, want.map(|(s, n, f)| (s, n, f.to_string())));
        write(super::super::CONTACT_IDS_DUMP, frame(30, ids, "2 1"));
        let e = super::ContactFrames::open(tmp.path(), true)
            .expect("open")
            .find_map(|f| f.err())
            .expect("a step in both files is refused");
        assert!(e.to_string().contains("step 30 has a frame in both"), "{e}");
    }
}
