//! Run records of the full tier as the calibration's typed input: every
//! `<dir>/<scene>/<engine>-s<seed>.json` present for the full tier's Couette
//! ramps and thick layers, with the scene's plate weight, speed and width.

use std::path::{Path, PathBuf};

use super::layer::LayerRun;
use super::Run;
use crate::compare::suite::{statistical_set, RunRecord, StatKind, StatScene, Tier};
use crate::scene::Scene;
use crate::{Error, Result};

/// The record files of one scene directory, sorted (engine, then seed).
fn record_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(Vec::new());
    };
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    Ok(paths)
}

fn read_record(path: &Path) -> Result<RunRecord> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::Record {
        file: path.into(),
        message: format!(
            "not a run record ({e}); regenerate it with `cargo xtask validate --full`"
        ),
    })
}

/// The typed runs of one full-tier scene's records (`path` names them in errors).
pub fn typed_runs(
    root: &Path,
    s: &StatScene,
    recs: &[(PathBuf, RunRecord)],
) -> Result<(Vec<Run>, Vec<LayerRun>)> {
    let mut couette = Vec::new();
    let mut layers = Vec::new();
    let scene_path = root.join(&s.path);
    let scene = Scene::load(&scene_path)?;
    let p_ext = scene.p_ext.ok_or_else(|| Error::SceneInvalid {
        file: scene_path.clone(),
        field: "p_ext".into(),
        message: "the calibration needs the plate load".into(),
    })?;
    for (path, r) in recs {
        match s.kind {
            StatKind::Ramp => couette.push(Run::from_record(r, p_ext)),
            StatKind::Layer => {
                let stop = r.stops.last().cloned().ok_or_else(|| Error::Record {
                    file: path.clone(),
                    message: "no stop: the run did not finish".into(),
                })?;
                layers.push(LayerRun {
                    scene: r.scene.clone(),
                    engine: r.engine.clone(),
                    seed: r.seed,
                    p_ext,
                    v: scene.plate_velocity(),
                    lx: scene.domain.lx,
                    stop,
                });
            }
            StatKind::Relax => {}
        }
    }
    Ok((couette, layers))
}

/// The Couette ramp runs and the thick-layer runs under `dir`
/// (`<dir>/<scene>/<engine>-s<seed>.json`, the layout of golden/full).
pub fn load(root: &Path, dir: &Path) -> Result<(Vec<Run>, Vec<LayerRun>)> {
    let mut couette = Vec::new();
    let mut layers = Vec::new();
    for s in statistical_set(Tier::Full) {
        let recs = record_files(&dir.join(&s.name))?
            .into_iter()
            .map(|p| read_record(&p).map(|r| (p, r)))
            .collect::<Result<Vec<_>>>()?;
        let (c, l) = typed_runs(root, &s, &recs)?;
        couette.extend(c);
        layers.extend(l);
    }
    Ok((couette, layers))
}
