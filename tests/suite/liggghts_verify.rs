//! Trajectory-level agreement of the native `liggghts-hooke` contact model
//! with real LIGGGHTS 3.8 (head-on and oblique impacts, LIGGGHTS parameter
//! set: Young's modulus, Poisson ratio, restitution, characteristic velocity).

use crate::common::*;

fn agree(rel: &str, tol: f64) {
    assert_agreement(rel, "liggghts", tol);
}

#[test]
fn liggghts_head_on_agrees() {
    agree("verify/liggghts/head-on.toml", 1e-10);
}

#[test]
fn liggghts_oblique_agrees() {
    agree("verify/liggghts/oblique.toml", 1e-10);
}

/// LIGGGHTS decks with gravity and plates: three disks falling onto a held
/// rough plate while a second plate is pulled by `fix move` and loaded by
/// `fix aveforce` with a δ ramp (`variable delta` redefined per `run`). This scene also pins LIGGGHTS 3.8's history rule: a pair
/// that separates keeps its tangential history until the next neighbour
/// rebuild. The rule was found on this scene run as a single segment: grain 1
/// re-touched plate grain 6 at step 6217 carrying the shear of their contact
/// at step 5982 (no rebuild in between), while a pair separated across the
/// rebuild at step 5917 started afresh; without the rule the runs differed by
/// 1e-3 from step 6217.
#[test]
fn liggghts_plates_and_gravity_agree() {
    if !require("liggghts", "liggghts plates") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let text = plates_scene(
        "[[protocol]]\nkind = \"settle\"\nduration = 0.3\n[[protocol]]\nkind = \"hold\"\nduration = 0.6\ndump_every = 100\n\
         [[protocol]]\nkind = \"ramp\"\ndeltas = [0.5, 1.0]\nsettle = 0.1\nrecord = 0.2\ndump_every = 100\n",
    );
    let p = run_both_text(&text, "liggghts", tmp.path());
    let sc = granflow::scene::Scene::load(&p).expect("scene");
    let c = compare_dir(tmp.path(), "liggghts", sc.domain.lx);
    eprintln!(
        "liggghts plates + gravity: {} frames; max difference {:.2e}",
        c.frames.len(),
        c.max.kinematic().max(c.max.force)
    );
    assert!(
        c.max.kinematic() <= 1e-10 && c.max.force <= 1e-10,
        "{:?}",
        c.max
    );
}

/// `limitForce on` and `ktToKnUser on` (kt = 0.285714286 kn) on the oblique
/// impact.
#[test]
fn liggghts_limit_force_and_kt_to_kn_agree() {
    if !require("liggghts", "liggghts options") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let base = std::fs::read_to_string(scene("verify/liggghts/oblique.toml")).expect("scene");
    let text = base.replace(
        "characteristic_velocity = 1.0",
        "characteristic_velocity = 1.0\nkt_to_kn = true\nlimit_damping = true",
    );
    assert_ne!(text, base);
    let p = run_both_text(&text, "liggghts", tmp.path());
    let deck = std::fs::read_to_string(tmp.path().join("liggghts/in.deck")).expect("deck");
    assert!(deck.contains("limitForce on ktToKnUser on"));
    let sc = granflow::scene::Scene::load(&p).expect("scene");
    let c = compare_dir(tmp.path(), "liggghts", sc.domain.lx);
    eprintln!(
        "liggghts limitForce + ktToKnUser: max difference {:.2e}",
        c.max.kinematic().max(c.max.force)
    );
    assert!(
        c.max.kinematic() <= 1e-10 && c.max.force <= 1e-10,
        "{:?}",
        c.max
    );
}

/// Three disks, a held rough plate and a plate pulled by `fix move` and
/// loaded by `fix aveforce` (−3 − 2δ in y), LIGGGHTS material; `protocol` appended.
fn plates_scene(protocol: &str) -> String {
    format!(
        "dt = 1e-4\n[box]\nlx = 6.0\nly = 8.0\n[grains]\ndiameter = 1.0\n\
[[grains.list]]\nx = 3.02\ny = 1.45\n[[grains.list]]\nx = 3.1\ny = 2.5\ndiameter = 0.9\n\
[[grains.list]]\nx = 2.95\ny = 3.5\ndiameter = 1.1\nomega = 0.5\n[gravity]\ng = 1.0\n\
[contact]\nmodel = \"liggghts-hooke\"\nyoungs_modulus = 5.0e6\npoisson_ratio = 0.3\nrestitution = 0.8\n\
friction = 0.5\ncharacteristic_velocity = 1.0\n\
[[plates]]\nname = \"bottom\"\ny = 0.5\ndiameter = 1.0\ndrive_x = {{ mode = \"fixed\" }}\ndrive_y = {{ mode = \"fixed\" }}\n\
[[plates]]\nname = \"top\"\ny = 7.0\ndiameter = 1.0\ndrive_x = {{ mode = \"velocity\", value = 1.0 }}\n\
drive_y = {{ mode = \"force\", force = -3.0, per_delta = -2.0 }}\n\
{protocol}"
    )
}

/// LIGGGHTS 3.8 keeps the tangential history of a separated pair until the
/// next neighbour rebuild: in this single-segment run grain 1 re-touches
/// plate grain 6 at step 6217 with the shear of their contact at step 5982.
/// The native engine reproduces it (without the rule: 1e-3 from step 6217).
#[test]
fn liggghts_separated_pair_keeps_history_until_rebuild() {
    if !require("liggghts", "liggghts history rule") {
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let text = plates_scene("[[protocol]]\nkind = \"hold\"\nduration = 0.7\ndump_every = 10\n")
        .replace("per_delta = -2.0", "per_delta = 0.0");
    let p = run_both_text(&text, "liggghts", tmp.path());
    // the re-touch happens: pair (1, 6) in contact at step 5990 and 6220, not in between
    let contacts = granflow::dump::reader::read_all(&tmp.path().join("native/contacts.dump"))
        .expect("contacts");
    let touching = |step: u64| {
        contacts.iter().find(|f| f.step == step).is_some_and(|f| {
            let (a, b) = (f.col("id1").expect("id1"), f.col("id2").expect("id2"));
            (0..f.rows).any(|r| f.get(r, a) == 1.0 && f.get(r, b) == 6.0)
        })
    };
    assert!(
        !touching(6100) && touching(6220),
        "expected pair (1, 6) to re-touch"
    );
    let sc = granflow::scene::Scene::load(&p).expect("scene");
    let c = compare_dir(tmp.path(), "liggghts", sc.domain.lx);
    eprintln!(
        "liggghts history rule: max difference {:.2e}",
        c.max.kinematic().max(c.max.force)
    );
    assert!(
        c.max.kinematic() <= 1e-10 && c.max.force <= 1e-10,
        "{:?}",
        c.max
    );
}
