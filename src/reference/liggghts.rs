//! LIGGGHTS 3.8 decks (placeholder, filled in below).
use crate::error::Result;
use crate::scene::Scene;

/// The LIGGGHTS deck and data file of a scene.
pub fn generate(_scene: &Scene, _source: &str) -> Result<(String, String)> {
    todo!()
}
