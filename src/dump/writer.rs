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
}

impl AtomicFile {
    /// Create the temporary file.
    pub fn create(path: &Path) -> Result<Self> {
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".partial");
        let tmp = PathBuf::from(tmp);
        let f = File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            tmp,
            w: BufWriter::with_capacity(1 << 20, f),
        })
    }

    /// Append bytes.
    pub fn write_all(&mut self, b: &[u8]) -> Result<()> {
        self.w.write_all(b).map_err(|e| Error::io(&self.tmp, e))
    }

    /// Flush, sync and rename into place.
    pub fn finish(self) -> Result<()> {
        let AtomicFile { path, tmp, w } = self;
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

/// Writer of the per-grain and per-contact dumps of one run.
#[derive(Debug)]
pub struct DumpWriter {
    grains: Option<AtomicFile>,
    contacts: Option<AtomicFile>,
    domain: Domain,
    values: ContactValues,
    buf: String,
    /// Frames written.
    pub frames: u64,
    /// Step of the last frame.
    pub last_step: Option<u64>,
}

impl DumpWriter {
    /// Open `grains.dump` (and `contacts.dump` if wanted) in `dir`.
    pub fn create(dir: &Path, domain: Domain, contacts: bool) -> Result<Self> {
        Ok(Self {
            grains: Some(AtomicFile::create(&dir.join("grains.dump"))?),
            contacts: if contacts {
                Some(AtomicFile::create(&dir.join("contacts.dump"))?)
            } else {
                None
            },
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
        for i in 0..g.len() {
            let _ = writeln!(
                s,
                "{} {} {:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?}",
                Grains::id(i),
                g.group[i].atom_type(),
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
            );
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
            let mut k = 0;
            for (&(i, j), slot) in c.pairs.iter().zip(&c.slots) {
                if !slot.touching() {
                    continue;
                }
                let (i, j) = (i as usize, j as usize);
                let o = &slot.out;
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
                k += 1;
                let _ = writeln!(
                    s,
                    "{} {} {:?} {:?} {:?} {:?} {:?} {:?} {}",
                    Grains::id(i),
                    Grains::id(j),
                    dist,
                    normal,
                    t.x,
                    t.y,
                    tn,
                    (sys.step - slot.start) as f64 * dt,
                    o.sliding as u8,
                );
            }
            cf.write_all(s.as_bytes())?;
        }
        self.frames += 1;
        self.last_step = Some(sys.step);
        Ok(())
    }

    /// Finish both files (rename into place).
    pub fn finish(self) -> Result<()> {
        if let Some(g) = self.grains {
            g.finish()?;
        }
        if let Some(c) = self.contacts {
            c.finish()?;
        }
        Ok(())
    }
}
