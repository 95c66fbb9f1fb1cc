//! CI guard: the committed decks under `reference-inputs/` are what the
//! scenes generate (the check of `cargo xtask decks --check`).

#[test]
fn reference_inputs_are_up_to_date() {
    let root = &crate::common::root();
    let problems = granflow::reference::inputs::check(root).expect("generate decks");
    assert!(
        problems.is_empty(),
        "reference-inputs/ is stale; run `cargo xtask decks` and commit:\n{}",
        problems.join("\n")
    );
}
