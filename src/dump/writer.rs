//! Streaming dump writer. Files are written under a temporary name and
//! renamed into place when finished, so a reader never sees a half-written
//! file under the final name.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crate::engine::single::SingleContact;
use crate::engine::{lock, Grains, System};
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

/// Refuse a target path that exists and is not a regular file: renaming
/// over it would replace a device node, a symlink or a directory entry.
pub fn refuse_non_regular(path: &Path) -> Result<()> {
    let Ok(meta) = std::fs::symlink_metadata(path) else {
        return Ok(());
    };
    let t = meta.file_type();
    if t.is_file() {
        return Ok(());
    }
    let what = file_kind(&t);
    Err(Error::io(
        path,
        std::io::Error::other(format!(
            "exists and is {what}, not a regular file; refusing to replace it: remove it \
             first or choose another path"
        )),
    ))
}

/// What a non-regular directory entry is, for messages.
fn file_kind(t: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a named pipe";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if t.is_symlink() {
        "a symbolic link"
    } else if t.is_dir() {
        "a directory"
    } else {
        "not a regular file"
    }
}

impl AtomicFile {
    /// Create the temporary file; refused when `path` exists and is not a
    /// regular file ([`refuse_non_regular`]).
    pub fn create(path: &Path) -> Result<Self> {
        refuse_non_regular(path)?;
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
///
/// A frame is first copied out of the system (`Frame`), then written. With
/// [`DumpWriter::in_background`] and a system that steps on one thread, a
/// writer thread formats and writes it while the system steps on (the
/// second core is otherwise idle); a system that steps in parallel has its
/// frames written in place, their rows formatted by the engine's team. Every
/// call that reports on the files (offsets, sync, finish) waits for the
/// frames handed over, and an error of the writer thread is returned by the
/// next call. The text is the same either way.
#[derive(Debug)]
pub struct DumpWriter {
    /// The files. The writer thread holds the lock while it writes a frame,
    /// so the stepping thread takes it only to report on the files (after a
    /// drain) or when `failed` is set: a frame handed over never waits for
    /// the frame before it (the lock taken per frame had the stepping
    /// thread block on one frame in five of the Couette bench run,
    /// docs/performance.md, "The dump writer's lock").
    out: Arc<Mutex<Output>>,
    /// Set by the writer thread once it has stored an error in `out`.
    failed: Arc<AtomicBool>,
    /// Whether a contacts dump is written (fixed at creation).
    contacts: bool,
    enabled: bool,
    values: ContactValues,
    background: bool,
    worker: Option<Worker>,
    /// A frame's buffers for the next frame written in place.
    spare: Option<Frame>,
    /// Frames written.
    pub frames: u64,
    /// Step of the last frame.
    pub last_step: Option<u64>,
}

/// The files, and the first error of the writer thread.
#[derive(Debug)]
struct Output {
    grains: Option<AtomicFile>,
    contacts: Option<AtomicFile>,
    index: Option<AtomicFile>,
    domain: Domain,
    buf: String,
    /// The row text of a frame, one buffer per part (kept between frames).
    rows: Vec<String>,
    error: Option<Error>,
}

/// One frame's values, copied from the system.
#[derive(Debug, Default)]
struct Frame {
    step: u64,
    /// Atom type and the values of [`GRAIN_COLUMNS`] after id and type.
    grains: Vec<(u32, [f64; 10])>,
    /// Ids, the values of [`CONTACT_COLUMNS`] after the ids, sliding.
    contacts: Vec<(u32, u32, [f64; 6], bool)>,
}

#[derive(Debug)]
struct Worker {
    tx: SyncSender<Msg>,
    /// Frames written, returned for their buffers.
    back: Receiver<Frame>,
    handle: JoinHandle<()>,
}

#[derive(Debug)]
enum Msg {
    Frame(Frame),
    /// Reply once every frame before it is written.
    Drain(SyncSender<()>),
}

/// Frames with at least this many rows are formatted in one part per
/// thread of the engine's team (the text is the same).
const PARALLEL_ROWS: usize = 2048;

/// Format rows `0..n` into `parts` (emptied first): one part, or with
/// `parallel` and at least [`PARALLEL_ROWS`] rows one consecutive run of
/// rows per thread, so that the parts in order hold the rows in order.
fn format_rows(
    parts: &mut Vec<String>,
    n: usize,
    parallel: bool,
    rows: impl Fn(&mut String, std::ops::Range<usize>) + Sync,
) {
    let threads = if parallel && n >= PARALLEL_ROWS {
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

impl Frame {
    /// Copy the values of a frame of `sys` (its buffers reused).
    fn fill(&mut self, sys: &System, values: ContactValues, contacts: bool) {
        let g: &Grains = &sys.grains;
        self.step = sys.step;
        self.grains.clear();
        self.grains.extend((0..g.len()).map(|i| {
            (
                g.group[i].atom_type(),
                [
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
                ],
            )
        }));
        self.contacts.clear();
        if !contacts {
            return;
        }
        let c = &sys.contacts;
        let dt = sys.params.dt;
        let geo = &sys.params.geo;
        let single: Vec<SingleContact> = match values {
            ContactValues::Single => sys.single_contacts(),
            ContactValues::Applied => Vec::new(),
        };
        for (k, (pk, o)) in c.touching_forces().enumerate() {
            let (i, j) = c.pairs()[pk];
            let slot = &c.slots[pk];
            let (i, j) = (i as usize, j as usize);
            let ids = (Grains::id(i), Grains::id(j));
            let (dist, normal, t, tn) = match single.get(k).filter(|sc| sc.ids == ids) {
                Some(sc) => (sc.dist, sc.normal, sc.tangential, sc.tangential_norm),
                None => (
                    geo.delta(&g.x[i], &g.x[j]).norm(),
                    o.normal,
                    o.tangential,
                    o.tangential.norm(),
                ),
            };
            let age = (sys.step - slot.start) as f64 * dt;
            self.contacts
                .push((ids.0, ids.1, [dist, normal, t.x, t.y, tn, age], o.sliding));
        }
    }
}

/// A formatter of rows `r` of a frame.
type RowFn = fn(&mut String, &Frame, std::ops::Range<usize>);

/// The grain rows `r` of `f` (columns [`GRAIN_COLUMNS`]).
fn grain_rows(s: &mut String, f: &Frame, r: std::ops::Range<usize>) {
    let (mut fb, mut ib) = (zmij::Buffer::new(), itoa::Buffer::new());
    for (i, (ty, vals)) in f.grains[r.clone()].iter().enumerate() {
        s.push_str(ib.format(Grains::id(r.start + i)));
        s.push(' ');
        s.push_str(ib.format(*ty));
        for &v in vals {
            s.push(' ');
            push_f64(s, &mut fb, v);
        }
        s.push('\n');
    }
}

/// The contact rows `r` of `f` in pair order (columns [`CONTACT_COLUMNS`]).
fn contact_rows(s: &mut String, f: &Frame, r: std::ops::Range<usize>) {
    let (mut fb, mut ib) = (zmij::Buffer::new(), itoa::Buffer::new());
    for (i, j, vals, sliding) in &f.contacts[r] {
        s.push_str(ib.format(*i));
        s.push(' ');
        s.push_str(ib.format(*j));
        for &v in vals {
            s.push(' ');
            push_f64(s, &mut fb, v);
        }
        s.push_str(if *sliding { " 1\n" } else { " 0\n" });
    }
}

impl Output {
    fn new(
        grains: Option<AtomicFile>,
        contacts: Option<AtomicFile>,
        index: Option<AtomicFile>,
        domain: Domain,
    ) -> Self {
        Output {
            grains,
            contacts,
            index,
            domain,
            buf: String::with_capacity(1 << 16),
            rows: Vec::new(),
            error: None,
        }
    }

    /// Write frame `f` (rows formatted by the team with `parallel`).
    fn write(&mut self, f: &Frame, parallel: bool) -> Result<()> {
        let Output {
            grains,
            contacts,
            index,
            domain,
            buf: s,
            rows,
            ..
        } = self;
        let Some(grains_file) = grains else {
            return Ok(());
        };
        // one dump's part of the frame: its header, then its rows
        let mut section = |file: &mut AtomicFile, items: &str, columns: &[&str], n, row: RowFn| {
            s.clear();
            let _ = write!(
                s,
                "ITEM: TIMESTEP\n{}\nITEM: NUMBER OF {items}\n{n}\n",
                f.step
            );
            box_bounds(s, domain);
            let _ = writeln!(s, "ITEM: {items} {}", columns.join(" "));
            file.write_all(s.as_bytes())?;
            format_rows(rows, n, parallel, |s, r| row(s, f, r));
            rows.iter()
                .try_for_each(|part| file.write_all(part.as_bytes()))
        };
        section(
            grains_file,
            "ATOMS",
            GRAIN_COLUMNS,
            f.grains.len(),
            grain_rows,
        )?;
        if let Some(cf) = contacts {
            section(
                cf,
                "ENTRIES",
                CONTACT_COLUMNS,
                f.contacts.len(),
                contact_rows,
            )?;
        }
        // the frame is whole in the OS before the index names it
        grains_file.flush()?;
        if let Some(cf) = contacts {
            cf.flush()?;
        }
        s.clear();
        let _ = writeln!(
            s,
            "{} {} {}",
            f.step,
            grains_file.len(),
            contacts.as_ref().map_or(0, |c| c.len())
        );
        if let Some(index) = index {
            index.write_all(s.as_bytes())?;
            index.flush()?;
        }
        Ok(())
    }
}

/// Header line of `frames.idx`.
pub const INDEX_HEADER: &str = "# step grains_dump_end_byte contacts_dump_end_byte\n";

/// The writer thread: write each frame, keep the first error (later frames
/// are dropped so that the files end at the last whole frame).
fn write_frames(
    out: &Mutex<Output>,
    failed: &AtomicBool,
    rx: Receiver<Msg>,
    back: SyncSender<Frame>,
) {
    for msg in rx {
        match msg {
            Msg::Frame(f) => {
                let mut o = lock(out);
                if o.error.is_none() {
                    if let Err(e) = o.write(&f, false) {
                        o.error = Some(e);
                        failed.store(true, Ordering::Release);
                    }
                }
                drop(o);
                let _ = back.try_send(f);
            }
            Msg::Drain(reply) => {
                let _ = reply.send(());
            }
        }
    }
}

impl DumpWriter {
    fn with_output(out: Output, enabled: bool, frames: u64, last_step: Option<u64>) -> Self {
        DumpWriter {
            contacts: out.contacts.is_some(),
            out: Arc::new(Mutex::new(out)),
            failed: Arc::new(AtomicBool::new(false)),
            enabled,
            values: ContactValues::Applied,
            background: false,
            worker: None,
            spare: None,
            frames,
            last_step,
        }
    }

    /// Open `grains.dump` (and `contacts.dump` if wanted) in `dir`.
    pub fn create(dir: &Path, domain: Domain, contacts: bool) -> Result<Self> {
        let mut index = AtomicFile::create(&dir.join("frames.idx"))?;
        index.write_all(INDEX_HEADER.as_bytes())?;
        index.flush()?;
        let grains = AtomicFile::create(&dir.join("grains.dump"))?;
        let contacts = if contacts {
            Some(AtomicFile::create(&dir.join("contacts.dump"))?)
        } else {
            None
        };
        let out = Output::new(Some(grains), contacts, Some(index), domain);
        Ok(Self::with_output(out, true, 0, None))
    }

    /// A writer that writes nothing but keeps the frame bookkeeping (runs
    /// measured in memory only).
    pub fn disabled(domain: Domain) -> Self {
        Self::with_output(Output::new(None, None, None, domain), false, 0, None)
    }

    /// Choose the per-contact force values (default: applied).
    pub fn with_contact_values(mut self, values: ContactValues) -> Self {
        self.values = values;
        self
    }

    /// Write the frames of a system that steps on one thread on a writer
    /// thread of their own (for runs given two or more cores).
    pub fn in_background(mut self, yes: bool) -> Self {
        self.background = yes;
        self
    }

    /// Reopen the dumps of an interrupted run at the offsets of a checkpoint.
    pub fn resume(dir: &Path, domain: Domain, at: &DumpOffsets) -> Result<Self> {
        let grains = AtomicFile::resume(&dir.join("grains.dump"), at.grains)?;
        let contacts = match at.contacts {
            Some(len) => Some(AtomicFile::resume(&dir.join("contacts.dump"), len)?),
            None => None,
        };
        let index = AtomicFile::resume(&dir.join("frames.idx"), at.index)?;
        let out = Output::new(Some(grains), contacts, Some(index), domain);
        Ok(Self::with_output(out, true, at.frames, at.last_step))
    }

    /// Wait until the writer thread has written every frame handed to it.
    fn drain(&self) {
        if let Some(w) = &self.worker {
            let (tx, rx) = sync_channel(1);
            if w.tx.send(Msg::Drain(tx)).is_ok() {
                let _ = rx.recv();
            }
        }
    }

    /// The writer thread's first error so far, taken (the lock only once
    /// the thread has failed, or to report a foreground write's error).
    fn take_error(&self) -> Result<()> {
        if self.worker.is_some() && !self.failed.load(Ordering::Acquire) {
            return Ok(());
        }
        match lock(&self.out).error.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// The writer thread's first error, once every frame is written.
    fn check(&mut self) -> Result<()> {
        self.drain();
        self.take_error()
    }

    /// Current offsets (once every frame handed over is written).
    pub fn offsets(&self) -> DumpOffsets {
        self.drain();
        let o = lock(&self.out);
        DumpOffsets {
            grains: o.grains.as_ref().map_or(0, |g| g.len()),
            contacts: o.contacts.as_ref().map(|c| c.len()),
            index: o.index.as_ref().map_or(0, |i| i.len()),
            frames: self.frames,
            last_step: self.last_step,
        }
    }

    /// Sync all files to disk (before a checkpoint names their lengths).
    pub fn sync(&mut self) -> Result<()> {
        self.check()?;
        let mut o = lock(&self.out);
        if let Some(g) = &mut o.grains {
            g.sync()?;
        }
        if let Some(c) = &mut o.contacts {
            c.sync()?;
        }
        match &mut o.index {
            Some(i) => i.sync(),
            None => Ok(()),
        }
    }

    /// Write the current state as one frame of each dump.
    pub fn frame(&mut self, sys: &System) -> Result<()> {
        if self.enabled {
            let contacts = self.contacts;
            let mut f = self
                .spare
                .take()
                .or_else(|| self.worker.as_ref().and_then(|w| w.back.try_recv().ok()))
                .unwrap_or_default();
            f.fill(sys, self.values, contacts);
            if self.background && !sys.steps_in_parallel() {
                self.hand_over(f)?;
            } else {
                self.check()?;
                lock(&self.out).write(&f, true)?;
                self.spare = Some(f);
            }
        }
        self.frames += 1;
        self.last_step = Some(sys.step);
        Ok(())
    }

    /// Give frame `f` to the writer thread (started on first use).
    fn hand_over(&mut self, f: Frame) -> Result<()> {
        if self.worker.is_none() {
            let (tx, rx) = sync_channel(2);
            let (back_tx, back) = sync_channel(2);
            let (out, failed) = (Arc::clone(&self.out), Arc::clone(&self.failed));
            let handle = std::thread::Builder::new()
                .name("granflow-dumps".into())
                .spawn(move || write_frames(&out, &failed, rx, back_tx))
                .map_err(|e| Error::io(Path::new("grains.dump"), e))?;
            self.worker = Some(Worker { tx, back, handle });
        }
        if let Some(w) = &self.worker {
            if w.tx.send(Msg::Frame(f)).is_err() {
                // the thread ended: its error (or panic) is reported below
                return self.stop_worker();
            }
        }
        // an error of an earlier frame stops the run here
        self.take_error()
    }

    /// End the writer thread after its last frame; its error, if any.
    fn stop_worker(&mut self) -> Result<()> {
        if let Some(w) = self.worker.take() {
            drop(w.tx);
            if w.handle.join().is_err() {
                let o = lock(&self.out);
                let file = o
                    .grains
                    .as_ref()
                    .map_or(Path::new("grains.dump"), |g| g.path());
                return Err(Error::io(
                    file,
                    std::io::Error::other("the dump writer thread panicked"),
                ));
            }
        }
        self.take_error()
    }

    /// Finish all files (rename into place).
    pub fn finish(mut self) -> Result<()> {
        self.stop_worker()?;
        let mut o = lock(&self.out);
        if let Some(g) = o.grains.take() {
            g.finish()?;
        }
        if let Some(c) = o.contacts.take() {
            c.finish()?;
        }
        match o.index.take() {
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

    /// A write that fails on the writer thread (here: a grains file opened
    /// read-only) is reported by the stepping thread's next call that
    /// checks (the frame handed over, or the next check), naming the file,
    /// although the stepping thread no longer takes the files' lock per
    /// frame.
    #[test]
    fn an_error_of_the_writer_thread_is_reported_naming_the_file() {
        let root = Path::new(env!("GRANFLOW_REPO_ROOT"));
        let scene = crate::scene::Scene::load(&root.join("scenes/couette.toml")).expect("scene");
        let sys = System::new(&scene).expect("system");
        assert!(!sys.steps_in_parallel());
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("grains.dump");
        std::fs::write(&path, b"").expect("file");
        let bad = AtomicFile {
            path: path.clone(),
            tmp: path.clone(),
            w: BufWriter::new(File::open(&path).expect("read-only")),
            written: 0,
        };
        let out = Output::new(Some(bad), None, None, scene.domain);
        let mut w = DumpWriter::with_output(out, true, 0, None).in_background(true);
        // the writer thread may fail the frame before `frame` returns (then
        // `frame` reports it) or after (then the next check does)
        let first = w.frame(&sys);
        assert!(w.worker.is_some(), "written on the writer thread");
        let e = match first {
            Err(e) => e,
            Ok(()) => w.check().expect_err("the writer thread's error"),
        };
        assert!(e.to_string().contains("grains.dump"), "{e}");
        // taken once: the files stay as the failed frame left them
        assert!(w.check().is_ok());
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
                pool.install(|| format_rows(&mut parts, n, true, row));
                let mut want = String::new();
                row(&mut want, 0..n);
                assert_eq!(parts.concat(), want, "{threads} threads, {n} rows");
            }
            assert_eq!(parts.len(), threads);
        }
    }
}
