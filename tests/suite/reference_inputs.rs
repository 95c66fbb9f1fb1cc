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

/// `cargo xtask decks` writes the new tree beside the old one and swaps it
/// in (src/reference/inputs.rs): a copy of the scenes with a stale tree and
/// the leftovers of a killed regeneration ends with exactly the generated
/// files, the leftovers gone.
#[test]
fn regenerating_the_inputs_swaps_in_a_whole_tree() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let root = tmp.path();
    copy_tree(&crate::common::root().join("scenes"), &root.join("scenes"));
    let stale = root.join("reference-inputs/lammps/gone/in.deck");
    std::fs::create_dir_all(stale.parent().expect("parent")).expect("mkdir");
    std::fs::write(&stale, "stale").expect("write");
    for leftover in ["reference-inputs.partial", "reference-inputs.old"] {
        std::fs::create_dir_all(root.join(leftover).join("x")).expect("mkdir");
    }
    let n = granflow::reference::inputs::write(root).expect("write");
    assert!(n > 10, "{n} files");
    let problems = granflow::reference::inputs::check(root).expect("check");
    assert!(problems.is_empty(), "{problems:?}");
    assert!(!stale.exists());
    for leftover in ["reference-inputs.partial", "reference-inputs.old"] {
        assert!(!root.join(leftover).exists(), "{leftover} left behind");
    }
}

fn copy_tree(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for e in std::fs::read_dir(from).expect("read_dir") {
        let e = e.expect("entry");
        let (src, dst) = (e.path(), to.join(e.file_name()));
        if src.is_dir() {
            copy_tree(&src, &dst);
        } else {
            std::fs::copy(&src, &dst).expect("copy");
        }
    }
}
