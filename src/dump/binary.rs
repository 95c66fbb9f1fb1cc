//! Frames of a LAMMPS binary `dump custom` (a file named `*.bin`), format
//! revision 2 as LAMMPS 29 Sep 2021 writes it, little-endian. Per frame:
//!
//! ```text
//! i64 −10, "DUMPCUSTOM", i32 endian (1), i32 revision (2)
//! i64 step, i64 atoms, i32 triclinic, 6 × i32 boundary, 6 × f64 box
//! i32 columns per atom, i32 n + n bytes unit style, u8 time flag [+ f64 time]
//! i32 n + n bytes column names, i32 chunks, per chunk: i32 n + n × f64
//! ```
//!
//! The values are the doubles LAMMPS holds (ids and types too), so a frame
//! reads back exactly. Confirmed against `lmp` by
//! `binary_grain_dumps_read_as_the_text_dump` (tests/suite/lammps_details.rs);
//! docs/reference.md. Counts come from the file, so none is trusted for an
//! allocation: values are read in bounded blocks.

use std::io::BufRead;

/// The frame's magic: the length of "DUMPCUSTOM", negated (revision ≥ 1).
const MAGIC_LEN: i64 = -10;
const MAGIC: &[u8] = b"DUMPCUSTOM";
/// The only format revision read.
const REVISION: i32 = 2;
/// Doubles read per block (bounded memory for a corrupted count).
const BLOCK: usize = 1 << 16;

/// Does a file starting with `head` hold a binary dump? Its first frame's
/// magic length or magic string (either, so that one corrupted field still
/// gets the binary reader's message).
pub fn is_binary(head: &[u8]) -> bool {
    let len = head
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .map(i64::from_le_bytes);
    len == Some(MAGIC_LEN) || head.get(8..8 + MAGIC.len()) == Some(MAGIC)
}

/// A frame's contents as read; the caller names the file in errors.
#[derive(Debug)]
pub struct RawFrame {
    /// Time step.
    pub step: u64,
    /// Atoms (rows).
    pub rows: usize,
    /// Box bounds per axis.
    pub bounds: [[f64; 2]; 3],
    /// Column names as LAMMPS wrote them.
    pub columns: Vec<String>,
    /// Row-major values.
    pub values: Vec<f64>,
}

/// Reads frames from `input`, counting bytes for error messages.
pub struct BinaryFrames<'a, R> {
    /// The input.
    pub input: &'a mut R,
    /// Bytes consumed so far (the offset of the next byte).
    pub at: u64,
}

impl<R: BufRead> BinaryFrames<'_, R> {
    fn bytes(&mut self, n: usize, what: &str) -> Result<Vec<u8>, String> {
        let mut buf = vec![0; n];
        self.fill(&mut buf, what)?;
        Ok(buf)
    }

    fn fill(&mut self, buf: &mut [u8], what: &str) -> Result<(), String> {
        let mut got = 0;
        while got < buf.len() {
            match self.input.read(&mut buf[got..]) {
                Ok(0) => {
                    return Err(format!(
                        "truncated: end of file at byte {} inside {what} (the file was cut \
                         while being written)",
                        self.at + got as u64
                    ))
                }
                Ok(k) => got += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(format!("read error at byte {}: {e}", self.at)),
            }
        }
        self.at += buf.len() as u64;
        Ok(())
    }

    /// The next `N` bytes (a little-endian number).
    fn le<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let mut b = [0; N];
        self.fill(&mut b, what)?;
        Ok(b)
    }

    fn i32(&mut self, what: &str) -> Result<i32, String> {
        self.le(what).map(i32::from_le_bytes)
    }

    fn i64(&mut self, what: &str) -> Result<i64, String> {
        self.le(what).map(i64::from_le_bytes)
    }

    fn f64(&mut self, what: &str) -> Result<f64, String> {
        self.le(what).map(f64::from_le_bytes)
    }

    /// A length-prefixed string of at most `max` bytes.
    fn string(&mut self, max: usize, what: &str) -> Result<String, String> {
        let at = self.at;
        let n = self.i32(what)?;
        let n = usize::try_from(n)
            .ok()
            .filter(|&n| n <= max)
            .ok_or_else(|| format!("byte {at}: {what} has length {n} (not 0–{max}: corrupted)"))?;
        String::from_utf8(self.bytes(n, what)?)
            .map_err(|_| format!("byte {at}: {what} is not UTF-8 (corrupted)"))
    }

    /// A count in `0..=max`, stored as an i64.
    fn count_i64(&mut self, max: u64, what: &str) -> Result<u64, String> {
        let at = self.at;
        let v = self.i64(what)?;
        Self::count(v, max, at, what)
    }

    /// A count in `0..=max`, stored as an i32.
    fn count_i32(&mut self, max: u64, what: &str) -> Result<u64, String> {
        let at = self.at;
        let v = self.i32(what)?;
        Self::count(v.into(), max, at, what)
    }

    /// `v`, read at byte `at`, as a count in `0..=max`.
    fn count(v: i64, max: u64, at: u64, what: &str) -> Result<u64, String> {
        u64::try_from(v)
            .ok()
            .filter(|&n| n <= max)
            .ok_or_else(|| format!("byte {at}: {what} is {v} (not 0–{max}: corrupted)"))
    }

    /// The next frame, `None` at the end of the file (between frames).
    pub fn next_frame(&mut self) -> Result<Option<RawFrame>, String> {
        match self.input.fill_buf() {
            Ok([]) => return Ok(None),
            Ok(_) => {}
            Err(e) => return Err(format!("read error at byte {}: {e}", self.at)),
        }
        let start = self.at;
        let magic = self.i64("the frame's magic")?;
        if magic != MAGIC_LEN || self.bytes(MAGIC.len(), "the frame's magic")? != MAGIC {
            return Err(format!(
                "byte {start}: no `DUMPCUSTOM` frame header here (not a LAMMPS binary custom \
                 dump, or corrupted)"
            ));
        }
        if self.i32("the endian flag")? != 1 {
            return Err(format!(
                "byte {start}: written on a machine of the other byte order (endian flag ≠ 1)"
            ));
        }
        let rev = self.i32("the format revision")?;
        if rev != REVISION {
            return Err(format!(
                "byte {start}: format revision {rev}; this reader knows revision {REVISION} \
                 (LAMMPS 29 Sep 2021)"
            ));
        }
        let step = self.count_i64(i64::MAX as u64, "the time step")?;
        let rows = self.count_i64(u32::MAX as u64, "the atom count")?;
        if self.i32("the triclinic flag")? != 0 {
            return Err(format!("byte {start}: a triclinic box (not read)"));
        }
        for _ in 0..6 {
            self.i32("the boundary flags")?;
        }
        let mut bounds = [[0.0; 2]; 3];
        for b in bounds.iter_mut().flatten() {
            *b = self.f64("the box bounds")?;
        }
        let size_one = self.count_i32(256, "the column count")?;
        self.string(256, "the unit style")?;
        if self.bytes(1, "the time flag")?[0] != 0 {
            self.f64("the time")?;
        }
        let at = self.at;
        let names = self.string(1 << 16, "the column names")?;
        let columns: Vec<String> = names.split_ascii_whitespace().map(str::to_string).collect();
        if columns.len() as u64 != size_one || size_one == 0 {
            return Err(format!(
                "byte {at}: {} column names (`{names}`) for {size_one} values per atom",
                columns.len()
            ));
        }
        let values = self.values(rows, size_one, step, start)?;
        Ok(Some(RawFrame {
            step,
            rows: rows as usize,
            bounds,
            columns,
            values,
        }))
    }

    /// The chunks of one frame: `rows × size_one` doubles in all.
    fn values(
        &mut self,
        rows: u64,
        size_one: u64,
        step: u64,
        start: u64,
    ) -> Result<Vec<f64>, String> {
        let want = rows * size_one;
        let chunks = self.count_i32(1 << 20, "the chunk count")?;
        let mut values = Vec::with_capacity((want as usize).min(BLOCK));
        let mut buf = vec![0u8; 8 * (want as usize).min(BLOCK)];
        for _ in 0..chunks {
            let at = self.at;
            let n = self.count_i32(want, "a chunk's size")?;
            if n % size_one != 0 || values.len() as u64 + n > want {
                return Err(format!(
                    "byte {at}: a chunk of {n} values in the frame at step {step}, which holds \
                     {rows} atoms × {size_one} values (corrupted)"
                ));
            }
            let mut left = n as usize;
            while left > 0 {
                let k = left.min(BLOCK);
                self.fill(&mut buf[..8 * k], "the frame's values")?;
                values.extend(
                    buf[..8 * k]
                        .chunks_exact(8)
                        .map(|b| f64::from_le_bytes(b.try_into().unwrap_or([0; 8]))),
                );
                left -= k;
            }
        }
        if values.len() as u64 != want {
            return Err(format!(
                "byte {start}: the frame at step {step} holds {} values, its header announces \
                 {rows} atoms × {size_one} (corrupted)",
                values.len()
            ));
        }
        Ok(values)
    }
}
