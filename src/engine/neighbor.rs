//! Cell-list neighbour search with a Verlet skin: builds the list of candidate
//! pairs (i < j) within r_i + r_j + skin, minimum image in periodic directions.

use crate::math::Vector;
use crate::scene::Domain;

use super::state::{Grains, Group};

/// Periodic geometry helper: minimum image and wrapping.
#[derive(Debug, Clone, Copy)]
pub struct Periodic {
    /// Box length along x.
    pub lx: f64,
    /// Box height along y (used only when `periodic_y`).
    pub ly: f64,
    /// Lower y bound.
    pub ylo: f64,
    /// y is periodic.
    pub periodic_y: bool,
}

impl Periodic {
    /// The minimum image's (half length, length) of the x and the y axis:
    /// a non-periodic y never wraps (half length +∞, length +0), so every
    /// minimum-image kernel subtracts +0 there.
    pub fn image_axes(&self) -> [(f64, f64); 2] {
        let y = if self.periodic_y {
            (0.5 * self.ly, self.ly)
        } else {
            (f64::INFINITY, 0.0)
        };
        [(0.5 * self.lx, self.lx), y]
    }

    /// From a scene domain.
    pub fn new(d: &Domain) -> Self {
        Self {
            lx: d.lx,
            ly: d.ly(),
            ylo: d.ylo,
            periodic_y: d.periodic_y,
        }
    }

    /// Minimum-image separation a − b.
    #[inline]
    pub fn delta(&self, a: &Vector, b: &Vector) -> Vector {
        let mut d = a - b;
        let hx = 0.5 * self.lx;
        if d.x > hx {
            d.x -= self.lx;
        } else if d.x < -hx {
            d.x += self.lx;
        }
        if self.periodic_y {
            let hy = 0.5 * self.ly;
            if d.y > hy {
                d.y -= self.ly;
            } else if d.y < -hy {
                d.y += self.ly;
            }
        }
        d
    }

    /// Wrap a position into the primary box (any number of periods away:
    /// a prescribed-velocity plate travels many box lengths).
    #[inline]
    pub fn wrap(&self, x: &mut Vector) {
        x.x = wrap_coord(x.x, 0.0, self.lx);
        if self.periodic_y {
            x.y = wrap_coord(x.y, self.ylo, self.ly);
        }
    }
}

/// [`Periodic::delta`] with its squared norm, both axes at once: with
/// SSE2 (the x86-64 baseline) the two comparisons, the shift and the
/// subtraction are one instruction each for x and y together. The same
/// operations on the same values as the scalar form, so the same bits: a
/// shift of −L is the same IEEE operation as adding L, no shift subtracts
/// +0 (which keeps −0, NaN and ±∞), and a non-periodic y has half length +∞
/// so that it is never shifted.
#[derive(Debug, Clone, Copy)]
pub struct MinImage {
    #[cfg(target_arch = "x86_64")]
    half: std::arch::x86_64::__m128d,
    #[cfg(target_arch = "x86_64")]
    len: std::arch::x86_64::__m128d,
    #[cfg(not(target_arch = "x86_64"))]
    geo: Periodic,
}

impl MinImage {
    /// For the box of `geo`.
    #[cfg(target_arch = "x86_64")]
    pub fn new(geo: &Periodic) -> Self {
        use std::arch::x86_64::_mm_set_pd;
        let [(hx, lx), (hy, ly)] = geo.image_axes();
        // SAFETY: SSE2 is part of the x86-64 baseline, always present
        unsafe {
            Self {
                half: _mm_set_pd(hy, hx),
                len: _mm_set_pd(ly, lx),
            }
        }
    }

    /// For the box of `geo`.
    #[cfg(not(target_arch = "x86_64"))]
    pub fn new(geo: &Periodic) -> Self {
        Self { geo: *geo }
    }

    /// `(a − b, |a − b|²)` with the minimum image, as
    /// `(geo.delta(a, b), geo.delta(a, b).norm_squared())`.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub fn delta_sq(&self, a: &Vector, b: &Vector) -> (Vector, f64) {
        use std::arch::x86_64::*;
        // SAFETY: SSE2 is part of the x86-64 baseline, always present
        unsafe {
            let d = _mm_sub_pd(_mm_set_pd(a.y, a.x), _mm_set_pd(b.y, b.x));
            let neg = _mm_set1_pd(-0.0);
            let over = _mm_cmpgt_pd(d, self.half);
            let under = _mm_cmplt_pd(d, _mm_xor_pd(self.half, neg));
            let shift = _mm_or_pd(
                _mm_and_pd(over, self.len),
                _mm_and_pd(under, _mm_xor_pd(self.len, neg)),
            );
            let d = _mm_sub_pd(d, shift);
            let sq = _mm_mul_pd(d, d);
            let rsq = _mm_cvtsd_f64(_mm_add_sd(sq, _mm_unpackhi_pd(sq, sq)));
            let dx = _mm_cvtsd_f64(d);
            let dy = _mm_cvtsd_f64(_mm_unpackhi_pd(d, d));
            (Vector::new(dx, dy), rsq)
        }
    }

    /// `(a − b, |a − b|²)` with the minimum image, as
    /// `(geo.delta(a, b), geo.delta(a, b).norm_squared())`.
    #[cfg(not(target_arch = "x86_64"))]
    #[inline(always)]
    pub fn delta_sq(&self, a: &Vector, b: &Vector) -> (Vector, f64) {
        let d = self.geo.delta(a, b);
        (d, d.norm_squared())
    }
}

/// Wrap `v` into [lo, lo + len).
#[inline]
fn wrap_coord(v: f64, lo: f64, len: f64) -> f64 {
    let hi = lo + len;
    if v >= lo && v < hi {
        return v;
    }
    wrap_outside(v, lo, len)
}

/// [`wrap_coord`] of a coordinate outside the box (rare: out of line, so
/// that the integration loop around the fast path keeps its registers).
#[cold]
#[inline(never)]
fn wrap_outside(v: f64, lo: f64, len: f64) -> f64 {
    let hi = lo + len;
    let mut w = lo + (v - lo).rem_euclid(len);
    if w >= hi {
        // rem_euclid of a tiny negative offset rounds up to len
        w = lo;
    }
    w
}

/// Do grains of these groups interact? (Grains of one plate do not.)
#[inline]
pub fn interacts(a: Group, b: Group) -> bool {
    !matches!((a, b), (Group::Plate(p), Group::Plate(q)) if p == q)
}

/// Build the sorted candidate pair list (i < j).
pub fn build_pairs(grains: &Grains, geo: &Periodic, skin: f64, out: &mut Vec<(u32, u32)>) {
    out.clear();
    if grains.len() < 2 {
        return;
    }
    CellGrid::new(grains, geo, skin).pairs_of(0..grains.len(), out);
}

/// The grains binned into cells at least r_i + r_j + skin wide: the
/// candidate pairs of any range of first grains, so that a build can be
/// cut into parts (their lists, concatenated in range order, are the list
/// of [`build_pairs`]).
pub struct CellGrid<'a> {
    grains: &'a Grains,
    geo: Periodic,
    skin: f64,
    nx: usize,
    ny: usize,
    /// Cell c holds `members[start[c]..start[c + 1]]`, ascending; the cells
    /// of a row are consecutive.
    start: Vec<u32>,
    members: Vec<u32>,
    /// Positions, radii and groups of `members`, in their order (the
    /// search reads a row of three cells as one contiguous run).
    xs: Vec<Vector>,
    rs: Vec<f64>,
    gs: Vec<Group>,
    /// The cell of each grain.
    cell: Vec<u32>,
}

impl<'a> CellGrid<'a> {
    /// Bin `grains` (at least one).
    pub fn new(grains: &'a Grains, geo: &Periodic, skin: f64) -> Self {
        let n = grains.len();
        let rmax = grains.max_radius();
        let reach = 2.0 * rmax + skin;
        let ymin = grains.x.iter().map(|x| x.y).fold(f64::INFINITY, f64::min);
        let ymax = grains
            .x
            .iter()
            .map(|x| x.y)
            .fold(f64::NEG_INFINITY, f64::max);
        let (y0, height) = if geo.periodic_y {
            (geo.ylo, geo.ly)
        } else {
            (ymin, (ymax - ymin).max(reach))
        };
        // Cells at least `reach` wide; never more than ≈ 2 per grain, so
        // that a grain far away (or grains tiny against the box) cannot ask
        // for an absurd grid. Bigger cells give the same sorted pair list.
        let cap = 2 * n + 64;
        let nx = ((geo.lx / reach).floor() as usize).clamp(1, cap);
        let ny = ((height / reach).floor() as usize).clamp(1, (cap / nx).max(1));
        let cx = geo.lx / nx as f64;
        let cy = height / ny as f64;
        // counting sort of grains into cells
        let cell: Vec<u32> = grains
            .x
            .iter()
            .map(|x| {
                let ix = ((x.x / cx).floor() as isize).clamp(0, nx as isize - 1) as usize;
                let iy = (((x.y - y0) / cy).floor() as isize).clamp(0, ny as isize - 1) as usize;
                (iy * nx + ix) as u32
            })
            .collect();
        let mut start = vec![0u32; nx * ny + 1];
        for &c in &cell {
            start[c as usize + 1] += 1;
        }
        for c in 0..nx * ny {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut members = vec![0u32; n];
        for (i, &c) in cell.iter().enumerate() {
            members[fill[c as usize] as usize] = i as u32;
            fill[c as usize] += 1;
        }
        let xs = members.iter().map(|&i| grains.x[i as usize]).collect();
        let rs = members.iter().map(|&i| grains.radius[i as usize]).collect();
        let gs = members.iter().map(|&i| grains.group[i as usize]).collect();
        CellGrid {
            grains,
            geo: *geo,
            skin,
            nx,
            ny,
            start,
            members,
            xs,
            rs,
            gs,
            cell,
        }
    }

    /// Append the candidate pairs (i, j), i in `range`, j > i, sorted.
    pub fn pairs_of(&self, range: std::ops::Range<usize>, out: &mut Vec<(u32, u32)>) {
        let (g, geo, skin) = (self.grains, &self.geo, self.skin);
        let (nx, ny) = (self.nx as isize, self.ny as isize);
        // the neighbour of a cell index along an axis of n cells (|d| ≤ 1)
        let step = |i: isize, d: isize, n: isize| -> isize {
            match i + d {
                k if k < 0 => n - 1,
                k if k >= n => 0,
                k => k,
            }
        };
        // with fewer than 3 cells along a periodic axis a cell meets itself
        // or another twice in its 3 × 3 stencil
        let dedup = nx < 3 || (geo.periodic_y && ny < 3);
        // runs of member positions to search: a row's three cells are one
        // run unless the row wraps at this cell
        let mut runs: Vec<(usize, usize)> = Vec::with_capacity(9);
        let mut cells: Vec<usize> = Vec::with_capacity(9);
        for i in range {
            let c = self.cell[i] as isize;
            let (ix, iy) = (c % nx, c / nx);
            runs.clear();
            cells.clear();
            for dy in -1isize..=1 {
                let jy = if geo.periodic_y {
                    step(iy, dy, ny)
                } else if (0..ny).contains(&(iy + dy)) {
                    iy + dy
                } else {
                    continue;
                };
                let row = (jy * nx) as usize;
                if !dedup && ix >= 1 && ix + 1 < nx {
                    let (a, b) = (row + ix as usize - 1, row + ix as usize + 2);
                    runs.push((self.start[a] as usize, self.start[b] as usize));
                } else {
                    for dx in -1isize..=1 {
                        cells.push(row + step(ix, dx, nx) as usize);
                    }
                }
            }
            if dedup {
                cells.sort_unstable();
                cells.dedup();
            }
            runs.extend(
                cells
                    .iter()
                    .map(|&c| (self.start[c] as usize, self.start[c + 1] as usize)),
            );
            let xi = g.x[i];
            let ri = g.radius[i];
            let gi = g.group[i];
            let first = out.len();
            for &(a, b) in &runs {
                for m in a..b {
                    let j = self.members[m] as usize;
                    if j <= i || !interacts(gi, self.gs[m]) {
                        continue;
                    }
                    let cut = ri + self.rs[m] + skin;
                    if geo.delta(&xi, &self.xs[m]).norm_squared() < cut * cut {
                        out.push((i as u32, j as u32));
                    }
                }
            }
            // i ascends, so sorting each grain's few partners sorts the list
            out[first..].sort_unstable();
        }
        debug_assert!(out.windows(2).all(|w| w[0] < w[1]));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::vector;
    use crate::rng::SplitMix64;

    #[test]
    fn cell_list_matches_brute_force() {
        // 5 × 4 cells; then boxes of 1 and 2 cells along a periodic axis,
        // where a cell meets itself or another twice in its stencil; and a
        // wall-bounded y
        for (lx, ly, periodic_y) in [
            (7.3, 6.1, true),
            (1.4, 6.1, true),
            (2.9, 2.5, true),
            (2.9, 6.1, false),
        ] {
            let geo = Periodic {
                lx,
                ly,
                ylo: -1.0,
                periodic_y,
            };
            let mut g = Grains::default();
            let mut rng = SplitMix64::new(3);
            for _ in 0..300 {
                let x = vector(rng.range(0.0, geo.lx), rng.range(-1.0, ly - 1.0));
                g.push(
                    Group::Free,
                    x,
                    Vector::zeros(),
                    0.0,
                    rng.range(0.2, 0.6),
                    1.0,
                );
            }
            let mut pairs = Vec::new();
            build_pairs(&g, &geo, 0.25, &mut pairs);
            let mut brute = Vec::new();
            for i in 0..g.len() {
                for j in i + 1..g.len() {
                    let cut = g.radius[i] + g.radius[j] + 0.25;
                    if geo.delta(&g.x[i], &g.x[j]).norm_squared() < cut * cut {
                        brute.push((i as u32, j as u32));
                    }
                }
            }
            assert_eq!(pairs, brute, "box {lx} × {ly}");
            assert!(!pairs.is_empty());
            // the lists of consecutive ranges, concatenated, are the list
            let grid = CellGrid::new(&g, &geo, 0.25);
            let mut parts = Vec::new();
            for r in [0..0, 0..17, 17..150, 150..151, 151..300] {
                grid.pairs_of(r, &mut parts);
            }
            assert_eq!(parts, brute, "box {lx} × {ly}, in parts");
        }
    }

    #[test]
    fn wrap_handles_many_periods_and_round_off() {
        let geo = Periodic {
            lx: 50.0,
            ly: 10.0,
            ylo: 0.0,
            periodic_y: false,
        };
        for (x, expect) in [
            (107.25, 7.25),
            (-93.0, 7.0),
            (50.0, 0.0),
            (-1e-17, 0.0),
            (49.5, 49.5),
        ] {
            let mut v = vector(x, 3.0);
            geo.wrap(&mut v);
            assert!((v.x - expect).abs() < 1e-12, "{x} -> {}", v.x);
            assert!((0.0..50.0).contains(&v.x));
        }
    }

    #[test]
    fn minimum_image_wraps_x() {
        let geo = Periodic {
            lx: 10.0,
            ly: 10.0,
            ylo: 0.0,
            periodic_y: false,
        };
        let d = geo.delta(&vector(9.8, 1.0), &vector(0.1, 1.0));
        assert!((d.x - (-0.3)).abs() < 1e-12);
    }

    #[test]
    fn two_lane_minimum_image_is_the_scalar_one_to_the_bit() {
        // random separations across both halves of the box, plus the edge
        // values: exactly ±L/2, ±0, ±∞, NaN, and coordinates many periods out
        let mut rng = SplitMix64::new(7);
        let mut coords: Vec<f64> = (0..400).map(|_| rng.range(-10.0, 20.0)).collect();
        coords.extend([
            0.0,
            -0.0,
            5.0,
            -5.0,
            2.5,
            -2.5,
            1e300,
            f64::INFINITY,
            f64::NAN,
        ]);
        for periodic_y in [false, true] {
            let geo = Periodic {
                lx: 10.0,
                ly: 5.0,
                ylo: 0.0,
                periodic_y,
            };
            let image = MinImage::new(&geo);
            let bits = |v: &Vector| (v.x.to_bits(), v.y.to_bits());
            for (n, &a) in coords.iter().enumerate() {
                let b = coords[(n * 7 + 3) % coords.len()];
                let c = coords[(n * 13 + 5) % coords.len()];
                for (p, q) in [
                    (vector(a, b), vector(c, a)),
                    (vector(a, 0.0), vector(0.0, a)),
                ] {
                    let d = geo.delta(&p, &q);
                    let (d2, rsq) = image.delta_sq(&p, &q);
                    assert_eq!(
                        bits(&d),
                        bits(&d2),
                        "{p:?} − {q:?}, periodic y {periodic_y}"
                    );
                    assert_eq!(d.norm_squared().to_bits(), rsq.to_bits());
                }
            }
        }
    }
}
