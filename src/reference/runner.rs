//! Runs a reference binary on a deck directory: streams its screen output,
//! and on failure surfaces the engine's own `ERROR` line and exit status.
//! The binary is started directly (serial) or through a [`Launcher`]
//! (`mpirun -np 8 lmp`, from `--lmp` or `GRANFLOW_LMP`); the rank count
//! LAMMPS ran on is read back from its log.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};

use crate::error::{Error, Result};

use super::{Engine, DECK_FILE};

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
    /// MPI ranks the engine reported (`Loop time of … on N procs`; 1 if
    /// the log names none).
    pub ranks: u32,
}

/// Environment variable holding the command that starts LAMMPS (e.g.
/// `mpirun -np 8 lmp`); `GRANFLOW_LIGGGHTS` likewise for LIGGGHTS.
pub const LMP_ENV: &str = "GRANFLOW_LMP";

/// The command line that starts a reference engine: the engine's binary
/// (serial) or a launcher ending in it, split on whitespace (no shell
/// quoting: a wrapper script covers anything more).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Launcher {
    words: Vec<String>,
}

impl Launcher {
    /// The engine's binary on PATH, serial.
    pub fn serial(engine: Engine) -> Self {
        Launcher {
            words: vec![engine.binary().to_string()],
        }
    }

    /// A launcher from a command line (`mpirun -np 8 lmp`); `what` names
    /// where it came from in the error for an empty one.
    pub fn parse(cmd: &str, what: &str) -> Result<Self> {
        let words: Vec<String> = cmd.split_whitespace().map(str::to_string).collect();
        if words.is_empty() {
            return Err(Error::SceneInvalid {
                file: what.into(),
                field: "launcher".into(),
                message: "empty command; give the engine's command line, e.g.                           \"mpirun -np 8 lmp\", or leave it unset for the serial binary"
                    .into(),
            });
        }
        Ok(Launcher { words })
    }

    /// The environment variable of an engine's launcher.
    pub fn env_var(engine: Engine) -> &'static str {
        match engine {
            Engine::Lammps => LMP_ENV,
            Engine::Liggghts => "GRANFLOW_LIGGGHTS",
        }
    }

    /// The launcher of a run: `flag` (a `--lmp` value) if given, else the
    /// engine's environment variable if set, else the serial binary.
    pub fn choose(engine: Engine, flag: Option<&str>) -> Result<Self> {
        let var = Self::env_var(engine);
        match (flag, std::env::var(var)) {
            (Some(cmd), _) => Self::parse(cmd, "--lmp"),
            (None, Ok(cmd)) => Self::parse(&cmd, var),
            (None, Err(_)) => Ok(Self::serial(engine)),
        }
    }

    /// The command line, as given.
    pub fn command_line(&self) -> String {
        self.words.join(" ")
    }

    /// The program it starts (first word).
    fn program(&self) -> &str {
        &self.words[0]
    }
}

/// The rank count in a LAMMPS/LIGGGHTS log: `Loop time of T on N procs`.
pub fn ranks_in_log(log: &str) -> Option<u32> {
    log.lines().find_map(|l| {
        let rest = l.strip_prefix("Loop time of ")?;
        let mut w = rest.split_whitespace();
        let (_, on, n) = (w.next()?, w.next()?, w.next()?);
        (on == "on").then(|| n.parse().ok()).flatten()
    })
}

/// Open MPI settings for an engine started alone (one rank, no `mpirun`),
/// each set only where the environment has none: `ess_singleton_isolated`
/// (no `orted` daemon for a singleton) and `pml ob1` (no probe of the
/// network transports). The Debian `lmp` and `liggghts` link Open MPI 4.1;
/// their start took 0.40 s with the defaults and 0.06 s with these, the
/// run itself unchanged (docs/reference.md, "Launching LAMMPS (MPI)").
/// Never for a launcher: a cluster's `mpirun` picks its own transports.
pub const SERIAL_MPI_ENV: [(&str, &str); 2] = [
    ("OMPI_MCA_ess_singleton_isolated", "1"),
    ("OMPI_MCA_pml", "ob1"),
];

/// The Open MPI setting of the base of a process's session directory.
const SESSION_BASE: &str = "OMPI_MCA_orte_tmpdir_base";

/// The session directory base of one serial engine start, removed (with
/// what Open MPI left in it) when dropped: keep it until the engine has
/// exited.
#[derive(Debug)]
pub struct MpiSession(Option<PathBuf>);

impl Drop for MpiSession {
    fn drop(&mut self) {
        if let Some(d) = &self.0 {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

/// Apply [`SERIAL_MPI_ENV`] to a serial engine's command, and give the
/// start a session directory base of its own (unless the environment sets
/// one): Open MPI 4.1 singletons started at once share
/// `/tmp/ompi.<host>.<uid>`, which one of them may remove as another
/// creates its directory in it, and the second fails in `MPI_Init`
/// ("ORTE_ERROR_LOG ... session_dir.c at line 107"): 2 of 630 trivial decks
/// started six at a time, none of 600 with a base each (docs/reference.md,
/// "Launching LAMMPS (MPI)"). A base that cannot be made leaves Open MPI's
/// default.
pub fn serial_mpi_start(cmd: &mut Command) -> MpiSession {
    for (k, v) in SERIAL_MPI_ENV {
        if std::env::var_os(k).is_none() {
            cmd.env(k, v);
        }
    }
    if std::env::var_os(SESSION_BASE).is_some() {
        return MpiSession(None);
    }
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let base = std::env::temp_dir().join(format!("granflow-mpi-{}-{n}", std::process::id()));
    match std::fs::create_dir_all(&base) {
        Ok(()) => {
            cmd.env(SESSION_BASE, &base);
            MpiSession(Some(base))
        }
        Err(_) => MpiSession(None),
    }
}

/// Identity of a reference engine as `launcher` starts it, for the reuse of
/// its finished runs: a hash of the launcher's command line and of the
/// `-h` text of the engine's binary on PATH (its version, packages and
/// build settings; the Debian `lmp` is a stub over `liblammps.so`, so its
/// own bytes would miss an upgrade), once per process, engine and command
/// line; "absent" when the binary cannot be started. A launcher is not run
/// with `-h` (it may submit a job), so a binary it names elsewhere than on
/// PATH counts only through its command line.
pub fn engine_id(engine: Engine, launcher: &Launcher) -> String {
    use std::collections::HashMap;
    use std::sync::{Mutex, OnceLock};
    static IDS: OnceLock<Mutex<HashMap<String, String>>> = OnceLock::new();
    let line = launcher.command_line();
    let key = format!("{} {line}", engine.name());
    let ids = IDS.get_or_init(Default::default);
    let lock = || ids.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(id) = lock().get(&key) {
        return id.clone();
    }
    let help = find_binary(engine.binary()).and_then(|bin| {
        let mut cmd = Command::new(bin);
        let _session = serial_mpi_start(&mut cmd);
        let out = cmd.arg("-h").stdin(Stdio::null()).output().ok()?;
        Some(out.stdout)
    });
    let id = match help {
        Some(mut text) => {
            text.push(0);
            text.extend_from_slice(line.as_bytes());
            format!("{:016x}", crate::checkpoint::fnv1a(&text))
        }
        None => "absent".into(),
    };
    lock().insert(key, id.clone());
    id
}

/// Is the engine's binary on PATH?
pub fn available(engine: Engine) -> bool {
    find_binary(engine.binary()).is_some()
}

fn find_binary(name: &str) -> Option<std::path::PathBuf> {
    if name.contains('/') {
        let p = std::path::PathBuf::from(name);
        return p.is_file().then_some(p);
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// Run `engine` on `dir/in.deck` with `dir` as working directory. Previous
/// dumps in `dir` are removed first (decks append across segments).
/// `echo` receives every line the engine prints (progress).
pub fn run_deck(engine: Engine, dir: &Path, echo: impl FnMut(&str)) -> Result<RunReport> {
    run_deck_with(engine, &Launcher::serial(engine), dir, echo)
}

/// [`run_deck`] started through `launcher` (its first word found on PATH).
pub fn run_deck_with(
    engine: Engine,
    launcher: &Launcher,
    dir: &Path,
    mut echo: impl FnMut(&str),
) -> Result<RunReport> {
    let exe = binary_of(engine, launcher)?;
    super::remove_dumps(dir)?;
    for f in ["log.lammps", "log.liggghts"] {
        let p = dir.join(f);
        if p.exists() {
            std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
        }
    }
    let log = format!("log.{}", engine.name());
    let started = std::time::Instant::now();
    let mut cmd = Command::new(&exe);
    // kept until the engine has exited
    let _session = (launcher.words == [engine.binary()]).then(|| serial_mpi_start(&mut cmd));
    let mut child = cmd
        .current_dir(dir)
        .args(&launcher.words[1..])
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
    let mut out = Output::default();
    if let Some(stdout) = child.stdout.take() {
        for l in BufReader::new(stdout).lines().map_while(|l| l.ok()) {
            echo(&l);
            out.stdout_line(l);
        }
    }
    let status = child.wait().map_err(|e| Error::io(&exe, e))?;
    out.stderr = err_thread.join().unwrap_or_default();
    for l in &out.stderr {
        echo(l);
    }
    let lines = out.lines;
    out.check(launcher, dir, status)?;
    let wall_s = started.elapsed().as_secs_f64();
    let ranks = std::fs::read_to_string(dir.join(&log))
        .ok()
        .and_then(|l| ranks_in_log(&l))
        .unwrap_or(1);
    Ok(RunReport {
        engine,
        wall_s,
        lines,
        ranks,
    })
}

/// The executable of `launcher`'s program, or the error that says how to
/// install the engine or correct the launcher.
fn binary_of(engine: Engine, launcher: &Launcher) -> Result<PathBuf> {
    let bin = launcher.program();
    find_binary(bin).ok_or_else(|| {
        let install = if launcher.words.len() == 1 && bin == engine.binary() {
            INSTALL_HINT.to_string()
        } else {
            format!(
                "correct the launcher `{}` (from --lmp or {})",
                launcher.command_line(),
                Launcher::env_var(engine)
            )
        };
        Error::EngineMissing {
            binary: bin.into(),
            install,
        }
    })
}

/// What a reference run printed: its stdout lines (counted, the last 20
/// kept), its stderr, and the first line of either with "ERROR".
#[derive(Default)]
struct Output {
    lines: usize,
    tail: std::collections::VecDeque<String>,
    stderr: Vec<String>,
    error_line: Option<String>,
}

impl Output {
    fn stdout_line(&mut self, l: String) {
        self.lines += 1;
        if self.error_line.is_none() && l.contains("ERROR") {
            self.error_line = Some(l.trim().to_string());
        }
        self.tail.push_back(l);
        if self.tail.len() > 20 {
            self.tail.pop_front();
        }
    }

    /// The run failed if it exited unsuccessfully or printed an ERROR line
    /// (LAMMPS sometimes exits 0 after an ERROR on some code paths): the
    /// error holds that line, or without one the last lines of its output.
    fn check(mut self, launcher: &Launcher, dir: &Path, status: ExitStatus) -> Result<()> {
        if self.error_line.is_none() {
            self.error_line = self
                .stderr
                .iter()
                .find(|l| l.contains("ERROR"))
                .map(|l| l.trim().to_string());
        }
        if status.success() && self.error_line.is_none() {
            return Ok(());
        }
        let context = if self.error_line.is_some() {
            String::new()
        } else {
            self.tail
                .iter()
                .chain(self.stderr.iter().rev().take(5))
                .cloned()
                .collect::<Vec<_>>()
                .join("\n")
        };
        Err(Error::EngineFailed {
            binary: launcher.command_line(),
            dir: dir.to_path_buf(),
            status: status
                .code()
                .map_or("killed by a signal".into(), |c| format!("exit status {c}")),
            error_line: self
                .error_line
                .unwrap_or_else(|| "(no ERROR line printed)".into()),
            context,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rank_count_is_read_from_the_loop_time_line() {
        let log = "LAMMPS (29 Sep 2021)\nLoop time of 1.25 on 8 procs for 100 steps with 5 atoms\n";
        assert_eq!(ranks_in_log(log), Some(8));
        assert_eq!(
            ranks_in_log("Loop time of 0.5 on 1 procs for 1 steps"),
            Some(1)
        );
        assert_eq!(ranks_in_log("no loop here"), None);
    }

    #[test]
    fn launcher_words_are_split_and_an_empty_one_is_refused() {
        let l = Launcher::parse("  mpirun -np 8\tlmp ", "--lmp").expect("launcher");
        assert_eq!(l.command_line(), "mpirun -np 8 lmp");
        assert_eq!(l.program(), "mpirun");
        let err = Launcher::parse("   ", "GRANFLOW_LMP").expect_err("empty");
        assert!(err.to_string().contains("GRANFLOW_LMP"), "{err}");
        let flag = Launcher::choose(Engine::Lammps, Some("lmp -sf omp")).expect("flag");
        assert_eq!(flag.command_line(), "lmp -sf omp");
    }
}
