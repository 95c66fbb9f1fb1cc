//! Prepared states of the quick tier: the stages before the first one a
//! check reads (the thick layers' first 9.5 τ of shear from the lattice,
//! the Couette cells' compression, the relaxation cell's compression and
//! fluidization) run once, natively, per seed, and committed as data files
//! that both engines start from, 0.5 τ before the first recorded stage
//! (docs/letter-scenes.md, "Prepared states").
//!
//! Invariant: every state file listed in the manifest is the final state of
//! its seeded preparation scene as the manifest records it (the file's hash
//! and the preparation scene's hash); [`check_states`] says where that no
//! longer holds and `cargo xtask golden --states` rewrites them.

use std::path::Path;

use crate::checkpoint::fnv1a;
use crate::compare::suite::{seeded_scene, statistical_set, Tier};
use crate::dump::writer::write_atomic;
use crate::error::{Error, Result};
use crate::run::{run_scene, RunOptions};
use crate::scene::Scene;

/// The manifest of the committed states, relative to the repository.
pub const MANIFEST: &str = "scenes/letter/quick/states/manifest.json";

/// A statistical scene that starts from prepared states.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The statistical scene (as in `suite::statistical_set`).
    pub scene: String,
    /// The preparation scene, relative to the repository.
    pub prepare: String,
    /// The state file per seed (`{seed}`), relative to the repository; the
    /// statistical scene's `grains.state` names the same files.
    pub state: String,
    /// Seeds prepared (the statistical scene's seeds).
    pub seeds: Vec<u64>,
}

impl Prepared {
    /// The state file of one seed, relative to the repository.
    pub fn state_file(&self, seed: u64) -> String {
        self.state.replace("{seed}", &seed.to_string())
    }
}

/// The quick tier's prepared scenes: every scene of the quick set, each
/// `<base>-quick` prepared by `scenes/letter/quick/prepare/<base>.toml`
/// into `scenes/letter/quick/states/<base>-s<seed>.data`, for its seeds.
pub fn prepared_states() -> Vec<Prepared> {
    statistical_set(Tier::Quick)
        .into_iter()
        .map(|s| {
            let base = s.name.trim_end_matches("-quick").to_string();
            Prepared {
                prepare: format!("scenes/letter/quick/prepare/{base}.toml"),
                state: format!("scenes/letter/quick/states/{base}-s{{seed}}.data"),
                scene: s.name,
                seeds: s.seeds,
            }
        })
        .collect()
}

/// One committed state, as the manifest records it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StateRecord {
    /// The state file, relative to the repository.
    pub file: String,
    /// The preparation scene it is the final state of.
    pub prepare: String,
    /// Its seed.
    pub seed: u64,
    /// FNV-1a of the seeded preparation scene's resolved text.
    pub prepare_hash: String,
    /// FNV-1a of the file's bytes.
    pub file_hash: String,
    /// Steps run.
    pub steps: u64,
    /// Wall seconds of the native run.
    pub wall_s: f64,
}

fn hex(h: u64) -> String {
    format!("{h:016x}")
}

fn file_hash(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    Ok(hex(fnv1a(&bytes)))
}

/// The seeded preparation scene, written into `dir`, and the hash of its
/// resolved text (the TOML of its `extends` chain: what a user edits; not
/// the validated struct, whose layout may change with the code).
fn prepare_scene(root: &Path, p: &Prepared, seed: u64, dir: &Path) -> Result<(Scene, String)> {
    let path = seeded_scene(root, &p.prepare, seed, dir)?;
    let text = Scene::resolved_text(&path)?;
    Ok((Scene::load(&path)?, hex(fnv1a(text.as_bytes()))))
}

/// Run every preparation natively (in `work`), write the states and the
/// manifest. Each file is written atomically; the manifest last.
pub fn write_states(root: &Path, work: &Path) -> Result<Vec<StateRecord>> {
    let mut records = Vec::new();
    for p in prepared_states() {
        for &seed in &p.seeds {
            let dir = work.join(&p.scene).join(format!("s{seed}"));
            let (scene, prepare_hash) = prepare_scene(root, &p, seed, &dir)?;
            let file = root.join(p.state_file(seed));
            if let Some(parent) = file.parent() {
                std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
            }
            let opts = RunOptions {
                no_dumps: true,
                state_out: Some(file.clone()),
                ..RunOptions::new(dir.join("run"))
            };
            let summary = run_scene(&scene, &opts)?;
            records.push(StateRecord {
                file: p.state_file(seed),
                prepare: p.prepare.clone(),
                seed,
                prepare_hash,
                file_hash: file_hash(&file)?,
                steps: summary.steps,
                wall_s: summary.wall_s,
            });
        }
    }
    let mut json = serde_json::to_vec_pretty(&records).expect("serializable");
    json.push(b'\n');
    write_atomic(&root.join(MANIFEST), &json)?;
    Ok(records)
}

/// The manifest's records.
pub fn read_manifest(root: &Path) -> Result<Vec<StateRecord>> {
    let path = root.join(MANIFEST);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::Dump {
        file: path.clone(),
        line: e.line() as u64,
        message: format!("not a state manifest: {e}"),
    })
}

/// Where the committed states no longer are what the manifest says: a
/// missing or changed file, a preparation scene edited since, a seed without
/// a state. Empty when all hold. `work` holds the seeded scenes.
pub fn check_states(root: &Path, work: &Path) -> Result<Vec<String>> {
    let manifest = read_manifest(root)?;
    let mut problems = Vec::new();
    for p in prepared_states() {
        for &seed in &p.seeds {
            let file = p.state_file(seed);
            let Some(r) = manifest.iter().find(|r| r.file == file) else {
                problems.push(format!("{file}: not in {MANIFEST}"));
                continue;
            };
            let dir = work.join(&p.scene).join(format!("s{seed}"));
            let (_, prepare_hash) = prepare_scene(root, &p, seed, &dir)?;
            if (r.prepare.as_str(), r.seed) != (p.prepare.as_str(), seed) {
                problems.push(format!(
                    "{file}: the manifest names {} seed {}",
                    r.prepare, r.seed
                ));
            }
            if r.prepare_hash != prepare_hash {
                problems.push(format!(
                    "{file}: {} changed since the state was written",
                    p.prepare
                ));
            }
            match file_hash(&root.join(&file)) {
                Ok(h) if h == r.file_hash => {}
                Ok(_) => problems.push(format!("{file}: the file changed since it was written")),
                Err(e) => problems.push(format!("{file}: {e}")),
            }
        }
    }
    Ok(problems)
}
