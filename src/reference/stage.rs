//! A reference run into a directory that may hold an earlier one
//! (`granflow deck --run --out OUT`): the deck, the data file, the scene and
//! the engine's dumps and log are written in `OUT/.run.partial/` and moved
//! into OUT only once the run passed its checks ([`Stage::publish`]). A run
//! that fails, or is killed, leaves OUT's previous output whole
//! (docs/reference.md).
//!
//! Invariants:
//! - OUT holds the files of one finished run, or none, except while a
//!   publish is under way;
//! - a publish under way is marked by `OUT/.run.partial/publish`, the list
//!   of the new run's files, written before the first file moves; the next
//!   [`Stage::begin`] in OUT finishes it before anything else, so a kill
//!   during the moves never leaves a mix of two runs;
//! - a staging directory without that list is a failed or killed run, and
//!   the next [`Stage::begin`] removes it.

use std::path::{Path, PathBuf};

use crate::dump::writer::write_atomic;
use crate::error::{Error, Result};

/// The staging directory inside OUT.
pub const STAGE_DIR: &str = ".run.partial";

/// The list of files being moved into OUT (in [`STAGE_DIR`]).
const PUBLISH_LIST: &str = "publish";

/// The logs either reference engine writes into its directory.
const LOGS: [&str; 2] = ["log.lammps", "log.liggghts"];

/// A run being made in `OUT/.run.partial/`.
#[derive(Debug)]
pub struct Stage {
    out: PathBuf,
    dir: PathBuf,
    /// The previous run's publish was interrupted and has been finished.
    pub finished_earlier: bool,
}

impl Stage {
    /// Begin a run into `out` (created if missing): finish a publish a kill
    /// interrupted, remove a failed or killed run's staging directory, and
    /// make a fresh one. Nothing of OUT's own files is touched.
    pub fn begin(out: &Path) -> Result<Stage> {
        super::create_out_dir(out)?;
        let dir = out.join(STAGE_DIR);
        let finished_earlier = dir.join(PUBLISH_LIST).exists();
        if finished_earlier {
            move_listed(out, &dir)?;
        } else if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        }
        std::fs::create_dir(&dir).map_err(|e| Error::io(&dir, e))?;
        Ok(Stage {
            out: out.to_path_buf(),
            dir,
            finished_earlier,
        })
    }

    /// The directory the run writes in.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Move the staged run into OUT, replacing the previous run's files
    /// (its dumps and logs that the new run does not write are removed).
    pub fn publish(self) -> Result<()> {
        let mut names = Vec::new();
        let rd = std::fs::read_dir(&self.dir).map_err(|e| Error::io(&self.dir, e))?;
        for entry in rd {
            let entry = entry.map_err(|e| Error::io(&self.dir, e))?;
            if entry.path().is_file() {
                names.push(entry.file_name().to_string_lossy().into_owned());
            }
        }
        names.sort();
        let list = names.iter().map(|n| format!("{n}\n")).collect::<String>();
        write_atomic(&self.dir.join(PUBLISH_LIST), list.as_bytes())?;
        move_listed(&self.out, &self.dir)
    }
}

/// Carry out the publish that `dir`'s list describes. Each step can be
/// repeated after a kill: stale files are those not on the list, and a
/// listed file already moved is no longer in `dir`.
fn move_listed(out: &Path, dir: &Path) -> Result<()> {
    let list_path = dir.join(PUBLISH_LIST);
    let list = std::fs::read_to_string(&list_path).map_err(|e| Error::io(&list_path, e))?;
    let listed: Vec<&str> = list.lines().filter(|l| !l.is_empty()).collect();
    let mut previous = crate::dump::dump_files(out);
    previous.extend(LOGS.iter().map(|l| out.join(l)).filter(|p| p.exists()));
    for p in previous {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if !listed.contains(&name) {
            std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
        }
    }
    for name in &listed {
        let from = dir.join(name);
        if from.exists() {
            let to = out.join(name);
            std::fs::rename(&from, &to).map_err(|e| Error::io(&from, e))?;
        }
    }
    std::fs::remove_dir_all(dir).map_err(|e| Error::io(dir, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(p: &Path, text: &str) {
        std::fs::write(p, text).expect("write");
    }

    fn read(p: &Path) -> String {
        std::fs::read_to_string(p).expect("read")
    }

    /// OUT with an earlier run's deck, text dumps and LIGGGHTS log.
    fn earlier_run(out: &Path) {
        std::fs::create_dir_all(out).expect("mkdir");
        for (name, text) in [
            ("in.deck", "old deck"),
            ("grains.dump", "old grains"),
            ("contacts.dump", "old contacts"),
            ("log.liggghts", "old log"),
            ("notes.txt", "the user's"),
        ] {
            write(&out.join(name), text);
        }
    }

    /// A staged run: deck, binary dumps, LAMMPS log (no text grain dump).
    fn new_run(stage: &Stage) {
        for (name, text) in [
            ("in.deck", "new deck"),
            ("grains.0000.bin", "new bin"),
            ("contacts.dump", "new contacts"),
            ("log.lammps", "new log"),
        ] {
            write(&stage.dir().join(name), text);
        }
    }

    fn assert_new_run(out: &Path) {
        assert_eq!(read(&out.join("in.deck")), "new deck");
        assert_eq!(read(&out.join("grains.0000.bin")), "new bin");
        assert_eq!(read(&out.join("contacts.dump")), "new contacts");
        assert_eq!(read(&out.join("log.lammps")), "new log");
        // the earlier run's outputs the new one does not write are gone
        // (measure would otherwise read grains.dump before the binary dumps)
        assert!(!out.join("grains.dump").exists());
        assert!(!out.join("log.liggghts").exists());
        assert_eq!(read(&out.join("notes.txt")), "the user's");
    }

    /// OUT with an earlier run, and a new run staged beside it.
    fn staged() -> (tempfile::TempDir, PathBuf, Stage) {
        let tmp = tempfile::tempdir().expect("tempdir");
        let out = tmp.path().join("out");
        earlier_run(&out);
        let stage = Stage::begin(&out).expect("begin");
        assert!(!stage.finished_earlier);
        new_run(&stage);
        (tmp, out, stage)
    }

    #[test]
    fn a_published_run_replaces_the_earlier_one_and_nothing_else() {
        let (_tmp, out, stage) = staged();
        // until the publish, OUT is the earlier run
        assert_eq!(read(&out.join("grains.dump")), "old grains");
        stage.publish().expect("publish");
        assert_new_run(&out);
        assert!(!out.join(STAGE_DIR).exists());
    }

    #[test]
    fn a_failed_run_leaves_the_earlier_one_and_is_cleared_next_time() {
        let (_tmp, out, stage) = staged();
        drop(stage); // failed: never published
        assert_eq!(read(&out.join("grains.dump")), "old grains");
        assert_eq!(read(&out.join("log.liggghts")), "old log");
        let again = Stage::begin(&out).expect("begin");
        assert!(!again.finished_earlier);
        assert_eq!(std::fs::read_dir(again.dir()).expect("dir").count(), 0);
        assert_eq!(read(&out.join("contacts.dump")), "old contacts");
    }

    #[test]
    fn a_publish_killed_halfway_is_finished_by_the_next_begin() {
        let (_tmp, out, stage) = staged();
        // the state a kill leaves after the list was written, the stale
        // text grain dump removed and the deck moved
        let list = "contacts.dump\ngrains.0000.bin\nin.deck\nlog.lammps\n";
        write(&stage.dir().join(PUBLISH_LIST), list);
        std::fs::remove_file(out.join("grains.dump")).expect("rm");
        std::fs::rename(stage.dir().join("in.deck"), out.join("in.deck")).expect("mv");
        let next = Stage::begin(&out).expect("begin");
        assert!(next.finished_earlier);
        assert_new_run(&out);
        assert_eq!(std::fs::read_dir(next.dir()).expect("dir").count(), 0);
    }
}
