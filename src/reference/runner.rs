//! Runs a reference binary on a deck directory: streams its screen output,
//! and on failure surfaces the engine's own `ERROR` line and exit status.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

use crate::error::{Error, Result};

use super::{Engine, CONTACT_DUMP, DECK_FILE, GRAIN_DUMP};

/// Command that installs the reference engines (Debian packages).
pub const INSTALL_HINT: &str = "apt-get install -y lammps liggghts";

/// Outcome of a successful reference run.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// Engine run.
    pub engine: Engine,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// Lines the engine printed.
    pub lines: usize,
}

/// Is the engine's binary on PATH?
pub fn available(engine: Engine) -> bool {
    find_binary(engine.binary()).is_some()
}

fn find_binary(name: &str) -> Option<std::path::PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// Run `engine` on `dir/in.deck` with `dir` as working directory. Previous
/// dumps in `dir` are removed first (decks append across segments).
/// `echo` receives every line the engine prints (progress).
pub fn run_deck(engine: Engine, dir: &Path, mut echo: impl FnMut(&str)) -> Result<RunReport> {
    let bin = engine.binary();
    let Some(exe) = find_binary(bin) else {
        return Err(Error::EngineMissing {
            binary: bin.into(),
            install: INSTALL_HINT.into(),
        });
    };
    for f in [GRAIN_DUMP, CONTACT_DUMP, "log.lammps", "log.liggghts"] {
        let p = dir.join(f);
        if p.exists() {
            std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
        }
    }
    let log = format!("log.{}", engine.name());
    let started = std::time::Instant::now();
    let mut child = Command::new(&exe)
        .current_dir(dir)
        .args(["-in", DECK_FILE, "-log", &log])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| Error::io(&exe, e))?;
    let stderr = child.stderr.take();
    // drain stderr on a thread so that neither pipe can fill up and block
    let err_thread = std::thread::spawn(move || {
        let mut lines = Vec::new();
        if let Some(e) = stderr {
            for l in BufReader::new(e).lines().map_while(|l| l.ok()) {
                lines.push(l);
            }
        }
        lines
    });
    let mut error_line: Option<String> = None;
    let mut tail: std::collections::VecDeque<String> = Default::default();
    let mut lines = 0usize;
    if let Some(out) = child.stdout.take() {
        for l in BufReader::new(out).lines().map_while(|l| l.ok()) {
            lines += 1;
            echo(&l);
            if error_line.is_none() && l.contains("ERROR") {
                error_line = Some(l.trim().to_string());
            }
            tail.push_back(l);
            if tail.len() > 20 {
                tail.pop_front();
            }
        }
    }
    let status = child.wait().map_err(|e| Error::io(&exe, e))?;
    let err_lines = err_thread.join().unwrap_or_default();
    for l in &err_lines {
        echo(l);
        if error_line.is_none() && l.contains("ERROR") {
            error_line = Some(l.trim().to_string());
        }
    }
    // LAMMPS sometimes exits 0 after an ERROR on some code paths
    if !status.success() || error_line.is_some() {
        let context = if error_line.is_some() {
            String::new()
        } else {
            tail.iter()
                .chain(err_lines.iter().rev().take(5))
                .cloned()
                .collect::<Vec<_>>()
                .join("\n")
        };
        return Err(Error::EngineFailed {
            binary: bin.into(),
            dir: dir.to_path_buf(),
            status: status
                .code()
                .map_or("killed by a signal".into(), |c| format!("exit status {c}")),
            error_line: error_line.unwrap_or_else(|| "(no ERROR line printed)".into()),
            context,
        });
    }
    Ok(RunReport {
        engine,
        wall_s: started.elapsed().as_secs_f64(),
        lines,
    })
}
