//! Per-frame sums in y-bins of a layer: contact counts by class, the contact
//! part of the stress split by class, the kinetic part relative to the local
//! mean flow, mass, momentum and grain area.
//!
//! Stress convention (docs/physics.md §3.3, LAMMPS `compute pressure`): σ_ab =
//! (1/A) [Σ m v'_a v'_b + Σ_c d_a F_b], with d = x(id1) − x(id2) and F the
//! contact force on id1; positive in compression. A contact's d ⊗ F is shared
//! among the bins its branch segment crosses, in proportion to the length
//! inside each bin (the segment is cut at bin and region boundaries). With the
//! region bounded by the plates' centre lines, grain–plate branch vectors lie
//! wholly inside it. Contacts are counted in the bin of the branch midpoint.
//! The kinetic part uses v' = v − V̄(bin), the mass-weighted mean velocity of
//! the grain's bin in the same frame; plate grains are boundary, not fluid,
//! and carry no kinetic stress.

use super::contacts::Classifier;
use super::snapshot::{ContactRow, Snapshot};

/// A symmetric-or-not 2×2 tensor `t[a][b]`.
pub type Tensor = [[f64; 2]; 2];

/// Bins of a layer in one frame: `nbins` equal bins spanning [y0, y1] (the
/// region may move with a plate; the bins stretch with it).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Layout {
    /// Region bottom.
    pub y0: f64,
    /// Region top.
    pub y1: f64,
    /// Number of bins.
    pub nbins: usize,
    /// Periodic length.
    pub lx: f64,
}

impl Layout {
    /// Number of bins.
    pub fn nbins(&self) -> usize {
        self.nbins.max(1)
    }

    /// Bin height.
    pub fn bin(&self) -> f64 {
        (self.y1 - self.y0) / self.nbins() as f64
    }

    /// Lower and upper edge of bin k.
    pub fn edges(&self, k: usize) -> (f64, f64) {
        let h = self.bin();
        let lo = self.y0 + k as f64 * h;
        let hi = if k + 1 == self.nbins() {
            self.y1
        } else {
            lo + h
        };
        (lo, hi)
    }

    /// Area of bin k.
    pub fn area(&self, k: usize) -> f64 {
        let (lo, hi) = self.edges(k);
        (hi - lo) * self.lx
    }

    /// Bin of height y, if inside the region.
    pub fn bin_of(&self, y: f64) -> Option<usize> {
        if y < self.y0 || y > self.y1 {
            return None;
        }
        Some((((y - self.y0) / self.bin()) as usize).min(self.nbins() - 1))
    }
}

/// Extensive sums of one bin in one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct BinSums {
    /// All contacts (midpoint in bin).
    pub z: f64,
    /// Solid-like contacts.
    pub z_solid: f64,
    /// Σ d ⊗ F over solid contacts (length-weighted share).
    pub w_solid: Tensor,
    /// Σ d ⊗ F over fluid contacts.
    pub w_fluid: Tensor,
    /// Σ m v' ⊗ v' of free grains.
    pub kinetic: Tensor,
    /// Free-grain mass.
    pub mass: f64,
    /// Free-grain momentum.
    pub momentum: [f64; 2],
    /// Free-grain area Σ π r².
    pub grain_area: f64,
    /// Free grains.
    pub grains: f64,
    /// Bin area.
    pub area: f64,
}

impl BinSums {
    /// Add another bin's sums.
    pub fn add(&mut self, o: &BinSums) {
        self.z += o.z;
        self.z_solid += o.z_solid;
        for a in 0..2 {
            for b in 0..2 {
                self.w_solid[a][b] += o.w_solid[a][b];
                self.w_fluid[a][b] += o.w_fluid[a][b];
                self.kinetic[a][b] += o.kinetic[a][b];
            }
            self.momentum[a] += o.momentum[a];
        }
        self.mass += o.mass;
        self.grain_area += o.grain_area;
        self.grains += o.grains;
        self.area += o.area;
    }

    /// Total stress σ = (K + W_s + W_f)/A.
    pub fn stress(&self) -> Tensor {
        self.combine(1.0, 1.0, 1.0)
    }

    /// Solid part σ^s = W_s/A.
    pub fn stress_solid(&self) -> Tensor {
        self.combine(0.0, 1.0, 0.0)
    }

    /// Fluid part σ^f = (K + W_f)/A.
    pub fn stress_fluid(&self) -> Tensor {
        self.combine(1.0, 0.0, 1.0)
    }

    fn combine(&self, k: f64, s: f64, f: f64) -> Tensor {
        let mut t = [[0.0; 2]; 2];
        for (a, row) in t.iter_mut().enumerate() {
            for (b, v) in row.iter_mut().enumerate() {
                *v = (k * self.kinetic[a][b] + s * self.w_solid[a][b] + f * self.w_fluid[a][b])
                    / self.area;
            }
        }
        t
    }

    /// Mass-weighted mean velocity.
    pub fn velocity(&self) -> [f64; 2] {
        if self.mass > 0.0 {
            [self.momentum[0] / self.mass, self.momentum[1] / self.mass]
        } else {
            [0.0, 0.0]
        }
    }
}

/// Length fraction of the vertical extent [a, b] (unordered) inside [lo, hi];
/// a horizontal segment counts wholly in the bin containing it.
fn fraction(a: f64, b: f64, lo: f64, hi: f64) -> f64 {
    let (s, e) = if a <= b { (a, b) } else { (b, a) };
    if e == s {
        return if s >= lo && s < hi { 1.0 } else { 0.0 };
    }
    ((e.min(hi) - s.max(lo)).max(0.0)) / (e - s)
}

/// Branch vector d = x(id1) − x(id2) (minimum image) and the total contact
/// force on id1, F = fn d/|d| + ft, of one contact row.
fn branch_and_force(frame: &Snapshot, c: &ContactRow) -> ([f64; 2], [f64; 2]) {
    let d = frame.geom.delta(frame.grain(c.id1).x, frame.grain(c.id2).x);
    let r = (d[0] * d[0] + d[1] * d[1]).sqrt();
    (
        d,
        [c.normal * d[0] / r + c.ft[0], c.normal * d[1] / r + c.ft[1]],
    )
}

/// One contact's branch segment [ya, yb] (in y) with its d ⊗ F.
struct Branch {
    ya: f64,
    yb: f64,
    d: [f64; 2],
    f: [f64; 2],
    solid: bool,
}

impl Branch {
    /// Add d ⊗ F to the bins the segment crosses, each by the fraction of
    /// the segment's length inside it (the part outside the region adds
    /// nothing).
    fn share(&self, bins: &mut [BinSums], layout: &Layout) {
        let nb = bins.len();
        let (ya, yb) = (self.ya, self.yb);
        let lo_k = layout.bin_of(ya.min(yb).max(layout.y0));
        let hi_k = layout.bin_of(ya.max(yb).min(layout.y1));
        let (Some(lo_k), Some(hi_k)) = (lo_k, hi_k) else {
            return;
        };
        for (k, b) in bins.iter_mut().enumerate().take(hi_k + 1).skip(lo_k) {
            let (lo, hi) = layout.edges(k);
            let hi = if k == nb - 1 {
                hi + f64::EPSILON * hi.abs().max(1.0)
            } else {
                hi
            };
            let w = fraction(ya, yb, lo, hi);
            if w == 0.0 {
                continue;
            }
            let t = if self.solid {
                &mut b.w_solid
            } else {
                &mut b.w_fluid
            };
            for (row, da) in t.iter_mut().zip(self.d) {
                for (v, fe) in row.iter_mut().zip(self.f) {
                    *v += w * da * fe;
                }
            }
        }
    }
}

/// Per-bin sums of one frame. `ages[k]` is the age of `frame.contacts[k]`.
pub fn bin_frame(
    frame: &Snapshot,
    layout: &Layout,
    cls: &Classifier,
    ages: &[f64],
) -> Vec<BinSums> {
    let nb = layout.nbins();
    let mut bins = vec![BinSums::default(); nb];
    for (k, b) in bins.iter_mut().enumerate() {
        b.area = layout.area(k);
    }
    // mean flow per bin, then kinetic part about it
    for g in frame.grains.iter().filter(|g| g.kind == 1) {
        if let Some(k) = layout.bin_of(g.x[1]) {
            let b = &mut bins[k];
            b.mass += g.mass;
            b.momentum[0] += g.mass * g.v[0];
            b.momentum[1] += g.mass * g.v[1];
            b.grain_area += std::f64::consts::PI * g.radius * g.radius;
            b.grains += 1.0;
        }
    }
    let mean: Vec<[f64; 2]> = bins.iter().map(|b| b.velocity()).collect();
    for g in frame.grains.iter().filter(|g| g.kind == 1) {
        if let Some(k) = layout.bin_of(g.x[1]) {
            let v = [g.v[0] - mean[k][0], g.v[1] - mean[k][1]];
            for a in 0..2 {
                for c in 0..2 {
                    bins[k].kinetic[a][c] += g.mass * v[a] * v[c];
                }
            }
        }
    }
    // a region that is the periodic box takes each contact's branch parts
    // beyond an edge back in, shifted by the box height
    let ly = frame.geom.yhi - frame.geom.ylo;
    let wraps = frame.geom.periodic_y
        && (layout.y0 - frame.geom.ylo).abs() <= 1e-12 * ly
        && (layout.y1 - frame.geom.yhi).abs() <= 1e-12 * ly;
    let shifts: &[f64] = if wraps { &[0.0, -ly, ly] } else { &[0.0] };
    for (c, &age) in frame.contacts.iter().zip(ages) {
        let g2 = frame.grain(c.id2);
        let (d, f) = branch_and_force(frame, c);
        let solid = cls.solid(c, age);
        // branch segment from x2 to x2 + d (unwrapped in y when periodic)
        let ya = g2.x[1];
        let yb = g2.x[1] + d[1];
        let mid = 0.5 * (ya + yb);
        let mid = if wraps {
            layout.y0 + (mid - layout.y0).rem_euclid(ly)
        } else {
            mid
        };
        if let Some(k) = layout.bin_of(mid) {
            bins[k].z += 1.0;
            if solid {
                bins[k].z_solid += 1.0;
            }
        }
        for &shift in shifts {
            let branch = Branch {
                ya: ya + shift,
                yb: yb + shift,
                d,
                f,
                solid,
            };
            branch.share(&mut bins, layout);
        }
    }
    bins
}

/// The stress of the whole box in LAMMPS' `compute pressure` convention:
/// (Σ_all grains m v ⊗ v + Σ_contacts d ⊗ F) / (Lx·Ly), full velocities
/// (no mean flow removed), plate grains included; xy = Σ m vx vy + Σ dx Fy.
/// For the cross-check against LAMMPS' own pressure tensor.
pub fn box_pressure(frame: &Snapshot) -> Tensor {
    let mut t = [[0.0; 2]; 2];
    for g in &frame.grains {
        for (a, row) in t.iter_mut().enumerate() {
            for (b, v) in row.iter_mut().enumerate() {
                *v += g.mass * g.v[a] * g.v[b];
            }
        }
    }
    for c in &frame.contacts {
        let (d, f) = branch_and_force(frame, c);
        for (a, row) in t.iter_mut().enumerate() {
            for (b, v) in row.iter_mut().enumerate() {
                *v += d[a] * f[b];
            }
        }
    }
    let area = frame.geom.lx * (frame.geom.yhi - frame.geom.ylo);
    for row in t.iter_mut() {
        for v in row.iter_mut() {
            *v /= area;
        }
    }
    t
}

/// Sum of all bins (the whole region).
pub fn total(bins: &[BinSums]) -> BinSums {
    let mut t = BinSums::default();
    for b in bins {
        t.add(b);
    }
    t
}

/// Strain rate γ̇ = ∂Vx/∂y of one frame: least-squares slope of the bin
/// mean velocities (weighted by bin mass) over the bins whose centres lie at
/// least `edge` from both region boundaries. None if fewer than 2 such bins.
pub fn strain_rate(bins: &[BinSums], layout: &Layout, edge: f64) -> Option<f64> {
    let mut sw = 0.0;
    let mut sy = 0.0;
    let mut sv = 0.0;
    let mut syy = 0.0;
    let mut syv = 0.0;
    let mut used = 0;
    for (k, b) in bins.iter().enumerate() {
        let (lo, hi) = layout.edges(k);
        let yc = 0.5 * (lo + hi);
        if yc < layout.y0 + edge || yc > layout.y1 - edge || b.mass <= 0.0 {
            continue;
        }
        let w = b.mass;
        let v = b.velocity()[0];
        sw += w;
        sy += w * yc;
        sv += w * v;
        syy += w * yc * yc;
        syv += w * yc * v;
        used += 1;
    }
    if used < 2 {
        return None;
    }
    let den = sw * syy - sy * sy;
    if den <= 0.0 {
        return None;
    }
    Some((sw * syv - sy * sv) / den)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measure::snapshot::{BoxGeom, ContactRow, GrainRow};

    fn grain(id: u32, kind: u32, x: [f64; 2], v: [f64; 2]) -> GrainRow {
        GrainRow {
            id,
            kind,
            x,
            v,
            radius: 0.5,
            mass: 1.0,
        }
    }

    fn geom() -> BoxGeom {
        BoxGeom {
            lx: 10.0,
            ylo: 0.0,
            yhi: 10.0,
            periodic_y: false,
        }
    }

    /// Grains 1 and 2 at x = 5 and heights `y`, touching as (id1, id2) with
    /// a normal force of 8 and no tangential one.
    fn pair_in_contact(geom: BoxGeom, y: [f64; 2], (id1, id2): (u32, u32)) -> Snapshot {
        Snapshot {
            step: 0,
            geom,
            grains: vec![
                grain(1, 1, [5.0, y[0]], [0.0, 0.0]),
                grain(2, 1, [5.0, y[1]], [0.0, 0.0]),
            ],
            contacts: vec![ContactRow {
                id1,
                id2,
                normal: 8.0,
                ft: [0.0, 0.0],
                age: Some(0.0),
                sliding: None,
            }],
        }
    }

    /// The region [0, y1] of a 10-wide box in `nbins` bins.
    fn layout(y1: f64, nbins: usize) -> Layout {
        Layout {
            y0: 0.0,
            y1,
            nbins,
            lx: 10.0,
        }
    }

    const CLS: Classifier = Classifier {
        t_c: 0.005,
        mu: 0.5,
        slide_tol: 1e-9,
    };

    #[test]
    fn hand_built_network_has_known_stress_and_split() {
        // three grains in a vertical chain, compressed: contacts (1,2) solid
        // (old, not sliding), (2,3) fluid (young). Known forces.
        let frame = Snapshot {
            step: 0,
            geom: geom(),
            grains: vec![
                grain(1, 1, [5.0, 2.0], [0.0, 0.0]),
                grain(2, 1, [5.0, 2.99], [0.0, 0.0]),
                grain(3, 1, [5.3, 3.94], [0.0, 0.0]),
            ],
            contacts: vec![
                ContactRow {
                    id1: 2,
                    id2: 1,
                    normal: 10.0,
                    ft: [1.0, 0.0],
                    age: Some(1.0),
                    sliding: Some(false),
                },
                ContactRow {
                    id1: 3,
                    id2: 2,
                    normal: 4.0,
                    ft: [0.0, 0.0],
                    age: Some(0.001),
                    sliding: Some(false),
                },
            ],
        };
        let layout = Layout {
            y0: 0.0,
            y1: 10.0,
            nbins: 1,
            lx: 10.0,
        };
        let bins = bin_frame(&frame, &layout, &CLS, &[1.0, 0.001]);
        let t = total(&bins);
        assert_eq!((t.z, t.z_solid), (2.0, 1.0));
        let area = 100.0;
        // contact (2,1): d = (0, 0.99), F = 10 (0,1) + (1, 0)
        let s = t.stress_solid();
        assert!((s[1][1] - 0.99 * 10.0 / area).abs() < 1e-15);
        assert!((s[1][0] - 0.99 * 1.0 / area).abs() < 1e-15);
        assert_eq!(s[0][1], 0.0);
        // contact (3,2): d = (0.3, 0.95), F = 4 d/|d|
        let f = t.stress_fluid();
        let r = (0.3f64 * 0.3 + 0.95 * 0.95).sqrt();
        assert!((f[0][0] - 0.3 * 4.0 * 0.3 / r / area).abs() < 1e-15);
        assert!((f[0][1] - 0.3 * 4.0 * 0.95 / r / area).abs() < 1e-15);
        // at rest: no kinetic part, total = solid + fluid
        let tot = t.stress();
        for a in 0..2 {
            for b in 0..2 {
                assert!((tot[a][b] - s[a][b] - f[a][b]).abs() < 1e-15);
            }
        }
    }

    #[test]
    fn contact_stress_is_shared_by_branch_length_between_bins() {
        let frame = pair_in_contact(geom(), [1.5, 2.3], (2, 1));
        let bins = bin_frame(&frame, &layout(4.0, 4), &CLS, &[0.0]);
        // segment y ∈ [1.5, 2.3]: 0.5/0.8 in bin 1, 0.3/0.8 in bin 2
        let w = 0.8 * 8.0;
        assert!((bins[1].w_fluid[1][1] - w * 0.5 / 0.8).abs() < 1e-12);
        assert!((bins[2].w_fluid[1][1] - w * 0.3 / 0.8).abs() < 1e-12);
        assert!((total(&bins).w_fluid[1][1] - w).abs() < 1e-12);
        // counted once, in the bin of the midpoint y = 1.9
        assert_eq!((bins[1].z, bins[2].z), (1.0, 0.0));
    }

    /// A contact across the periodic boundary keeps its whole d ⊗ F: the
    /// part of its branch beyond the bottom is binned at the top.
    #[test]
    fn a_contact_across_the_periodic_boundary_keeps_its_whole_stress() {
        let mut g = geom();
        g.periodic_y = true;
        let frame = pair_in_contact(g, [9.7, 0.3], (1, 2));
        let bins = bin_frame(&frame, &layout(10.0, 2), &CLS, &[0.0]);
        // d = (0, −0.6) by the minimum image, F = 8 d/|d|: d_y F_y = 4.8,
        // half of the branch on each side of y = 0
        assert!(
            (bins[0].w_fluid[1][1] - 2.4).abs() < 1e-12,
            "{:?}",
            bins[0].w_fluid
        );
        assert!(
            (bins[1].w_fluid[1][1] - 2.4).abs() < 1e-12,
            "{:?}",
            bins[1].w_fluid
        );
        // counted once, at its midpoint y = 0 (bin 0)
        assert_eq!(bins[0].z + bins[1].z, 1.0);
        // a region inside the box is not wrapped: the part beyond it is out
        let bins = bin_frame(&frame, &layout(5.0, 1), &CLS, &[0.0]);
        assert!((bins[0].w_fluid[1][1] - 2.4).abs() < 1e-12);
    }

    /// The kinetic part against its closed form: two grains of mass m at
    /// V̄ ± (u, w) give K = 2m [[u², uw], [uw, w²]], in the fluid part, and a
    /// plate grain in the same bin adds nothing, to the mean flow either.
    #[test]
    fn kinetic_stress_about_the_bin_flow_has_its_closed_form() {
        let (u, w, m) = (0.3, -0.7, 1.0);
        let mut plate = grain(3, 2, [2.0, 5.0], [50.0, 9.0]);
        plate.mass = 40.0;
        let frame = Snapshot {
            step: 0,
            geom: geom(),
            grains: vec![
                grain(1, 1, [4.0, 3.0], [1.0 + u, 2.0 + w]),
                grain(2, 1, [6.0, 7.0], [1.0 - u, 2.0 - w]),
                plate,
            ],
            contacts: vec![],
        };
        let layout = Layout {
            y0: 0.0,
            y1: 10.0,
            nbins: 1,
            lx: 10.0,
        };
        let bins = bin_frame(&frame, &layout, &CLS, &[]);
        let want = [[u * u, u * w], [u * w, w * w]].map(|r| r.map(|x| 2.0 * m * x / 100.0));
        let (fluid, solid, all) = (
            bins[0].stress_fluid(),
            bins[0].stress_solid(),
            bins[0].stress(),
        );
        for a in 0..2 {
            for b in 0..2 {
                assert!((fluid[a][b] - want[a][b]).abs() < 1e-15, "{fluid:?}");
                assert!((all[a][b] - want[a][b]).abs() < 1e-15, "{all:?}");
                assert_eq!(solid[a][b], 0.0);
            }
        }
        assert_eq!(bins[0].velocity(), [1.0, 2.0]);
    }

    #[test]
    fn rigid_translation_has_no_kinetic_stress_and_uniform_shear_has_known_rate() {
        let mut grains = Vec::new();
        let mut id = 1;
        for j in 0..10 {
            for i in 0..10 {
                let y = 0.5 + j as f64;
                // uniform shear Vx = 2 y plus a rigid translation (3, −1)
                grains.push(grain(id, 1, [0.5 + i as f64, y], [3.0 + 2.0 * y, -1.0]));
                id += 1;
            }
        }
        let frame = Snapshot {
            step: 0,
            geom: geom(),
            grains,
            contacts: vec![],
        };
        let layout = Layout {
            y0: 0.0,
            y1: 10.0,
            nbins: 10,
            lx: 10.0,
        };
        let bins = bin_frame(&frame, &layout, &CLS, &[]);
        let k = total(&bins).kinetic;
        for row in k {
            for v in row {
                assert!(v.abs() < 1e-12, "kinetic stress {v}");
            }
        }
        let rate = strain_rate(&bins, &layout, 1.0).expect("rate");
        assert!((rate - 2.0).abs() < 1e-12);
    }
}
