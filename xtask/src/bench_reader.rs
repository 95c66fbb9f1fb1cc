//! `cargo xtask bench-reader [DUMP] [--mb N]`: throughput of the streaming
//! dump reader (MB/s, release build). Without DUMP, a per-grain dump of
//! about N MB (default 1000) is synthesised from a native run of
//! `scenes/verify/settle-200.toml` in a temporary directory.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use granflow::dump::reader::count_frames;
use granflow::run::{run_scene, RunOptions};
use granflow::scene::Scene;

fn synthesise(root: &Path, dir: &Path, mb: u64) -> Result<PathBuf> {
    let scene = Scene::load(&root.join("scenes/verify/settle-200.toml"))?;
    let run = dir.join("run");
    run_scene(&scene, &RunOptions::new(&run))?;
    let frames = std::fs::read(run.join("grains.dump"))?;
    let big = dir.join("big.dump");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&big)?);
    let mut written = 0u64;
    while written < mb << 20 {
        f.write_all(&frames)?;
        written += frames.len() as u64;
    }
    f.flush()?;
    Ok(big)
}

/// Entry point of the subcommand.
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    let mut file = None;
    let mut mb = 1000u64;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--mb" => {
                mb = it
                    .next()
                    .context("--mb needs a number")?
                    .parse()
                    .context("--mb needs a number")?
            }
            s if s.starts_with("--") => bail!("unknown option {s}"),
            s => file = Some(PathBuf::from(s)),
        }
    }
    let tmp = std::env::temp_dir().join(format!("granflow-bench-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let path = match file {
        Some(p) => p,
        None => synthesise(root, &tmp, mb)?,
    };
    let bytes = std::fs::metadata(&path)?.len();
    let t = Instant::now();
    let (frames, rows) = count_frames(&path)?;
    let s = t.elapsed().as_secs_f64();
    println!(
        "{}: {:.1} MB, {frames} frames, {rows} rows in {s:.2} s: {:.0} MB/s, {:.2e} rows/s",
        path.display(),
        bytes as f64 / 1e6,
        bytes as f64 / 1e6 / s,
        rows as f64 / s
    );
    let _ = std::fs::remove_dir_all(&tmp);
    Ok(())
}
