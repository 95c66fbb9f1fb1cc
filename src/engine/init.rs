//! Deterministic initial state of a scene: plate chains, then flowing grains
//! (jittered lattice or random sequential addition) from the scene's seed.

use crate::error::{Error, Result};
use crate::math::{vector, Vector};
use crate::rng::SplitMix64;
use crate::scene::{GrainSet, Placement, Scene};

use super::state::{Grains, Group};

/// Build all grains: free grains first (ids 1..=N), then each plate's chain.
pub fn initial_grains(scene: &Scene) -> Result<Grains> {
    let mut g = Grains::default();
    match &scene.grains {
        GrainSet::Listed(list) => {
            for e in list {
                g.push(
                    Group::Free,
                    vector(e.x[0], e.x[1]),
                    vector(e.v[0], e.v[1]),
                    e.omega,
                    e.radius,
                    scene.grain_mass(e.radius),
                );
            }
        }
        GrainSet::Generated {
            count,
            diameter,
            width,
            placement,
            region_y,
            velocity,
        } => {
            let mut rng = SplitMix64::new(scene.seed);
            let radii: Vec<f64> = (0..*count)
                .map(|_| 0.5 * diameter * (1.0 + width * (rng.uniform() - 0.5)))
                .collect();
            let positions = match placement {
                Placement::Lattice => lattice(scene, &radii, *region_y, &mut rng)?,
                Placement::Random => random(scene, &radii, *region_y, &mut rng)?,
            };
            for (x, r) in positions.into_iter().zip(&radii) {
                let v = if *velocity > 0.0 {
                    vector(
                        rng.range(-velocity, *velocity),
                        rng.range(-velocity, *velocity),
                    )
                } else {
                    Vector::zeros()
                };
                g.push(Group::Free, x, v, 0.0, *r, scene.grain_mass(*r));
            }
        }
    }
    for (p, plate) in scene.plates.iter().enumerate() {
        for e in plate.start_grains() {
            g.push(
                Group::Plate(p as u16),
                vector(e.x[0], e.x[1]),
                vector(e.v[0], e.v[1]),
                0.0,
                plate.radius,
                plate.grain_mass,
            );
        }
    }
    Ok(g)
}

fn placement_error(scene: &Scene, message: String) -> Error {
    Error::SceneInvalid {
        file: scene.source.clone(),
        field: "grains.count".into(),
        message,
    }
}

/// Triangular (hexagonal) lattice of pitch 1.02·d_max filling rows from the
/// bottom of the band, each grain jittered so that no two can overlap
/// (jitter box half-width 0.45 (pitch − 2r)/√2: two neighbours together move
/// at most 0.9 of their gap).
fn lattice(
    scene: &Scene,
    radii: &[f64],
    band: [f64; 2],
    rng: &mut SplitMix64,
) -> Result<Vec<Vector>> {
    if radii.is_empty() {
        return Ok(Vec::new());
    }
    let rmax = radii.iter().copied().fold(0.0, f64::max);
    let pitch = 2.0 * rmax * 1.02;
    let row = pitch * 3f64.sqrt() / 2.0;
    let lx = scene.domain.lx;
    let nx = (lx / pitch).floor() as usize;
    let height = band[1] - band[0];
    let ny = if height >= pitch {
        1 + ((height - pitch) / row).floor() as usize
    } else {
        0
    };
    if nx == 0 || nx * ny < radii.len() {
        return Err(placement_error(
            scene,
            format!(
                "{} grains do not fit a triangular lattice of pitch {:.3} in the band y ∈ [{}, {}] (room for {}); \
                 lower the count, enlarge box.ly, or use placement = \"random\"",
                radii.len(),
                pitch,
                band[0],
                band[1],
                nx * ny
            ),
        ));
    }
    let cell_x = lx / nx as f64;
    Ok(radii
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let (col, rw) = (k % nx, k / nx);
            let a = 0.45 * (pitch - 2.0 * r) / std::f64::consts::SQRT_2;
            let shift = if rw % 2 == 1 { 0.5 } else { 0.0 };
            let x = (col as f64 + 0.5 + shift) * cell_x + rng.range(-a, a);
            let y = band[0] + 0.5 * pitch + rw as f64 * row + rng.range(-a, a);
            let mut p = vector(x, y);
            if p.x >= lx {
                p.x -= lx;
            }
            p
        })
        .collect())
}

/// Random sequential addition: uniform trial positions, rejected on overlap.
fn random(
    scene: &Scene,
    radii: &[f64],
    band: [f64; 2],
    rng: &mut SplitMix64,
) -> Result<Vec<Vector>> {
    let geo = super::neighbor::Periodic::new(&scene.domain);
    let lx = scene.domain.lx;
    let rmax = radii.iter().copied().fold(0.0, f64::max);
    let cell = 2.0 * rmax;
    let nx = ((lx / cell).floor() as usize).max(1);
    let ny = (((band[1] - band[0]) / cell).floor() as usize).max(1);
    let (cx, cy) = (lx / nx as f64, (band[1] - band[0]) / ny as f64);
    let mut grid: Vec<Vec<usize>> = vec![Vec::new(); nx * ny];
    let mut placed: Vec<Vector> = Vec::with_capacity(radii.len());
    for (k, &r) in radii.iter().enumerate() {
        let mut ok = false;
        for _attempt in 0..100_000 {
            let x = vector(rng.range(0.0, lx), rng.range(band[0] + r, band[1] - r));
            let ix = ((x.x / cx) as usize).min(nx - 1);
            let iy = (((x.y - band[0]) / cy) as usize).min(ny - 1);
            let mut clash = false;
            'scan: for dy in -1isize..=1 {
                let jy = iy as isize + dy;
                if jy < 0 || jy >= ny as isize {
                    continue;
                }
                for dx in -1isize..=1 {
                    let jx = (ix as isize + dx).rem_euclid(nx as isize) as usize;
                    for &m in &grid[jy as usize * nx + jx] {
                        let d = geo.delta(&x, &placed[m]).norm();
                        if d < r + radii[m] {
                            clash = true;
                            break 'scan;
                        }
                    }
                }
            }
            if !clash {
                grid[iy * nx + ix].push(k);
                placed.push(x);
                ok = true;
                break;
            }
        }
        if !ok {
            return Err(placement_error(
                scene,
                format!(
                    "random placement could not place grain {} of {} without overlap after 100000 tries; \
                     lower the count or use placement = \"lattice\"",
                    k + 1,
                    radii.len()
                ),
            ));
        }
    }
    Ok(placed)
}
