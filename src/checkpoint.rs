//! Checkpoints of a native run (`granflow run --checkpoint-every N`, resumed
//! with `--resume`): the engine's whole dynamic state, where the protocol
//! stands (segment, steps done in it, its start step, completed segments),
//! the byte lengths of every output file and the instability monitor's
//! baseline. JSON with serde_json's `float_roundtrip`: every f64 is restored
//! bit for bit, so a resumed run writes byte-identical output.
//!
//! A checkpoint names the hash of the validated scene it belongs to; resuming
//! with another scene is refused.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dump::writer::{write_atomic, DumpOffsets};
use crate::engine::checkpoint::EngineState;
use crate::error::{Error, Result};
use crate::scene::Scene;

/// File name of the checkpoint in a run directory.
pub const CHECKPOINT_FILE: &str = "checkpoint.json";

/// File name of the last good state written when a run stops unstable.
pub const LAST_GOOD_FILE: &str = "checkpoint-last-good.json";

/// Version of the checkpoint layout.
pub const FORMAT: u32 = 1;

/// A completed protocol segment: index, first and last step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct DoneSegment {
    /// Index into `scene.segments`.
    pub segment: usize,
    /// First step (its setup step).
    pub start_step: u64,
    /// Last step reached.
    pub end_step: u64,
}

/// Where the protocol stands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Segment being run.
    pub segment: usize,
    /// Steps done in it (0: its setup has not run yet).
    pub steps_in_segment: u64,
    /// First step of the current segment (valid when `steps_in_segment > 0`).
    pub segment_start: u64,
    /// Protocol steps done in total.
    pub done: u64,
    /// Completed segments.
    pub records: Vec<DoneSegment>,
}

/// A whole checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Layout version ([`FORMAT`]).
    pub format: u32,
    /// Scene name (for messages).
    pub scene: String,
    /// [`scene_hash`] of the scene.
    pub scene_hash: String,
    /// Protocol position.
    pub progress: Progress,
    /// Dump lengths and frame count.
    pub dumps: DumpOffsets,
    /// Length of `thermo.txt`.
    pub thermo_bytes: u64,
    /// Instability monitor baseline (energy at the last thermo output).
    pub monitor_energy: Option<f64>,
    /// Engine state.
    pub engine: EngineState,
}

/// FNV-1a 64 (owned so that hashes never change with a dependency).
pub(crate) fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

include!("../build/record_sources.rs");

/// Identity of the code that makes a run record: the hash build.rs writes
/// of every source file under src/ but [`NOT_IN_RECORDS`], Cargo.lock, the
/// compiler's version and the profile (docs/performance.md, "Reuse of
/// finished runs"). A record made by other such code is not reused; a
/// change to the analysis, the calibration, the theory, the charts or
/// xtask keeps the finished runs.
pub fn build_id() -> &'static str {
    env!("GRANFLOW_RECORD_BUILD")
}

/// Hash of a validated scene: every field except the path it was read from
/// (a scene moved or reached through `extends` is the same scene).
pub fn scene_hash(scene: &Scene) -> String {
    let mut v = serde_json::to_value(scene).unwrap_or(serde_json::Value::Null);
    if let Some(m) = v.as_object_mut() {
        m.remove("source");
    }
    let bytes = serde_json::to_vec(&v).unwrap_or_default();
    format!("{:016x}", fnv1a(&bytes))
}

impl Checkpoint {
    /// Write atomically to `path`.
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = serde_json::to_vec(self).map_err(|e| {
            Error::io(
                path,
                std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()),
            )
        })?;
        write_atomic(path, &bytes)
    }

    /// Read the checkpoint of a run directory and check it belongs to `scene`.
    pub fn load(dir: &Path, scene: &Scene) -> Result<Checkpoint> {
        let path = dir.join(CHECKPOINT_FILE);
        let bad = |message: String| Error::Checkpoint {
            file: path.clone(),
            message,
        };
        let text = match std::fs::read(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let done = dir.join("summary.json").exists();
                return Err(bad(if done {
                    "no checkpoint: the run in this directory completed (summary.json); \
                     nothing to resume"
                        .into()
                } else {
                    "no checkpoint in this directory; run with --checkpoint-every N to write \
                     them, or start afresh without --resume"
                        .into()
                }));
            }
            Err(e) => return Err(Error::io(&path, e)),
        };
        let cp: Checkpoint = serde_json::from_slice(&text)
            .map_err(|e| bad(format!("not a readable checkpoint: {e}")))?;
        if cp.format != FORMAT {
            return Err(bad(format!(
                "checkpoint layout {} is not this build's {FORMAT}; start the run afresh",
                cp.format
            )));
        }
        let hash = scene_hash(scene);
        if cp.scene_hash != hash {
            return Err(bad(format!(
                "written for scene {:?} (hash {}), not for {} {:?} (hash {hash}); resume with \
                 the scene file the run started with, or start afresh in a new --out",
                cp.scene,
                cp.scene_hash,
                scene.source.display(),
                scene.name
            )));
        }
        Ok(cp)
    }
}

/// Path of the checkpoint in `dir`.
pub fn path_in(dir: &Path) -> PathBuf {
    dir.join(CHECKPOINT_FILE)
}
