//! Streaming dump writer. Files are written under a temporary name and
//! renamed into place when finished, so a reader never sees a half-written
//! file under the final name.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::engine::single::SingleContact;
use crate::engine::{Grains, System};
use crate::error::{Error, Result};
use crate::scene::{ContactValues, Domain};

use super::{CONTACT_COLUMNS, GRAIN_COLUMNS};

/// A file written to `<name>.partial` and renamed to `<name>` on [`AtomicFile::finish`].
#[derive(Debug)]
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    w: BufWriter<File>,
    written: u64,
}

fn partial_name(path: &Path) -> PathBuf {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".partial");
    PathBuf::from(tmp)
}

impl AtomicFile {
    /// Create the temporary file.
    pub fn create(path: &Path) -> Result<Self> {
        let tmp = partial_name(path);
        let f = File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            tmp,
            w: BufWriter::with_capacity(1 << 20, f),
            written: 0,
        })
    }

    /// Reopen the temporary file of an interrupted run, cut to its first
    /// `len` bytes (the state of a checkpoint), and append from there.
    pub fn resume(path: &Path, len: u64) -> Result<Self> {
        let tmp = partial_name(path);
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&tmp)
            .map_err(|e| Error::io(&tmp, e))?;
        let have = f.metadata().map_err(|e| Error::io(&tmp, e))?.len();
        if have < len {
            return Err(Error::io(
                &tmp,
                std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    format!(
                        "holds {have} bytes, fewer than the {len} the checkpoint recorded;                          the run directory was changed after the checkpoint: start the run afresh"
                    ),
                ),
            ));
        }
        f.set_len(len).map_err(|e| Error::io(&tmp, e))?;
        let mut f = f;
        use std::io::Seek;
        f.seek(std::io::SeekFrom::End(0))
            .map_err(|e| Error::io(&tmp, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            tmp,
            w: BufWriter::with_capacity(1 << 20, f),
            written: len,
        })
    }

    /// Append bytes.
    pub fn write_all(&mut self, b: &[u8]) -> Result<()> {
        self.written += b.len() as u64;
        self.w.write_all(b).map_err(|e| Error::io(&self.tmp, e))
    }

    /// Hand everything written so far to the OS (it survives a killed process).
    pub fn flush(&mut self) -> Result<()> {
        self.w.flush().map_err(|e| Error::io(&self.tmp, e))
    }

    /// Flush and sync to disk (it survives a crash of the machine).
    pub fn sync(&mut self) -> Result<()> {
        self.flush()?;
        self.w
            .get_ref()
            .sync_data()
            .map_err(|e| Error::io(&self.tmp, e))
    }

    /// Bytes written so far (the length of the file once flushed).
    pub fn len(&self) -> u64 {
        self.written
    }

    /// Nothing written yet.
    pub fn is_empty(&self) -> bool {
        self.written == 0
    }

    /// Flush, sync and rename into place.
    pub fn finish(self) -> Result<()> {
        let AtomicFile { path, tmp, w, .. } = self;
        let f = w
            .into_inner()
            .map_err(|e| Error::io(&tmp, e.into_error()))?;
        f.sync_all().map_err(|e| Error::io(&tmp, e))?;
        drop(f);
        std::fs::rename(&tmp, &path).map_err(|e| Error::io(&path, e))
    }

    /// Final path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Write a whole small file atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)?;
    f.finish()
}

fn box_bounds(s: &mut String, d: &Domain) {
    let yflag = if d.periodic_y { "pp" } else { "ff" };
    let _ = writeln!(s, "ITEM: BOX BOUNDS pp {yflag} pp");
    let _ = writeln!(s, "{:?} {:?}", 0.0f64, d.lx);
    let _ = writeln!(s, "{:?} {:?}", d.ylo, d.yhi);
    let _ = writeln!(s, "{:?} {:?}", -0.5f64, 0.5f64);
}

/// Byte lengths of a run's dump files and the frame count at one moment
/// (a checkpoint records them; a resumed run cuts the files back to them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DumpOffsets {
    /// Length of `grains.dump`.
    pub grains: u64,
    /// Length of `contacts.dump` (if written).
    pub contacts: Option<u64>,
    /// Length of `frames.idx`.
    pub index: u64,
    /// Frames written.
    pub frames: u64,
    /// Step of the last frame.
    pub last_step: Option<u64>,
}

/// Writer of the per-grain and per-contact dumps of one run.
///
/// Every frame is handed to the OS whole (flushed) before its line is
/// appended to `frames.idx` (`step grains_end contacts_end`, byte offsets
/// where the frame ends). A killed run therefore leaves `*.partial` files
/// whose frames up to the last index line are complete; anything after it
/// (at most one frame cut by the kill) is discarded by `--resume`.
#[derive(Debug)]
pub struct DumpWriter {
    grains: Option<AtomicFile>,
    contacts: Option<AtomicFile>,
    index: Option<AtomicFile>,
    domain: Domain,
    values: ContactValues,
    buf: String,
    /// The row text of a frame, one buffer per part (kept between frames).
    rows: Vec<String>,
    /// Frames written.
    pub frames: u64,
    /// Step of the last frame.
    pub last_step: Option<u64>,
}

/// Frames with at least this many rows are formatted in one part per
/// thread of the engine's team (the text is the same).
const PARALLEL_ROWS: usize = 2048;

/// Format rows `0..n` into `parts` (emptied first): one part, or above
/// [`PARALLEL_ROWS`] one consecutive run of rows per thread, so that the
/// parts in order hold the rows in order.
fn format_rows(
    parts: &mut Vec<String>,
    n: usize,
    rows: impl Fn(&mut String, std::ops::Range<usize>) + Sync,
) {
    let threads = if n >= PARALLEL_ROWS {
        crate::engine::threads()
    } else {
        1
    };
    parts.resize_with(threads, String::new);
    parts.iter_mut().for_each(String::clear);
    if threads == 1 {
        rows(&mut parts[0], 0..n);
        return;
    }
    let work: Vec<(usize, String)> = parts.drain(..).enumerate().collect();
    *parts = crate::engine::par_map(work, |(t, mut s)| {
        rows(&mut s, n * t / threads..n * (t + 1) / threads);
        s
    });
}

/// `v` as the dumps write it: the shortest text that reads back to the
/// same bits, an exponent without a plus sign (`1e16`, `1.5e-7`), `NaN`,
/// `inf`, `-inf` (zmij's digits; the format of ryu, which the dumps used
/// before, tested in `floats_are_written_as_ryu_wrote_them`).
#[inline]
fn push_f64(s: &mut String, b: &mut zmij::Buffer, v: f64) {
    let t = b.format(v);
    // only a large number has a positive exponent
    if v.abs() >= 1e15 {
        if let Some(p) = t.find("e+") {
            s.push_str(&t[..p + 1]);
            s.push_str(&t[p + 2..]);
            return;
        }
    }
    s.push_str(t);
}

/// The grain rows of grains `r` (columns [`GRAIN_COLUMNS`]).
fn grain_rows(s: &mut String, g: &Grains, r: std::ops::Range<usize>) {
    let (mut fb, mut ib) = (zmij::Buffer::new(), itoa::Buffer::new());
    for i in r {
        s.push_str(ib.format(Grains::id(i)));
        s.push(' ');
        s.push_str(ib.format(g.group[i].atom_type()));
        for v in [
            g.x[i].x,
            g.x[i].y,
            g.v[i].x,
            g.v[i].y,
            g.omega[i],
            g.radius[i],
            g.mass[i],
            g.f[i].x,
            g.f[i].y,
            g.torque[i],
        ] {
            s.push(' ');
            push_f64(s, &mut fb, v);
        }
        s.push('\n');
    }
}

/// The contact rows of touching contacts `r` in pair order (columns
/// [`CONTACT_COLUMNS`]); `single`: the single-contact values of each, when
/// the scene asks for them.
fn contact_rows(s: &mut String, sys: &System, single: &[SingleContact], r: std::ops::Range<usize>) {
    let (mut fb, mut ib) = (zmij::Buffer::new(), itoa::Buffer::new());
    let (g, c) = (&sys.grains, &sys.contacts);
    let dt = sys.params.dt;
    let geo = &sys.params.geo;
    let (lo, len) = (r.start, r.len());
    for (k, (pk, o)) in c.touching_forces().enumerate().skip(lo).take(len) {
        let (i, j) = c.pairs()[pk];
        let slot = &c.slots[pk];
        let (i, j) = (i as usize, j as usize);
        let (dist, normal, t, tn) = match single
            .get(k)
            .filter(|sc| sc.ids == (Grains::id(i), Grains::id(j)))
        {
            Some(sc) => (sc.dist, sc.normal, sc.tangential, sc.tangential_norm),
            None => (
                geo.delta(&g.x[i], &g.x[j]).norm(),
                o.normal,
                o.tangential,
                o.tangential.norm(),
            ),
        };
        s.push_str(ib.format(Grains::id(i)));
        s.push(' ');
        s.push_str(ib.format(Grains::id(j)));
        for v in [
            dist,
            normal,
            t.x,
            t.y,
            tn,
            (sys.step - slot.start) as f64 * dt,
        ] {
            s.push(' ');
            push_f64(s, &mut fb, v);
        }
        s.push_str(if o.sliding { " 1\n" } else { " 0\n" });
    }
}

/// Header line of `frames.idx`.
pub const INDEX_HEADER: &str = "# step grains_dump_end_byte contacts_dump_end_byte\n";

impl DumpWriter {
    /// Open `grains.dump` (and `contacts.dump` if wanted) in `dir`.
    pub fn create(dir: &Path, domain: Domain, contacts: bool) -> Result<Self> {
        let mut index = AtomicFile::create(&dir.join("frames.idx"))?;
        index.write_all(INDEX_HEADER.as_bytes())?;
        index.flush()?;
        Ok(Self {
            grains: Some(AtomicFile::create(&dir.join("grains.dump"))?),
            contacts: if contacts {
                Some(AtomicFile::create(&dir.join("contacts.dump"))?)
            } else {
                None
            },
            index: Some(index),
            domain,
            values: ContactValues::Applied,
            buf: String::with_capacity(1 << 16),
            rows: Vec::new(),
            frames: 0,
            last_step: None,
        })
    }

    /// A writer that writes nothing but keeps the frame bookkeeping (runs
    /// measured in memory only).
    pub fn disabled(domain: Domain) -> Self {
        Self {
            grains: None,
            contacts: None,
            index: None,
            domain,
            values: ContactValues::Applied,
            buf: String::new(),
            rows: Vec::new(),
            frames: 0,
            last_step: None,
        }
    }

    /// Choose the per-contact force values (default: applied).
    pub fn with_contact_values(mut self, values: ContactValues) -> Self {
        self.values = values;
        self
    }

    /// Reopen the dumps of an interrupted run at the offsets of a checkpoint.
    pub fn resume(dir: &Path, domain: Domain, at: &DumpOffsets) -> Result<Self> {
        Ok(Self {
            grains: Some(AtomicFile::resume(&dir.join("grains.dump"), at.grains)?),
            contacts: match at.contacts {
                Some(len) => Some(AtomicFile::resume(&dir.join("contacts.dump"), len)?),
                None => None,
            },
            index: Some(AtomicFile::resume(&dir.join("frames.idx"), at.index)?),
            domain,
            values: ContactValues::Applied,
            buf: String::with_capacity(1 << 16),
            rows: Vec::new(),
            frames: at.frames,
            last_step: at.last_step,
        })
    }

    /// Current offsets (everything is flushed after each frame).
    pub fn offsets(&self) -> DumpOffsets {
        DumpOffsets {
            grains: self.grains.as_ref().map_or(0, |g| g.len()),
            contacts: self.contacts.as_ref().map(|c| c.len()),
            index: self.index.as_ref().map_or(0, |i| i.len()),
            frames: self.frames,
            last_step: self.last_step,
        }
    }

    /// Sync all files to disk (before a checkpoint names their lengths).
    pub fn sync(&mut self) -> Result<()> {
        if let Some(g) = &mut self.grains {
            g.sync()?;
        }
        if let Some(c) = &mut self.contacts {
            c.sync()?;
        }
        match &mut self.index {
            Some(i) => i.sync(),
            None => Ok(()),
        }
    }

    /// Write the current state as one frame of each dump.
    pub fn frame(&mut self, sys: &System) -> Result<()> {
        let Some(grains_file) = &mut self.grains else {
            self.frames += 1;
            self.last_step = Some(sys.step);
            return Ok(());
        };
        let s = &mut self.buf;
        s.clear();
        let g: &Grains = &sys.grains;
        let _ = write!(
            s,
            "ITEM: TIMESTEP\n{}\nITEM: NUMBER OF ATOMS\n{}\n",
            sys.step,
            g.len()
        );
        box_bounds(s, &self.domain);
        let _ = writeln!(s, "ITEM: ATOMS {}", GRAIN_COLUMNS.join(" "));
        grains_file.write_all(s.as_bytes())?;
        let rows = &mut self.rows;
        format_rows(rows, g.len(), |s, r| grain_rows(s, g, r));
        for part in rows.iter() {
            grains_file.write_all(part.as_bytes())?;
        }
        if let Some(cf) = &mut self.contacts {
            s.clear();
            let c = &sys.contacts;
            let touching = c.touching();
            let _ = write!(
                s,
                "ITEM: TIMESTEP\n{}\nITEM: NUMBER OF ENTRIES\n{}\n",
                sys.step, touching
            );
            box_bounds(s, &self.domain);
            let _ = writeln!(s, "ITEM: ENTRIES {}", CONTACT_COLUMNS.join(" "));
            cf.write_all(s.as_bytes())?;
            let single = match self.values {
                ContactValues::Single => sys.single_contacts(),
                ContactValues::Applied => Vec::new(),
            };
            format_rows(rows, touching, |s, r| contact_rows(s, sys, &single, r));
            for part in rows.iter() {
                cf.write_all(part.as_bytes())?;
            }
        }
        // the frame is whole in the OS before the index names it
        grains_file.flush()?;
        if let Some(cf) = &mut self.contacts {
            cf.flush()?;
        }
        s.clear();
        let _ = writeln!(
            s,
            "{} {} {}",
            sys.step,
            grains_file.len(),
            self.contacts.as_ref().map_or(0, |c| c.len())
        );
        if let Some(index) = &mut self.index {
            index.write_all(s.as_bytes())?;
            index.flush()?;
        }
        self.frames += 1;
        self.last_step = Some(sys.step);
        Ok(())
    }

    /// Finish all files (rename into place).
    pub fn finish(self) -> Result<()> {
        if let Some(g) = self.grains {
            g.finish()?;
        }
        if let Some(c) = self.contacts {
            c.finish()?;
        }
        match self.index {
            Some(i) => i.finish(),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn ours(v: f64) -> String {
        let mut s = String::new();
        push_f64(&mut s, &mut zmij::Buffer::new(), v);
        s
    }

    /// The dumps (and golden/) were written with ryu's format; zmij gives
    /// the same digits and differs only in writing `e+`.
    #[test]
    fn floats_are_written_as_ryu_wrote_them() {
        let mut r = ryu::Buffer::new();
        let mut check = |v: f64| {
            let want = if v.is_finite() {
                r.format_finite(v).to_owned()
            } else {
                r.format(v).to_owned()
            };
            assert_eq!(ours(v), want, "{v:e} ({:#x})", v.to_bits());
        };
        for v in [0.0, -0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            check(v);
        }
        // every power of ten, the floats next to it, and both signs: where
        // the notation switches between fixed and exponent
        for e in -324..=308 {
            let p: f64 = format!("1e{e}").parse().expect("float");
            for b in [p.to_bits().saturating_sub(1), p.to_bits(), p.to_bits() + 1] {
                let v = f64::from_bits(b);
                if v.is_finite() {
                    check(v);
                    check(-v);
                    check(v * 1.5);
                }
            }
        }
        let mut rng = SplitMix64::new(11);
        for k in 0..400_000 {
            let u = rng.next_u64();
            // random bit patterns, and values of the sizes a dump holds
            let v = if k % 2 == 0 {
                f64::from_bits(u)
            } else {
                (rng.range(-1.0, 1.0)) * 10f64.powi((u % 40) as i32 - 20)
            };
            check(v);
        }
    }

    #[test]
    fn rows_formatted_in_parts_are_the_rows_in_order() {
        let row = |s: &mut String, r: std::ops::Range<usize>| {
            for i in r {
                let _ = writeln!(s, "{i} {}", i * i);
            }
        };
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            let mut parts = vec![String::from("stale")];
            for n in [0, 10, 5000] {
                pool.install(|| format_rows(&mut parts, n, row));
                let mut want = String::new();
                row(&mut want, 0..n);
                assert_eq!(parts.concat(), want, "{threads} threads, {n} rows");
            }
            assert_eq!(parts.len(), threads);
        }
    }
}
