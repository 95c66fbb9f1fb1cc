//! Streaming dump writer. Files are written under a temporary name and
//! renamed into place when finished, so a reader never sees a half-written
//! file under the final name.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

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
    /// Frames written.
    pub frames: u64,
    /// Step of the last frame.
    pub last_step: Option<u64>,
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
        let (mut fb, mut ib) = (ryu::Buffer::new(), itoa::Buffer::new());
        for i in 0..g.len() {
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
                s.push_str(fb.format(v));
            }
            s.push('\n');
        }
        grains_file.write_all(s.as_bytes())?;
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
            let dt = sys.params.dt;
            let geo = &sys.params.geo;
            let single = match self.values {
                ContactValues::Single => sys.single_contacts(),
                ContactValues::Applied => Vec::new(),
            };
            for (k, (pk, o)) in c.touching_forces().enumerate() {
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
                    s.push_str(fb.format(v));
                }
                s.push_str(if o.sliding { " 1\n" } else { " 0\n" });
            }
            cf.write_all(s.as_bytes())?;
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
