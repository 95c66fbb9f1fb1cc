//! `cargo xtask calibrate [--records DIR] [--out DIR]`: the calibration chain
//! (docs/calibration.md) from committed run records, running nothing.
//! Reads `DIR/<scene>/<engine>-s<seed>.json` (default golden/full) for the
//! full tier's Couette ramps and thick layers, writes `OUT/calibration.json`,
//! `OUT/calibration.md` and the PNG plots (default target/calibrate).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use granflow::calibrate::layer::LayerRun;
use granflow::calibrate::{self, Calibration, Run};
use granflow::compare::analysis::checks_table;
use granflow::compare::suite::{RunRecord, StatScene};
use granflow::dump::writer::write_atomic;
use granflow::table::write_table;

use crate::calibrate_render as render;

const USAGE: &str = "usage: cargo xtask calibrate [--records DIR] [--out DIR]";

/// Options.
pub struct Opts {
    /// Records directory.
    pub records: PathBuf,
    /// Output directory.
    pub out: PathBuf,
}

fn parse(root: &Path, args: &[String]) -> Result<Opts> {
    let mut o = Opts {
        records: root.join("golden/full"),
        out: root.join("target/calibrate"),
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--records" => o.records = PathBuf::from(it.next().context(USAGE)?),
            "--out" => o.out = PathBuf::from(it.next().context(USAGE)?),
            other => bail!("unknown option {other}; {USAGE}"),
        }
    }
    Ok(o)
}

/// Compute the calibration from `records` and write it into `out`.
pub fn calibrate_into(root: &Path, records: &Path, out: &Path) -> Result<Calibration> {
    let (couette, layers) = granflow::calibrate::records::load(root, records)?;
    if couette.is_empty() {
        bail!(
            "{}: no Couette ramp records (expected <scene>/<engine>-s<seed>.json, e.g. couette-p20/native-s1.json)",
            records.display()
        );
    }
    write(out, &couette, &layers)
}

/// The calibration of a full validation's records, written into `out`.
pub fn calibrate_stat(
    root: &Path,
    out: &Path,
    stat: &[(StatScene, Vec<RunRecord>, Vec<RunRecord>)],
) -> Result<Calibration> {
    let mut couette = Vec::new();
    let mut layers = Vec::new();
    for (s, native, reference) in stat {
        let recs: Vec<(PathBuf, RunRecord)> = native
            .iter()
            .chain(reference)
            .map(|r| {
                (
                    PathBuf::from(format!("{}/{}-s{}", s.name, r.engine, r.seed)),
                    r.clone(),
                )
            })
            .collect();
        let (c, l) = granflow::calibrate::records::typed_runs(root, s, &recs)?;
        couette.extend(c);
        layers.extend(l);
    }
    write(out, &couette, &layers)
}

fn write(out: &Path, couette: &[Run], layers: &[LayerRun]) -> Result<Calibration> {
    let cal = calibrate::calibrate(couette, layers);
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let json = serde_json::to_vec_pretty(&cal)?;
    write_atomic(&out.join("calibration.json"), &json)?;
    write_table(
        out,
        "constants",
        &calibrate::constants_table(&cal.constants),
    )?;
    write_table(out, "checks", &checks_table(&cal.checks))?;
    let plots = render::plots(out, &cal)?;
    write_atomic(
        &out.join("calibration.md"),
        render::markdown(&cal, &plots).as_bytes(),
    )?;
    Ok(cal)
}

/// The task.
pub fn run(root: &Path, args: &[String]) -> Result<()> {
    let o = parse(root, args)?;
    let cal = calibrate_into(root, &o.records, &o.out)?;
    let failed = cal.checks.iter().filter(|c| !c.pass).count();
    eprintln!(
        "calibration: {} constants, {} cross-engine checks ({failed} failed) -> {}",
        cal.constants.len(),
        cal.checks.len(),
        o.out.join("calibration.md").display()
    );
    Ok(())
}
