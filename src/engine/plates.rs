//! The plates: rigid rows of grains that follow the free grains in the
//! grain columns, each axis driven by a prescribed velocity (`fix move
//! linear`), a force (`fix aveforce` + `fix nve`) or held fixed (`fix
//! setforce`), as docs/physics.md §1.7 and §2.4 describe. It owns the
//! plates' run-time state and both halves of their integration; it never
//! touches a free grain or a contact.

use super::columns::GrainCols;
use super::contacts::Contacts;
use super::drift::{keep_larger, DriftPass, Part};
use super::state::Grains;
use crate::math::Vector;
use crate::scene::{Drive, Plate};

/// Run-time state of one plate.
#[derive(Debug, Clone)]
pub struct PlateBody {
    /// Scene description (driving).
    pub spec: Plate,
    /// Index range of its grains.
    pub range: std::ops::Range<usize>,
    /// Unwrapped positions at `origin_step` (for prescribed-velocity components).
    pub origin: Vec<Vector>,
    /// Step of the origin.
    pub origin_step: u64,
}

impl PlateBody {
    /// The plate's velocity (plate grains move rigidly, so any grain's
    /// velocity is the plate's).
    pub fn velocity(&self, grains: &Grains) -> Vector {
        grains.v[self.range.start]
    }
}

/// Set the prescribed velocity components of every plate's grains (they
/// hold from the start).
pub(super) fn prescribe_velocities(plates: &[PlateBody], g: &mut Grains) {
    for plate in plates {
        for c in 0..2 {
            if let Drive::Velocity(v) = plate.spec.drive[c] {
                for i in plate.range.clone() {
                    g.v[i][c] = v;
                }
            }
        }
    }
}

/// `x.rem_euclid(l)`, to the bit, without the division when x is in
/// [0, l) already (there `x % l` is x and the result x).
#[inline]
fn wrap_exact(x: f64, l: f64) -> f64 {
    if x >= 0.0 && x < l {
        x
    } else {
        x.rem_euclid(l)
    }
}

/// The first half of the step on the plates' grains `cols` (every plate's
/// range lies in it), in one pass over a plate's grains: per axis the
/// prescribed velocity and position or the `fix nve` half kick and drift,
/// then the wrap, the rebuild test's displacement, the monitor's position
/// test, and the forces and torques zeroed (a grain's operations are those
/// of a loop per axis, in its order; grains are independent). A plate with
/// no prescribed axis takes the free grains' pass without the rotation
/// ([`DriftPass::translate`]: the same operations, vectorised). Returns
/// the largest squared displacement and whether a grain escaped.
pub(super) fn initial(
    plates: &[PlateBody],
    step: u64,
    drift: &DriftPass,
    mut cols: GrainCols,
) -> (f64, bool) {
    let mut moved = (0.0, false);
    for plate in plates {
        let r = plate.range.start - cols.lo..plate.range.end - cols.lo;
        let d = if plate
            .spec
            .drive
            .iter()
            .any(|d| matches!(d, Drive::Velocity(_)))
        {
            by_axis(plate, step, drift, &mut cols, r)
        } else {
            // the plate's rows of the pass's columns (sliced directly:
            // splitting every column of `cols` twice costs more, per step)
            drift.translate(Part {
                x: &mut cols.x[r.clone()],
                v: &mut cols.v[r.clone()],
                w: &mut cols.omega[r.clone()],
                f: &mut cols.f[r.clone()],
                t: &mut cols.torque[r.clone()],
                dtfm: &cols.dtfm[r.clone()],
                dtir: &cols.dtir[r.clone()],
                x0: &cols.x0[r],
            })
        };
        moved = keep_larger(moved, d);
    }
    moved
}

/// [`initial`] for `plate`, grains `r` of `cols`, axis by axis.
fn by_axis(
    plate: &PlateBody,
    step: u64,
    drift: &DriftPass,
    cols: &mut GrainCols,
    r: std::ops::Range<usize>,
) -> (f64, bool) {
    let (mut moved, mut bad) = (0.0, false);
    let (geo, dt) = (drift.geo, drift.dt);
    let elapsed = (step - plate.origin_step) as f64 * dt;
    let prescribed = plate.spec.drive.map(|d| match d {
        Drive::Velocity(vc) => Some(vc),
        _ => None,
    });
    let n = r.len();
    let (x, v) = (&mut cols.x[r.clone()], &mut cols.v[r.clone()]);
    let (f, torque) = (&mut cols.f[r.clone()], &mut cols.torque[r.clone()]);
    let (dtfm, x0, origin) = (&cols.dtfm[r.clone()], &cols.x0[r], &plate.origin[..n]);
    for k in 0..n {
        let (mut xk, mut vk) = (x[k], v[k]);
        for (c, drive) in prescribed.iter().enumerate() {
            match *drive {
                // fix move linear: x = x_origin + V·(t − t_origin); the
                // prescribed position can be many periods away: wrap
                // it fully (fmod is exact)
                Some(vc) => {
                    vk[c] = vc;
                    let xc = origin[k][c] + vc * elapsed;
                    xk[c] = if c == 0 { wrap_exact(xc, geo.lx) } else { xc };
                }
                // fix nve
                None => {
                    vk[c] += dtfm[k] * f[k][c];
                    xk[c] += dt * vk[c];
                }
            }
        }
        geo.wrap(&mut xk);
        let d = geo.delta(&xk, &x0[k]).norm_squared();
        moved = if d > moved { d } else { moved };
        bad |= drift.escaped(&xk);
        (x[k], v[k]) = (xk, vk);
        f[k] = Vector::zeros();
        torque[k] = 0.0;
    }
    (moved, bad)
}

/// The plates and the driving parameter δ of a force evaluation.
#[derive(Debug, Clone, Copy)]
pub(super) struct PlateDrive<'a> {
    pub plates: &'a [PlateBody],
    pub delta: f64,
}

/// Whether a parallel gather's last part holds every plate grain (the
/// plates' grains follow the free ones), and so finishes the plates.
pub(super) fn in_gather(c: &Contacts, n_free: usize) -> bool {
    c.parts.len() >= 2 && c.parts[c.parts.len() - 2] <= n_free
}

impl PlateDrive<'_> {
    /// The plates' end of a force evaluation on grains `cols` (every
    /// plate's range lies in it): `fix aveforce` / `setforce` per driven
    /// axis (every grain gets the group-average force plus applied/N on a
    /// force-driven axis, zero on a fixed one), then, with `kick` (a step,
    /// not a setup call), the final half kick of the axes not driven by a
    /// velocity (`fix nve`), for every plate in turn.
    pub fn finish(&self, kick: bool, cols: &mut GrainCols) {
        let base = cols.lo;
        for plate in self.plates {
            let r = plate.range.start - base..plate.range.end - base;
            let n = r.len() as f64;
            let (f, v, dtfm) = (
                &mut cols.f[r.clone()],
                &mut cols.v[r.clone()],
                &cols.dtfm[r],
            );
            // the group sums of both axes, each in grain order from −0.0
            // (as `Iterator::sum` of f64: the sum of −0.0 forces stays −0.0)
            let mut sum = [-0.0; 2];
            for fk in f.iter() {
                for (c, s) in sum.iter_mut().enumerate() {
                    *s += fk[c];
                }
            }
            let drive = &plate.spec.drive;
            let set = [0, 1].map(|c| match drive[c] {
                Drive::Force { .. } => Some(sum[c] / n + drive[c].applied_force(self.delta) / n),
                Drive::Fixed => Some(0.0),
                Drive::Velocity(_) => None,
            });
            let kicked = [0, 1].map(|c| kick && !matches!(drive[c], Drive::Velocity(_)));
            if let ([Some(fx), Some(fy)], [true, true]) = (set, kicked) {
                // both axes set and kicked (a force-driven or fixed plate in
                // a step): each grain's two axes in one vector operation,
                // the same IEEE operations as the loop below
                let fc = Vector::new(fx, fy);
                for (k, fk) in f.iter_mut().enumerate() {
                    *fk = fc;
                    v[k] += fc * dtfm[k];
                }
                continue;
            }
            for k in 0..f.len() {
                for c in 0..2 {
                    if let Some(fc) = set[c] {
                        f[k][c] = fc;
                    }
                    if kicked[c] {
                        v[k][c] += dtfm[k] * f[k][c];
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::columns::GrainCols;
    use crate::engine::System;
    use crate::scene::Scene;

    #[test]
    fn exact_wrap_is_rem_euclid_to_the_bit() {
        let mut rng = crate::rng::SplitMix64::new(5);
        let l = 23.7;
        let mut xs = vec![
            0.0,
            -0.0,
            l,
            -l,
            2.0 * l,
            f64::NAN,
            f64::INFINITY,
            -1e300,
            1e300,
        ];
        xs.extend([
            l.next_down(),
            l.next_up(),
            (-l).next_up(),
            f64::MIN_POSITIVE,
        ]);
        for _ in 0..10_000 {
            xs.push(rng.range(-5.0 * l, 5.0 * l));
        }
        for x in xs {
            let (a, b) = (wrap_exact(x, l), x.rem_euclid(l));
            assert!(
                a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                "{x:e}"
            );
        }
    }

    /// A plate with every axis under fix nve takes the free grains' pass
    /// without the rotation: the bits of the axis-by-axis loop, on the
    /// Couette cell's plates (force-driven x, fixed or force-driven y) with
    /// the forces of a flowing step, some grains moved across the box's
    /// x edges and one out of the monitor's bounds.
    #[test]
    fn a_plate_under_fix_nve_gets_the_axis_loop_bits_from_the_free_grains_pass() {
        let path = std::path::Path::new(env!("GRANFLOW_REPO_ROOT")).join("scenes/couette.toml");
        let scene = Scene::load(&path).expect("scene");
        let mut sys = System::new(&scene).expect("system");
        sys.setup(0.3);
        for _ in 0..50 {
            sys.step();
        }
        let mut rng = crate::rng::SplitMix64::new(11);
        let n_free = sys.consts.n_free;
        let lx = sys.params.geo.lx;
        for i in n_free..sys.grains.len() {
            sys.grains.f[i] = Vector::new(rng.range(-50.0, 50.0), rng.range(-50.0, 50.0));
            sys.grains.torque[i] = rng.range(-1.0, 1.0);
            sys.grains.v[i] = Vector::new(rng.range(-5.0, 5.0), rng.range(-1.0, 1.0));
        }
        sys.grains.x[n_free].x = lx - 1e-12;
        sys.grains.v[n_free].x = 3.0;
        sys.grains.x[n_free + 1].x = 1e-12;
        sys.grains.v[n_free + 1].x = -3.0;
        sys.grains.x[n_free + 2].y = 1e9;
        let drift = DriftPass {
            geo: sys.params.geo,
            dt: sys.params.dt,
            ylo: -1e6,
            yhi: 1e6,
        };
        let run = |fast: bool| {
            let mut g = sys.grains.clone();
            let mut cols = GrainCols::new(&mut g, &sys.consts, &sys.x_at_build, &mut []);
            let (_, mut plate_cols) = cols.reborrow().split_at(n_free);
            let mut out = Vec::new();
            for plate in &sys.plates {
                assert!(plate
                    .spec
                    .drive
                    .iter()
                    .all(|d| !matches!(d, Drive::Velocity(_))));
                let r = plate.range.start - n_free..plate.range.end - n_free;
                out.push(if fast {
                    initial(
                        std::slice::from_ref(plate),
                        sys.step,
                        &drift,
                        plate_cols.reborrow(),
                    )
                } else {
                    by_axis(plate, sys.step, &drift, &mut plate_cols, r)
                });
            }
            let bits = |v: &[Vector]| {
                v.iter()
                    .flat_map(|p| [p.x.to_bits(), p.y.to_bits()])
                    .collect::<Vec<_>>()
            };
            let t = g.torque.iter().map(|t| t.to_bits()).collect::<Vec<_>>();
            let w = g.omega.iter().map(|t| t.to_bits()).collect::<Vec<_>>();
            let res = out
                .iter()
                .map(|(m, b)| (m.to_bits(), *b))
                .collect::<Vec<_>>();
            (bits(&g.x), bits(&g.v), bits(&g.f), t, w, res)
        };
        let (fast, slow) = (run(true), run(false));
        assert!(fast.5.iter().any(|r| r.1), "the far grain escaped");
        assert!(fast == slow);
    }

    /// A plate pulled at prescribed velocity over many box lengths stays in
    /// [0, lx): its prescribed position is wrapped fully, not by one period.
    #[test]
    fn prescribed_plate_stays_in_box_after_many_periods() {
        let text = "dt = 1e-3\nallow_large_dt = true\n[box]\nlx = 4.0\nly = 10.0\n\
            [[plates]]\nname = \"top\"\ny = 5.0\ndiameter = 1.0\n\
            drive_x = { mode = \"velocity\", value = 5.0 }\ndrive_y = { mode = \"fixed\" }\n\
            [[protocol]]\nkind = \"hold\"\nduration = 1.0\n";
        let scene = Scene::from_toml(text, std::path::Path::new("t.toml")).expect("scene");
        let mut sys = System::new(&scene).expect("system");
        sys.setup(0.0);
        for _ in 0..1000 {
            sys.step();
        }
        for x in &sys.grains.x {
            assert!((0.0..4.0).contains(&x.x), "x = {}", x.x);
        }
    }
}
