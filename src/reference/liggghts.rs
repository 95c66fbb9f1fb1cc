//! LIGGGHTS 3.8 decks (filled in below).
use crate::error::Result;
use crate::scene::Scene;

/// LIGGGHTS contact-dump column names and the native names they map to.
pub const CONTACT_ALIASES: &[(&str, &str)] = &[];

/// The LIGGGHTS deck and data file of a scene.
pub fn generate(_scene: &Scene, _source: &str) -> Result<(String, String)> {
    todo!()
}
